# navcoach server image. Build from the repository root:
#   docker build -f docker/Dockerfile -t navcoach .
# It runs the README's own install step (`make setup`: a .venv with `pip install -e '.[dev]'`),
# so the image and a developer's checkout are installed the same way; the source tree stays
# in /app because the pages are served from /app/web.
FROM python:3.11-slim

# make runs the README's install; a compiler builds pybullet where no wheel exists.
RUN apt-get update \
 && apt-get install -y --no-install-recommends make build-essential \
 && rm -rf /var/lib/apt/lists/*

# torch's CPU wheels (the project is tested on CPU; PyPI's default build carries CUDA).
ENV PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu \
    PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1

WORKDIR /app
COPY . /app
RUN make setup PYTHON=python3.11

# Everything that must survive a restart (SQLite pool if no database URL, checkpoints,
# exports, the operator token's hash, learner logs) lives under the data directory.
ENV NAVCOACH_DATA_DIR=/data
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s \
  CMD [".venv/bin/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"]

CMD [".venv/bin/navcoach", "serve", "--host", "0.0.0.0", "--port", "8000"]
