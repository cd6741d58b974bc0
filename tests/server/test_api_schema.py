"""Schemathesis against the application's own OpenAPI spec: no 500s, responses as documented.

It runs in-process over ASGI (Schemathesis runs the app's lifespan itself) on a real SQLite
database that holds a player, episodes, a run with metrics and a checkpoint row, so generated
ids sometimes hit real rows. Requests carry the operator token, so starting and stopping runs
are explored too; the supervisor launches a stand-in that exits at once instead of a real
learner (the learner has its own tests).
"""

from __future__ import annotations

import atexit
import shutil
import sys
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import allow_header_conformance, positive_data_acceptance

from app.server import supervisor
from app.server.main import create_app
from app.storage.pool import Pool
from tests.server.operate_support import OPERATOR, record_episode, settings_for

EXAMPLES_PER_OPERATION = 15
KNOWN_SCHEMA_GAPS = {
    "POST /api/players": "the spec says 1-32 characters with one non-space, but 'printable' "
    "(Python's str.isprintable, which the pool applies: 400 otherwise) has no JSON Schema form; "
    "every other check still runs on it.",
}

# The schema is loaded when the module is imported, so the app and its folder exist by then.
DATA = Path(tempfile.mkdtemp(prefix="navcoach-schema-test-"))
atexit.register(shutil.rmtree, DATA, ignore_errors=True)
SETTINGS = settings_for(DATA, f"sqlite:///{DATA / 'pool.db'}")
schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(SETTINGS))


def exit_at_once(run_id, request, app_settings, extra=()):
    return [sys.executable, "-c", "pass"]


@pytest.fixture(scope="module", autouse=True)
def seeded_pool():
    pool = Pool.from_url(SETTINGS.database_url)
    pool.upgrade()
    player = pool.create_player("ada")
    record_episode(pool, "human", "cluttered", [1.0, 2.0], "arrived", player.id)
    run = pool.create_run("cluttered", "ddpg", {"steps": 10})
    pool.heartbeat(run, "finished", step=10)
    pool.add_metrics(run, 1, {"reward": 1.0, "q": 2.0})
    pool.add_checkpoint(run, 1, str(DATA / "missing.pt"), {"arrivals": 0})
    yield
    pool.close()


@pytest.fixture(autouse=True)
def stand_in_learner(monkeypatch):
    monkeypatch.setattr(supervisor, "learner_command", exit_at_once)


@schema.parametrize()
@settings(
    max_examples=EXAMPLES_PER_OPERATION,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
def test_api_conforms_to_its_schema(case):
    # Starlette answers a 405 with the methods of the first route that matched the path only
    # (GET, not GET and POST, for /api/runs): a framework trait, not a fault of these routes.
    excluded = [allow_header_conformance]
    if case.operation.label in KNOWN_SCHEMA_GAPS:
        excluded.append(positive_data_acceptance)
    case.call_and_validate(headers=OPERATOR, excluded_checks=excluded)
