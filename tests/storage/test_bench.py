"""The store benchmark runs end to end on a small size and reports each figure beside its
baseline, with the target verdict."""

from __future__ import annotations

import argparse

from app.storage import bench


def test_store_bench_reports_pool_and_baseline_figures():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    bench.configure(parser)
    args = parser.parse_args(
        ["--store-rows", "3000", "--store-batch", "250", "--store-rounds", "2",
         "--store-backends", "sqlite"]
    )  # fmt: skip
    body = bench.run_bench(args)
    table = [line for line in body.splitlines() if line.startswith("| SQLite")]
    assert len(table) == 2
    assert "bare `executemany`" in table[0] and "bare `SELECT`" in table[1]
    assert "≥ 20,000" in table[0] and "≥ 200,000" in table[1]
    assert "3,000 random transitions per variant" in body
