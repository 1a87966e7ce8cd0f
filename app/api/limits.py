"""Request limits applied before any route sees a request: the body size (a declared Content-Length
or a streamed (chunked) body over the limit gets 413 problem+json) and NUL characters in the URL (422)."""

from urllib.parse import unquote_to_bytes

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.problems import problem_response


class BodySizeLimit:
    """ASGI middleware: buffers request bodies up to `max_body_bytes` and refuses larger ones.

    Buffering is what makes the streamed case answerable: the limit is known to be exceeded before
    the route starts, so the client always gets a clean 413 instead of a half-parsed request.
    """

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_body_bytes:
            await self._refuse(scope, receive, send, f"declared Content-Length {int(declared)} bytes")
            return

        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > self.max_body_bytes:
                await self._refuse(scope, receive, send, f"more than {self.max_body_bytes} bytes were sent")
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break

        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, what: str) -> None:
        response = problem_response(
            scope.get("path", ""),
            413,
            "body-too-large",
            f"The request body is too large: {what}; the limit is {self.max_body_bytes} bytes.",
            extensions={"max_body_bytes": self.max_body_bytes},
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)


class RefuseNulInUrl:
    """ASGI middleware: a NUL character in the path or the query string is a 422 problem.

    No route has a use for one, and PostgreSQL refuses NUL in text: without this, a NUL in a plan id or
    a filter would reach the database and fail there.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            where = None
            if "\x00" in scope.get("path", ""):
                where = "the URL path"
            elif b"\x00" in unquote_to_bytes(scope.get("query_string", b"")):
                where = "the query string"
            if where is not None:
                response = problem_response(
                    scope.get("path", "").replace("\x00", "%00"),
                    422,
                    "nul-character",
                    f"{where[0].upper()}{where[1:]} contains a NUL character (%00); no parameter of this API can hold one.",
                    title="NUL character in the URL",
                )
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)
