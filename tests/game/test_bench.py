"""The sim benchmark runs, compares like with like, and reports its targets."""

import argparse

from app.game import bench


def test_bench_smoke():
    args = argparse.Namespace(sim_steps=60, sim_worlds=["corridor"], quick=True)
    body = bench.run_bench(args)
    assert "| corridor | 60 |" in body
    assert ">= 500 control steps/s on one core" in body and "env overhead < 30%" in body
    assert "(same trajectory): yes" in body


def test_options_are_prefixed():
    parser = argparse.ArgumentParser()
    bench.configure(parser)
    options = [a.option_strings[0] for a in parser._actions if a.option_strings[0] != "-h"]
    assert options and all(o.startswith("--sim-") for o in options)
