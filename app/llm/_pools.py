"""`ConnectionPools`: the HTTP connections of one `LlmClient`, split over several small httpx2 pools.

httpcore's pool scans all its connections and queued requests each time a request is queued or
released, so the per-request cost grows with the number in flight: with 200 plans in flight on one pool
of 512 that scan was about a third of the client's CPU (bench/cascade_bench.py). Pools of at most
`POOL_CONNECTIONS` keep that cost flat; each request goes to the pool with the fewest requests in
flight, so one plan at a time keeps reusing one keep-alive connection.
"""

import contextlib
import functools
import ssl
from collections.abc import AsyncIterator

import httpx2

from app.llm._errors import LlmConfigError

POOL_CONNECTIONS = 32


@functools.cache
def _ssl_context() -> ssl.SSLContext:
    """The CA bundle loaded once per process (about 20 ms), shared by every client made in it."""
    return httpx2.create_ssl_context()


class ConnectionPools:
    """At most `max_connections` connections in all; every one of them may stay open for keep-alive.

    Keep-alive for all of them matters: 200 plans in flight finish a call together and send the next one
    together, and a smaller keep-alive limit would make each wave open most of its connections anew.
    """

    def __init__(self, max_connections: int) -> None:
        if max_connections < 1:
            raise LlmConfigError(f"max_connections (T3_LLM_MAX_CONNECTIONS) must be at least 1, not {max_connections}")
        count = -(-max_connections // POOL_CONNECTIONS)
        sizes = [max_connections // count + (index < max_connections % count) for index in range(count)]
        self._clients = [
            httpx2.AsyncClient(
                verify=_ssl_context(),
                limits=httpx2.Limits(max_connections=size, max_keepalive_connections=size),
                follow_redirects=False,
            )
            for size in sizes
        ]
        self._in_flight = [0] * count
        self.sizes = tuple(sizes)  # the connection limit of each pool; they sum to max_connections

    @contextlib.asynccontextmanager
    async def stream(self, method: str, url: str, **kwargs: object) -> AsyncIterator[httpx2.Response]:
        """`httpx2.AsyncClient.stream` on the least busy pool, counted in flight until the body is closed."""
        index = min(range(len(self._clients)), key=self._in_flight.__getitem__)
        self._in_flight[index] += 1
        try:
            async with self._clients[index].stream(method, url, **kwargs) as response:  # type: ignore[arg-type]
                yield response
        finally:
            self._in_flight[index] -= 1

    async def aclose(self) -> None:
        for client in self._clients:
            await client.aclose()
