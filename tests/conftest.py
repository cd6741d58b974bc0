"""Shared fixtures: a fresh database per test on SQLite and on the real PostgreSQL server.

``db_url`` runs a test once per backend. PostgreSQL tests get their own schema in the
``test`` database (dropped afterwards) and are skipped, with the reason shown, when no server
answers, except when ``NAVCOACH_TEST_REQUIRE_PG=1`` (CI), where that is a failure.
Set ``NAVCOACH_TEST_PG_URL`` to use another server.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError

PG_URL = os.environ.get("NAVCOACH_TEST_PG_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REQUIRE_PG = os.environ.get("NAVCOACH_TEST_REQUIRE_PG") == "1"


@pytest.fixture
def sqlite_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'pool.db'}"


@pytest.fixture
def pg_url() -> Iterator[str]:
    """A URL whose connections live in a fresh schema of the ``test`` database."""
    admin = create_engine(PG_URL, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": 3})
    schema = f"t_{uuid.uuid4().hex[:12]}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    except OperationalError as exc:
        admin.dispose()
        reason = f"PostgreSQL unreachable at {make_url(PG_URL).render_as_string()}: {exc.orig}"
        if REQUIRE_PG:
            pytest.fail(f"{reason} (NAVCOACH_TEST_REQUIRE_PG=1)")
        pytest.skip(reason)
    url = make_url(PG_URL).update_query_dict({"options": f"-csearch_path={schema}"})
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def db_url(request) -> str:
    return request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "pg_url")


@pytest.fixture
def pool(db_url):
    """An upgraded ``Pool`` on ``db_url`` with the real world list, closed afterwards."""
    from app.storage.pool import Pool

    pool = Pool.from_url(db_url)
    pool.upgrade()
    yield pool
    pool.close()
