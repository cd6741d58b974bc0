"""Throwaway PostgreSQL schemas: a private, empty namespace in a shared database, dropped on
exit. The benchmark and the tests use them so they never touch real tables."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

CONNECT_TIMEOUT_S = 3


@contextmanager
def throwaway_schema(url: str, prefix: str = "t") -> Iterator[str]:
    """Create a fresh schema on the PostgreSQL server at ``url`` and yield a URL whose
    connections use it (``search_path``); raises ``OperationalError`` when unreachable."""
    admin = create_engine(
        url, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": CONNECT_TIMEOUT_S}
    )
    schema = f"{prefix}_{uuid.uuid4().hex[:12]}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        scoped = make_url(url).update_query_dict({"options": f"-csearch_path={schema}"})
        try:
            yield scoped.render_as_string(hide_password=False)
        finally:
            with admin.connect() as conn:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
    finally:
        admin.dispose()
