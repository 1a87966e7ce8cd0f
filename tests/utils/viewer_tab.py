"""A replay-page tab spoken to at viser's protocol level: what the page sends a tab, without a browser."""

from __future__ import annotations

import asyncio
import json
import re
import threading
from collections.abc import Iterator

import msgspec
import viser
import websockets
import zstandard


_PROBE_NONCE = re.compile(rb"t3-page-link', '([0-9a-f]{32}):'")


def _requests_for_storage(message) -> Iterator[str]:
    """The request ids of every localStorage read inside a decoded server message (batches nest)."""
    if isinstance(message, dict):
        if message.get("type") == "LocalStorageGetItemRequestMessage":
            yield message["request_uuid"]
        for value in message.values():
            yield from _requests_for_storage(value)
    elif isinstance(message, list):
        for value in message:
            yield from _requests_for_storage(value)


class ProtocolTab:
    """A websocket client speaking viser's protocol just enough to be a connected tab (no rendering).

    viser counts a tab as connected after its first camera report; the tab then drains what the
    server sends, and answers the session's link probe as a browser at `?plan=<plan>&token=<token>`
    would (the probe's script stores `<nonce>:<the query as JSON>`; the tab sends that back when the
    server reads it). Used to test the server side without a browser.
    """

    def __init__(self, port: int, plan: str | None = None, token: str | None = None) -> None:
        self.port = port
        self.query = {name: value for name, value in (("plan", plan), ("token", token)) if value is not None}
        self._nonce: str | None = None
        self.received: list[bytes] = []  # every decoded message the server sent this tab
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    async def _run(self) -> None:
        async with websockets.connect(
            f"ws://127.0.0.1:{self.port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None
        ) as ws:
            await ws.send(msgspec.msgpack.encode({
                "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [5.0, 5.0, 14.0],
                "fov": 1.0, "near": 0.01, "far": 1000.0, "image_height": 720, "image_width": 1280,
                "look_at": [5.0, 5.0, 0.0], "up_direction": [0.0, 0.0, 1.0],
            }))
            self._ready.set()
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(frame, bytes):
                    await self._receive(ws, frame)

    async def _receive(self, ws, frame: bytes) -> None:
        # viser's frame: [8 bytes size][8 bytes compressed size][zstd msgpack][binary buffers]
        compressed = int.from_bytes(frame[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                        max_output_size=int.from_bytes(frame[:8], "little"))
        self.received.append(inner + frame[16 + compressed:])
        nonce = _PROBE_NONCE.search(inner)
        if nonce:
            self._nonce = nonce.group(1).decode()
        if b"LocalStorageGetItemRequestMessage" not in inner:
            return
        for request_uuid in _requests_for_storage(msgspec.msgpack.decode(inner)):
            value = f"{self._nonce}:{json.dumps(self.query)}" if self._nonce else None
            await ws.send(msgspec.msgpack.encode({
                "type": "LocalStorageGetItemResponseMessage", "value": value, "error": None,
                "request_uuid": request_uuid,
            }))

    def __enter__(self) -> "ProtocolTab":
        self._thread.start()
        assert self._ready.wait(10), "the protocol tab could not connect"
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5)
