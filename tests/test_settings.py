"""Settings from the environment, checked: the operator label the moderation audit log names
and the SQLite busy timeout."""

from __future__ import annotations

import pytest

from app.settings import Settings


def test_operator_label_defaults_and_comes_from_the_environment():
    assert Settings.from_env({}).operator_label == "operator"
    assert Settings.from_env({"NAVCOACH_OPERATOR_LABEL": " night shift "}).operator_label == (
        "night shift"
    )


@pytest.mark.parametrize("bad", ["", "   ", "x" * 65, "tab\there"])
def test_a_bad_operator_label_is_refused_with_the_variable_named(bad):
    with pytest.raises(ValueError, match="NAVCOACH_OPERATOR_LABEL"):
        Settings.from_env({"NAVCOACH_OPERATOR_LABEL": bad})


def test_the_sqlite_busy_timeout_comes_from_the_environment_and_must_be_positive():
    assert Settings.from_env({}).sqlite_busy_timeout_ms == 60_000
    env = {"NAVCOACH_SQLITE_BUSY_TIMEOUT_MS": "2500"}
    assert Settings.from_env(env).sqlite_busy_timeout_ms == 2500
    with pytest.raises(ValueError, match="NAVCOACH_SQLITE_BUSY_TIMEOUT_MS must be at least 1"):
        Settings.from_env({"NAVCOACH_SQLITE_BUSY_TIMEOUT_MS": "0"})
