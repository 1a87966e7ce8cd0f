"""RFC 9457 problem details: every error the API returns is `application/problem+json`.

Routes raise `Problem` (or FastAPI's `HTTPException`, or fail request validation); the handlers
installed by `install_problem_handlers` turn each into a body with `type`, `title`, `status`,
`detail` and `instance` (the request path), plus extension members such as `errors` or `column`.
"""

import logging
from collections.abc import Mapping
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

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
    kind = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "about:blank")
    detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    return problem_response(request.url.path, exc.status_code, kind, detail, headers=exc.headers)


def _location(loc: tuple[Any, ...] | list[Any]) -> str:
    return ".".join(str(part) for part in loc)


async def _on_validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = [
        {"loc": _location(error.get("loc", ())), "msg": error.get("msg", ""), "type": error.get("type", "")}
        for error in exc.errors()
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


PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ProblemPublic, "content": {PROBLEM_MEDIA_TYPE: {}}, "description": HTTPStatus(status).phrase}
    for status in (401, 404, 409, 413, 422, 429, 503)
}
"""OpenAPI `responses=` entries documenting the problem+json bodies."""


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {status: PROBLEM_RESPONSES[status] for status in statuses}
