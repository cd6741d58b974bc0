"""Storage tests inject their own world names, so they do not depend on the game's data."""

from __future__ import annotations

import pytest

WORLDS = ("cluttered", "corridor")


@pytest.fixture
def pool(db_url):
    from app.storage.pool import Pool

    pool = Pool(db_url, worlds=WORLDS)
    pool.upgrade()
    yield pool
    pool.close()
