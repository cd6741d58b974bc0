"""Shared fixtures: a fresh database per test on SQLite and on the real PostgreSQL server.

``db_url`` runs a test once per backend. PostgreSQL tests get their own schema in the
``test`` database (dropped afterwards) and are skipped, with the reason shown, when no server
answers, except when ``NAVCOACH_TEST_REQUIRE_PG=1`` (CI), where that is a failure.
Set ``NAVCOACH_TEST_PG_URL`` to use another server.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import ExitStack

import pytest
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
    from app.storage.scratch import throwaway_schema

    with ExitStack() as stack:
        try:
            url = stack.enter_context(throwaway_schema(PG_URL))
        except OperationalError as exc:
            where = make_url(PG_URL).render_as_string()
            reason = f"PostgreSQL unreachable at {where}: {exc.orig}"
            if REQUIRE_PG:
                pytest.fail(f"{reason} (NAVCOACH_TEST_REQUIRE_PG=1)")
            pytest.skip(reason)
        yield url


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
