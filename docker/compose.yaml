# The server with its pool on PostgreSQL and a persistent volume for checkpoints:
#   NAVCOACH_OPERATOR_TOKEN=... docker compose -f docker/compose.yaml up --build
# Without NAVCOACH_OPERATOR_TOKEN the server generates one and prints it once in its log.
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: navcoach
      POSTGRES_PASSWORD: navcoach
      POSTGRES_DB: navcoach
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "navcoach", "-d", "navcoach"]
      interval: 5s
      timeout: 3s
      retries: 20

  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # A fixed host name: the supervisor judges a learner's pid only on the host that started
    # it, so a restarted container recognises its own runs.
    hostname: navcoach-server
    environment:
      NAVCOACH_DATABASE_URL: postgresql+psycopg://navcoach:navcoach@db:5432/navcoach
      NAVCOACH_DATA_DIR: /data
      NAVCOACH_OPERATOR_TOKEN: ${NAVCOACH_OPERATOR_TOKEN:-}
      NAVCOACH_MAX_PLAYERS: ${NAVCOACH_MAX_PLAYERS:-40}
    command: [".venv/bin/navcoach", "serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    volumes:
      - checkpoints:/data
    depends_on:
      db:
        condition: service_healthy
    restart: unless-stopped

volumes:
  pgdata:
  checkpoints:
