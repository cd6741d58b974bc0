"""``navcoach serve`` prints one URL to open: the app's. viser's banner (its loopback port)
goes to the debug log only, and nothing else on the console names another port."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.server.game_server import free_port

pytestmark = pytest.mark.slow

START_TIMEOUT_S = 60.0
URL = re.compile(r"(?:https?|wss?)://[\w.\-]+:(\d+)")


def test_serve_prints_only_the_apps_url(tmp_path):
    port = free_port()
    env = {
        **os.environ,
        "NAVCOACH_DATA_DIR": str(tmp_path / "data"),
        "NAVCOACH_OPERATOR_TOKEN": "console-test-token",
        "PYTHONPATH": str(Path(__file__).resolve().parents[2]),
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2):
                    break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError("navcoach serve did not start") from None
                time.sleep(0.2)
    finally:
        server.send_signal(signal.SIGINT)
        console, _ = server.communicate(timeout=30)
    assert f"open http://127.0.0.1:{port}/ to play" in console
    ports = {int(p) for p in URL.findall(console)}
    assert ports == {port}, console
    assert "viser" not in console.lower(), console
