"""``navcoach db upgrade``: bring the database named by the settings (or ``--database-url``)
to the newest schema. The server does the same on start; this is for doing it ahead of time,
for example once before several servers start against one PostgreSQL pool.
"""

from __future__ import annotations

import argparse
import sys

from app.settings import Settings


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=["upgrade"], help="upgrade: migrate to the newest schema")
    parser.add_argument(
        "--database-url", help="SQLAlchemy URL (default: NAVCOACH_DATABASE_URL or the data dir)"
    )


def run(args: argparse.Namespace) -> int:
    from app.storage.pool import Pool

    url = args.database_url or Settings.from_env().database_url
    pool = Pool.from_url(url, worlds=())
    try:
        revision = pool.upgrade()
    finally:
        pool.close()
    print(
        f"database at revision {revision} ({pool.engine.url.render_as_string()})", file=sys.stderr
    )
    return 0
