"""ASGI middleware that guards every HTTP route before any of it reads a body.

``BodyCap`` answers 413 to a body above ``NAVCOACH_MAX_BODY_BYTES``: at once when the
declared ``Content-Length`` is too large (nothing is read), and for a body sent without one
(chunked) as soon as the bytes received pass the cap. ``OperatorFirst`` checks the operator
token of requests to operator routes before the route parses its body, so an unauthenticated
client cannot make the server read and parse anything.
"""

from __future__ import annotations

from fastapi import FastAPI, HTTPException
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.server.auth import check_operator
from app.server.errors import error_response, operations


def _too_large(max_bytes: int) -> HTTPException:
    return HTTPException(413, f"request body larger than {max_bytes} bytes")


class BodyCap:
    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            return await _send_error(scope, receive, send, _too_large(self.max_bytes))
        received = 0

        async def capped() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise _too_large(self.max_bytes)  # answered 413 by the app's handlers
            return message

        await self.app(scope, capped, send)


class OperatorFirst:
    """Runs the operator check of the operations whose spec names the operator token before
    the route itself (which parses the body first, then solves its dependencies)."""

    def __init__(self, app: ASGIApp, fastapi_app: FastAPI) -> None:
        self.app = app
        self._fastapi = fastapi_app
        self._routes: list | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and self._is_operator_route(scope):
            headers = dict(scope["headers"])
            authorization = headers.get(b"authorization", b"").decode("latin-1")
            scheme, _, token = authorization.partition(" ")
            bearer = token.strip() if scheme.lower() == "bearer" else None
            try:
                await run_in_threadpool(check_operator, self._fastapi.state.operator_auth, bearer)
            except HTTPException as exc:
                return await _send_error(scope, receive, send, exc)
        await self.app(scope, receive, send)

    def _is_operator_route(self, scope: Scope) -> bool:
        method, path = scope["method"], scope["path"]
        return any(
            op.secured and op.method == method and op.path.match(path)
            for op in operations(self._fastapi)
        )


async def _send_error(scope: Scope, receive: Receive, send: Send, exc: HTTPException) -> None:
    response = error_response(exc.status_code, str(exc.detail), exc.headers)
    await response(scope, receive, send)


def install(app: FastAPI, max_body_bytes: int) -> None:
    """Add both (the body cap outermost, so a declared oversize body is refused first)."""
    app.add_middleware(OperatorFirst, fastapi_app=app)
    app.add_middleware(BodyCap, max_bytes=max_body_bytes)
