"""docs/operating.md's REST table names every route of the OpenAPI spec, and no route that is
gone: session 30 found five routes the table had never listed."""

from __future__ import annotations

import re
from pathlib import Path

from app.server.main import create_app
from tests.server.operate_support import settings_for

OPERATING = Path(__file__).resolve().parents[2] / "docs" / "operating.md"


def _normalised(path: str) -> str:
    return re.sub(r"\{[^}]*\}", "{}", path.split("?")[0])


def _expand(span: str, method: str, previous: list[str]) -> tuple[str, list[str]]:
    """One code span of the table's first column: ``METHOD /path``, ``/path`` (the span before's
    method), or ``.../tail`` (each of the span before's paths with its end replaced from where
    the tail's first segment stands, or its last segment); ``{a\\|b}`` is either segment."""
    if span.split()[0].isupper():
        method, span = span.split(maxsplit=1)
    if span.startswith("..."):
        tail = span[3:].strip("/").split("/")
        paths = []
        for before in previous:
            base = before.strip("/").split("/")
            cut = len(base) - 1 - base[::-1].index(tail[0]) if tail[0] in base else len(base) - 1
            paths.append("/" + "/".join(base[:cut] + tail))
    else:
        paths = [span]
    expanded = []
    for path in paths:
        choice = re.search(r"\{([^}]*\\\|[^}]*)\}", path)
        if choice is None:
            expanded.append(path)
        else:
            expanded += [path.replace(choice.group(0), o) for o in choice.group(1).split("\\|")]
    return method, expanded


def documented_routes() -> set[tuple[str, str]]:
    text = OPERATING.read_text()
    table = text.split("## REST API", 1)[1].split("\n\n", 1)[0]
    routes = set()
    for line in table.splitlines()[3:]:  # the heading, the header row and the rule
        method, previous = "GET", []
        for span in re.findall(r"`([^`]+)`", line.split(" | ")[0]):
            method, previous = _expand(span, method, previous)
            routes |= {(method, _normalised(path)) for path in previous}
    return routes


def test_the_rest_table_lists_every_route_and_only_those(tmp_path):
    settings = settings_for(tmp_path, f"sqlite:///{tmp_path / 'pool.db'}")
    spec = create_app(settings).openapi()["paths"]  # the routes, without starting the app
    served = {(m.upper(), _normalised(p)) for p, ops in spec.items() for m in ops}
    documented = documented_routes()
    assert served - documented == set(), "routes missing from docs/operating.md's REST table"
    assert documented - served == set(), "docs/operating.md lists routes the server lacks"
