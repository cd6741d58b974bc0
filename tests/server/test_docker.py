"""What can be checked of docker/ without a Docker engine: the files parse, the commands they
run exist and accept their arguments, and the variables they set are the ones the app reads."""

from __future__ import annotations

import argparse
import importlib
import json
import shlex
import tomllib
from pathlib import Path

import pytest
from sqlalchemy.engine import make_url

from app.cli import COMMANDS
from app.settings import ENV_PREFIX, Settings

yaml = pytest.importorskip("yaml", reason="PyYAML parses the compose file")

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, with line continuations joined and comments dropped."""
    logical, current = [], ""
    for line in (DOCKER / "Dockerfile").read_text().splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        current += " " + stripped.removesuffix("\\").strip()
        if not stripped.endswith("\\"):
            logical.append(current.strip())
            current = ""
    assert current == "", "Dockerfile ends inside a continued line"
    return [(text.split(None, 1)[0].upper(), text.split(None, 1)[1]) for text in logical]


def env_pairs(args: str) -> dict[str, str]:
    return dict(token.split("=", 1) for token in shlex.split(args))


def settings_keys() -> set[str]:
    """The variables Settings.from_env actually looks up."""

    class Recorder(dict):
        seen: set[str] = set()

        def get(self, key, default=None):
            self.seen.add(key)
            return default

    recorder = Recorder()
    Settings.from_env(recorder)
    return recorder.seen


def check_navcoach_command(argv: list[str]) -> argparse.Namespace:
    """``argv`` runs the installed ``navcoach`` script with a real command and valid options."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert Path(argv[0]).name in project["scripts"], f"{argv[0]} is not a project script"
    assert argv[0].startswith(".venv/bin/"), "the image runs the virtualenv that make setup built"
    name, *options = argv[1:]
    assert name in COMMANDS, f"navcoach has no command {name!r}"
    parser = argparse.ArgumentParser()
    importlib.import_module(COMMANDS[name][0]).configure(parser)
    return parser.parse_args(options)


def test_dockerfile_runs_the_readme_install():
    instructions = dockerfile_instructions()
    kinds = [kind for kind, _ in instructions]
    assert kinds[0] == "FROM" and "python:3.11" in instructions[0][1]
    runs = [args for kind, args in instructions if kind == "RUN"]
    assert any(shlex.split(args)[:2] == ["make", "setup"] for args in runs)
    makefile = (ROOT / "Makefile").read_text()
    assert "setup: $(STAMP)" in makefile and "serve: $(STAMP)" in makefile
    assert "pip install --quiet -e '.[dev]'" in makefile
    assert "make serve" in (ROOT / "README.md").read_text()
    assert ("WORKDIR", "/app") in instructions and ("COPY", ". /app") in instructions


def test_dockerfile_command_and_environment_are_the_apps():
    instructions = dockerfile_instructions()
    (cmd,) = [json.loads(args) for kind, args in instructions if kind == "CMD"]
    args = check_navcoach_command(cmd)
    exposed = {int(args) for kind, args in instructions if kind == "EXPOSE"}
    assert exposed == {args.port} and args.host == "0.0.0.0"
    env: dict[str, str] = {}
    for kind, text in instructions:
        if kind == "ENV":
            env.update(env_pairs(text))
    ours = {key for key in env if key.startswith(ENV_PREFIX)}
    assert ours and ours <= settings_keys(), (
        f"not read by app/settings.py: {ours - settings_keys()}"
    )
    volumes = [json.loads(args) for kind, args in instructions if kind == "VOLUME"]
    assert [env[ENV_PREFIX + "DATA_DIR"]] in volumes
    (health,) = [args for kind, args in instructions if kind == "HEALTHCHECK"]
    assert "/api/health" in health


def test_compose_runs_server_on_postgres_with_a_checkpoint_volume():
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    db, server = compose["services"]["db"], compose["services"]["server"]
    assert (DOCKER / server["build"]["context"] / server["build"]["dockerfile"]).is_file()
    assert db["image"].startswith("postgres:")
    assert server["depends_on"]["db"]["condition"] == "service_healthy"

    env = server["environment"]
    assert set(env) <= settings_keys(), f"not read by app/settings.py: {set(env) - settings_keys()}"
    url = make_url(env[ENV_PREFIX + "DATABASE_URL"])
    assert url.get_backend_name() == "postgresql" and url.host == "db"
    importlib.import_module(url.get_driver_name())  # the driver the URL names is installed
    db_env = db["environment"]
    assert (url.username, url.password, url.database) == (
        db_env["POSTGRES_USER"], db_env["POSTGRES_PASSWORD"], db_env["POSTGRES_DB"],
    )  # fmt: skip

    args = check_navcoach_command(server["command"])
    assert f"8000:{args.port}" in server["ports"]
    mounts = dict(volume.split(":", 1)[::-1] for volume in server["volumes"])
    data_volume = mounts[env[ENV_PREFIX + "DATA_DIR"]]
    assert data_volume in compose["volumes"], "checkpoints live on a named, persistent volume"
    assert any(v.endswith(":/var/lib/postgresql/data") for v in db["volumes"])


def test_build_context_leaves_out_local_state():
    ignored = (DOCKER / "Dockerfile.dockerignore").read_text().split()
    assert {".venv", "data", ".git"} <= set(ignored)
