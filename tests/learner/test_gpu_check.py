"""scripts/gpu-check: its CPU part runs here, its CUDA part says it was skipped; its short
training run works (on the CPU here, the same code on CUDA there)."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from app.learner.config import PRESETS

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "gpu-check"


def test_cpu_part_runs_and_cuda_part_is_skipped_clearly():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--seconds", "0.2", "--hidden", "16", "--batch", "16"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    for preset in PRESETS:
        assert f"| {preset} | " in done.stdout
    if not torch.cuda.is_available():
        assert "no CUDA device: skipping the CUDA part" in done.stdout
        assert "| td3fd | " in done.stdout and "skipped |" in done.stdout


@pytest.mark.parametrize("preset", ["td3fd"])
def test_the_short_run_finishes(preset):
    loader = importlib.machinery.SourceFileLoader("gpu_check", str(SCRIPT))
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader("gpu_check", loader))
    loader.exec_module(module)
    assert module.short_run(preset, 80, 16, device="cpu") == "finished"
