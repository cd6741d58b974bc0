"""``navcoach serve``: the whole application (pages, API, websockets, viser relay) on one port."""

from __future__ import annotations

import argparse
import sys

from app.settings import Settings

WS_MAX_FRAME = 2**20
"""Largest websocket frame uvicorn accepts (viser's client sends camera and GUI updates;
control messages are capped far lower by the game itself)."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="interface to listen on")
    parser.add_argument("--port", type=int, default=8000, help="port to listen on")
    parser.add_argument("--log-level", default="info", help="uvicorn log level")


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.server.main import create_app

    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    settings = Settings.from_env()
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    print(f"navcoach: open http://{shown}:{args.port}/ to play", file=sys.stderr, flush=True)
    uvicorn.run(
        create_app(settings),
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        ws_max_size=WS_MAX_FRAME,
    )
    return 0
