"""JSON errors for every failure, and the OpenAPI spec says so.

Clients get ``{"detail": "<message>"}`` with the status that names the fault: 400 for bad
parameters (FastAPI's 422 is folded into 400 so one code means "fix your request"), 401/403
for operator actions, 404 for unknown ids. An unexpected exception is logged here with its
trace and answered with a plain 500 message: no stack trace reaches a client.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger(__name__)

INTERNAL_ERROR_MESSAGE = "internal server error; the operator can find the cause in the server log"
ERROR_SCHEMA_NAME = "Error"
MAX_ECHO = 80
"""Characters of a rejected value repeated in the error message."""


class ErrorBody(BaseModel):
    """What every error response carries."""

    detail: str


class NotFound(LookupError):
    """An id in the path names nothing; answered with 404."""


class BadRequest(ValueError):
    """A parameter is wrong in a way the type checks cannot see; answered with 400."""


def error_response(status: int, detail: str, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": detail}, headers=headers)


def _describe_validation(exc: RequestValidationError) -> str:
    """One line per bad field, naming where it is (query, path, body) and what is wrong."""
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()))
        given = err.get("input")
        shown = f" (got {given!r})" if isinstance(given, str | int | float) else ""
        parts.append(f"{where}: {err.get('msg', 'invalid')}{shown[:MAX_ECHO]}")
    return "bad parameters: " + "; ".join(parts) if parts else "bad parameters"


async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    headers = getattr(exc, "headers", None)
    if exc.status_code == 405:
        headers = {**(headers or {}), "Allow": ", ".join(_allowed_methods(request))}
    return error_response(exc.status_code, str(exc.detail), headers)


def _allowed_methods(request: Request) -> list[str]:
    """Every method the spec gives this path (Starlette names only the first route that
    matched it: GET for /api/runs, although POST is there too)."""
    path = request.url.path
    return sorted({op.method for op in operations(request.app) if op.path.match(path)})


@dataclass(frozen=True)
class Operation:
    path: re.Pattern
    method: str
    secured: bool
    """The operation needs the operator token (its spec names a security scheme)."""


def operations(app: FastAPI) -> list[Operation]:
    """Every operation of the app's OpenAPI spec, with its path as a regex (computed once)."""
    found = getattr(app.state, "operations", None)
    if found is None:
        found = [
            Operation(
                re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(path)) + "$"),
                method.upper(),
                bool(operation.get("security")),
            )
            for path, ops in app.openapi().get("paths", {}).items()
            for method, operation in ops.items()
        ]
        app.state.operations = found
    return found


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    return error_response(400, _describe_validation(exc))


async def _not_found(request: Request, exc: NotFound) -> JSONResponse:
    return error_response(404, str(exc))


async def _bad_request(request: Request, exc: ValueError) -> JSONResponse:
    return error_response(400, str(exc))


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, INTERNAL_ERROR_MESSAGE)


def _openapi_with_json_errors(app: FastAPI) -> dict:
    """The spec FastAPI builds, with 422 replaced by the 400 this module actually sends and
    every other error status documented as the same JSON body."""
    if app.openapi_schema:
        return app.openapi_schema
    spec = get_openapi(title=app.title, version=app.version, routes=app.routes)
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    schemas[ERROR_SCHEMA_NAME] = ErrorBody.model_json_schema()
    ref = {"$ref": f"#/components/schemas/{ERROR_SCHEMA_NAME}"}
    error = {"content": {"application/json": {"schema": ref}}}
    for operations in spec.get("paths", {}).values():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            if responses.pop("422", None) is not None:
                responses["400"] = {"description": "Bad parameters", **error}
            responses["default"] = {"description": "Error (401/403/404/409/429/500)", **error}
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    app.openapi_schema = spec
    return spec


def install(app: FastAPI) -> None:
    """Register the handlers and the spec rewrite on ``app`` (called once by create_app)."""
    from app.storage.pool import PoolError

    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(NotFound, _not_found)
    app.add_exception_handler(BadRequest, _bad_request)
    app.add_exception_handler(PoolError, _bad_request)
    app.add_exception_handler(Exception, _unexpected)
    app.openapi = lambda: _openapi_with_json_errors(app)
