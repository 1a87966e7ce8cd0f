"""RFC 9457 problem details: every error the API returns is `application/problem+json`.

Routes raise `Problem` (or FastAPI's `HTTPException`, or fail request validation); the handlers
installed by `install_problem_handlers` turn each into a body with `type`, `title`, `status`,
`detail` and `instance` (the request path), plus extension members such as `errors` or `column`.
A body that is not JSON is an `invalid-json` problem naming the line and column. A request that is not
HTTP at all never reaches the app: `ProblemH11Protocol` (the server's HTTP/1.1 protocol) answers it with
a `malformed-http` problem, then closes the connection. `problem_openapi` makes the OpenAPI document
say so: every 4xx/5xx a route declares is problem+json only, and request validation's 422 is too.
"""

import json
import logging
from collections.abc import Mapping
from http import HTTPStatus
from typing import Any

import h11
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_TYPE_BASE = "urn:t3:problem:"

logger = logging.getLogger(__name__)


class ProblemPublic(BaseModel):
    """The problem+json body (RFC 9457); extension members appear beside the standard ones."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="a URI naming the kind of problem, e.g. urn:t3:problem:unknown-scenario")
    title: str
    status: int
    detail: str | None = None
    instance: str | None = Field(None, description="the request path that produced it")


class Problem(Exception):
    """An error with an HTTP status, raised by routes and dependencies; rendered as problem+json.

    `kind` becomes the `type` URI (`urn:t3:problem:<kind>`); `extensions` are extra members
    (RFC 9457 section 3.2), e.g. the column of an STL syntax error.
    """

    def __init__(
        self,
        status: int,
        kind: str,
        detail: str,
        *,
        title: str | None = None,
        headers: Mapping[str, str] | None = None,
        **extensions: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.kind = kind
        self.title = title or HTTPStatus(status).phrase
        self.detail = detail
        self.headers = dict(headers or {})
        self.extensions = extensions


def problem_response(
    request_path: str,
    status: int,
    kind: str,
    detail: str | None,
    *,
    title: str | None = None,
    headers: Mapping[str, str] | None = None,
    extensions: Mapping[str, Any] | None = None,
) -> JSONResponse:
    body: dict[str, Any] = {
        "type": PROBLEM_TYPE_BASE + kind if kind != "about:blank" else kind,
        "title": title or HTTPStatus(status).phrase,
        "status": status,
        "detail": detail,
        "instance": request_path,
    }
    body.update(extensions or {})
    return JSONResponse(body, status_code=status, headers=dict(headers or {}), media_type=PROBLEM_MEDIA_TYPE)


async def _on_problem(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, Problem)
    return problem_response(
        request.url.path,
        exc.status,
        exc.kind,
        exc.detail,
        title=exc.title,
        headers=exc.headers,
        extensions=exc.extensions,
    )


async def _on_http_exception(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code == 400 and isinstance(exc.__cause__, UnicodeDecodeError):
        # FastAPI's "There was an error parsing the body": JSON bytes that are not UTF-8
        bad = exc.__cause__
        return _invalid_json(
            request, f"byte 0x{bad.object[bad.start]:02x} at position {bad.start} is not UTF-8",
            bad.object, bad.start,
        )
    kind = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "about:blank")
    detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    return problem_response(request.url.path, exc.status_code, kind, detail, headers=exc.headers)


def _location(loc: tuple[Any, ...] | list[Any]) -> str:
    return ".".join(str(part) for part in loc)


def _line_and_column(document: str | bytes, position: int) -> tuple[int, int]:
    """1-based line and column of character (or byte) `position` in `document`."""
    before = document[:position]
    if isinstance(before, bytes):
        return before.count(b"\n") + 1, position - (before.rfind(b"\n") + 1) + 1
    return before.count("\n") + 1, position - (before.rfind("\n") + 1) + 1


def _invalid_json(request: Request, why: str, document: str | bytes, position: int) -> JSONResponse:
    line, column = _line_and_column(document, position)
    return problem_response(
        request.url.path, 422, "invalid-json",
        f"The request body is not valid JSON: {why} (line {line}, column {column}).",
        title="Request body is not valid JSON",
        extensions={"line": line, "column": column, "position": position},
    )


_JSON_KINDS = {list: "an array", str: "a string", bool: "a boolean", int: "a number", float: "a number", type(None): "null"}


def _not_a_json_object(request: Request, body: Any) -> JSONResponse:
    """The answer when the body as a whole is not an object: empty, not read as JSON, or another JSON value."""
    sent = request.headers.get("content-type")
    if body is None or body == b"":
        why = "this one is empty"
    elif isinstance(body, bytes):
        why = f"this one came as {sent!r}" if sent else "this one had no Content-Type"
    else:
        why = f"this one is {_JSON_KINDS.get(type(body), 'another JSON value')}"
    return problem_response(
        request.url.path, 422, "body-not-json-object",
        f"The request body must be a JSON object sent with `Content-Type: application/json` ({why}).",
        title="Request body is not a JSON object",
    )


async def _on_validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    raw = exc.errors()
    if len(raw) == 1 and raw[0].get("type") == "json_invalid":
        position = raw[0]["loc"][-1] if isinstance(raw[0]["loc"][-1], int) else 0
        return _invalid_json(request, (raw[0].get("ctx") or {}).get("error", "JSON decode error"), exc.body or "", position)
    if len(raw) == 1 and tuple(raw[0].get("loc", ())) == ("body",) and not isinstance(exc.body, dict):
        return _not_a_json_object(request, exc.body)
    errors = [
        {"loc": _location(error.get("loc", ())), "msg": error.get("msg", ""), "type": error.get("type", "")}
        for error in raw
    ]
    summary = "; ".join(f"{error['loc']}: {error['msg']}" for error in errors[:3])
    if len(errors) > 3:
        summary += f"; and {len(errors) - 3} more"
    return problem_response(
        request.url.path,
        422,
        "validation-error",
        summary or "The request is not valid.",
        title="Request validation failed",
        extensions={"errors": errors},
    )


class UnexpectedErrors:
    """ASGI middleware: an unhandled exception becomes a logged 500 problem, and the connection lives on.

    Starlette's own catch-all handler answers and then re-raises, so the server drops the keep-alive
    connection and the client's next request on it fails too; this one answers and returns. An error
    after the response started cannot be answered any more: it is re-raised (the stream is cut).
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception:
            if started:
                raise
            logger.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            response = problem_response(
                scope.get("path", ""), 500, "internal-error",
                "The server failed to handle this request; it has been logged.",
            )
            await response(scope, receive, send)


