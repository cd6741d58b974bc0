"""``navcoach bench``: each benchmark rewrites only its own section of the document, and every
section of one run names the commit as it was before the run wrote anything."""

from __future__ import annotations

import argparse
import sys
import types

from app import bench


def fake_bench(name: str, body: str) -> str:
    module = types.ModuleType(f"fake_bench_{name}")
    module.run_bench = lambda args: body
    sys.modules[module.__name__] = module
    return module.__name__


def test_sections_are_replaced_in_place_with_the_commit_from_before_the_run(tmp_path, monkeypatch):
    doc = tmp_path / "benchmarks.md"
    monkeypatch.setattr(bench, "BENCHES", {"a": fake_bench("a", "A1"), "b": fake_bench("b", "B1")})
    commits = iter(["abc1234", "abc1234-dirty", "abc1234-dirty", "abc1234-dirty"])
    monkeypatch.setattr(bench, "source_commit", lambda: next(commits))
    args = argparse.Namespace(which="all", no_write=False, doc=doc)
    assert bench.run(args) == 0
    text = doc.read_text()
    assert text.startswith(bench.HEADER)
    assert text.index("A1") < text.index("B1")
    assert text.count("commit abc1234  \n") == 2 and "-dirty" not in text

    monkeypatch.setattr(bench, "BENCHES", {"a": fake_bench("a", "A2"), "b": "unused"})
    bench.run(argparse.Namespace(which="a", no_write=False, doc=doc))
    text = doc.read_text()
    assert "A2" in text and "A1" not in text and "B1" in text
    assert text.count("<!-- bench:a -->") == 1 and "commit abc1234-dirty" in text