def install_problem_handlers(app: FastAPI) -> None:
    """The problem+json handlers; unexpected errors are `UnexpectedErrors`' (a middleware)."""
    app.add_exception_handler(Problem, _on_problem)
    app.add_exception_handler(StarletteHTTPException, _on_http_exception)
    app.add_exception_handler(RequestValidationError, _on_validation_error)


def readable_header(value: str) -> str:
    """The text a client meant by a header value, for a message: the server decodes header bytes as
    Latin-1, so UTF-8 sent by a client arrives as mojibake ('é' as 'Ã©') unless read back as UTF-8."""
    try:
        return value.encode("latin-1").decode("utf-8", errors="replace")
    except UnicodeEncodeError:
        return value


class ProblemH11Protocol(H11Protocol):
    """uvicorn's HTTP/1.1 protocol, answering a request that is not valid HTTP with a problem+json 400
    instead of a plain-text one. What h11 found wrong is not passed on by uvicorn, so the detail is general."""

    def send_400_response(self, msg: str) -> None:
        body = json.dumps({
            "type": PROBLEM_TYPE_BASE + "malformed-http",
            "title": "Malformed HTTP request",
            "status": 400,
            "detail": "The request is not valid HTTP/1.1 (its request line or a header could not be read); "
            "the server closes the connection.",
            "instance": None,
        }).encode()
        headers = [
            (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
            (b"content-length", str(len(body)).encode()),
            (b"connection", b"close"),
        ]
        for event in (h11.Response(status_code=400, headers=headers, reason=b"Bad Request"), h11.Data(data=body), h11.EndOfMessage()):
            self.transport.write(self.conn.send(event))
        self.transport.close()


PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ProblemPublic, "content": {PROBLEM_MEDIA_TYPE: {}}, "description": HTTPStatus(status).phrase}
    for status in (401, 404, 409, 413, 422, 429, 503)
}
"""OpenAPI `responses=` entries documenting the problem+json bodies."""


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {status: PROBLEM_RESPONSES[status] for status in statuses}


def problem_openapi(app: FastAPI) -> None:
    """Make `app`'s OpenAPI document describe its errors as they are sent: each declared error status
    problem+json only (FastAPI also lists the route's own application/json), and request validation's
    422, which FastAPI adds to every route with parameters, a problem too."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        document = build()
        problem = {"schema": {"$ref": "#/components/schemas/ProblemPublic"}}
        for operations in document.get("paths", {}).values():
            for operation in operations.values():
                for status, response in operation.get("responses", {}).items():
                    if status.isdigit() and int(status) >= 400:
                        response["content"] = {PROBLEM_MEDIA_TYPE: problem}
                        if status == "422":
                            response["description"] = "The request is not valid (a problem naming what and where)"
        schemas = document.setdefault("components", {}).setdefault("schemas", {})
        schemas.setdefault("ProblemPublic", ProblemPublic.model_json_schema(ref_template="#/components/schemas/{model}"))
        for unused in ("HTTPValidationError", "ValidationError"):
            schemas.pop(unused, None)
        app.openapi_schema = document
        return document

    app.openapi = openapi  # type: ignore[method-assign]
