"""What streaming costs the planner's process: the CPU time to read one reply, streamed or whole.

A reply of N tokens comes as N server-sent events (one token each, as vLLM, llama.cpp and OpenAI send
them) or as one JSON body. Both are read through the client's own reader (`app.llm._stream.read_reply`)
from an in-memory response, so only the client's work is timed: no server, no network.

    .venv/bin/python bench/llm_stream_bench.py [--tokens N ...] [--repeat N] [--out PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

import httpx2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO_ROOT = Path(__file__).resolve().parents[1]
RESULTS = REPO_ROOT / "bench" / "results" / "llm_stream_bench.json"

from app.llm._stream import read_reply

TOKEN = "abc "  # four characters, about one token


def streamed_body(tokens: int) -> bytes:
    head = {"id": "c", "object": "chat.completion.chunk", "created": 0, "model": "m"}
    events = [
        b"data: " + json.dumps({**head, "choices": [{"index": 0, "delta": {"content": TOKEN}, "finish_reason": None}]}).encode()
        for _ in range(tokens)
    ]
    events.append(b"data: " + json.dumps({**head, "choices": [{"index": 0, "delta": {}, "finish_reason": "stop"}]}).encode())
    events.append(b"data: [DONE]")
    return b"\n\n".join(events) + b"\n\n"


def whole_body(tokens: int) -> bytes:
    return json.dumps({"choices": [{"index": 0, "message": {"content": TOKEN * tokens}, "finish_reason": "stop"}]}).encode()


async def read_once(body: bytes, content_type: str, tokens: int, chunk_bytes: int) -> float:
    """CPU seconds to read `body`, delivered in `chunk_bytes` pieces as a network would."""

    async def pieces():
        for start in range(0, len(body), chunk_bytes):
            yield body[start : start + chunk_bytes]

    response = httpx2.Response(200, headers={"content-type": content_type}, content=pieces())
    started = time.process_time()
    read = await read_reply(response, tokens, first_byte_s=10, idle_s=10, progress=None)
    spent = time.process_time() - started
    assert read.data is not None and read.data["choices"][0]["message"]["content"] == TOKEN * tokens
    return spent


async def measure(token_counts: list[int], repeat: int) -> list[dict]:
    rows = []
    for tokens in token_counts:
        streamed, whole = streamed_body(tokens), whole_body(tokens)
        # An event per read for the stream (a token at a time); 16 KiB reads for the whole body.
        stream_s = [await read_once(streamed, "text/event-stream", tokens, len(streamed) // tokens) for _ in range(repeat)]
        whole_s = [await read_once(whole, "application/json", tokens, 16384) for _ in range(repeat)]
        rows.append({
            "tokens": tokens, "streamed_bytes": len(streamed), "whole_bytes": len(whole),
            "streamed_cpu_ms_median": statistics.median(stream_s) * 1000,
            "whole_cpu_ms_median": statistics.median(whole_s) * 1000,
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tokens", type=int, nargs="+", default=[500, 2000, 8192], help="reply lengths in tokens")
    parser.add_argument("--repeat", type=int, default=7, help="reads per length (the median is reported)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results JSON")
    args = parser.parse_args()
    rows = asyncio.run(measure(args.tokens, args.repeat))
    print(f"{'tokens':>8} {'streamed KiB':>13} {'streamed CPU ms':>16} {'whole CPU ms':>13} {'per token µs':>13}")
    for row in rows:
        per_token = row["streamed_cpu_ms_median"] * 1000 / row["tokens"]
        print(f"{row['tokens']:>8} {row['streamed_bytes'] / 1024:>13.0f} {row['streamed_cpu_ms_median']:>16.2f} "
              f"{row['whole_cpu_ms_median']:>13.2f} {per_token:>13.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"bench": "llm_stream", "python": sys.version.split()[0], "rows": rows}, indent=2) + "\n")
    print(f"\nwrote {args.out.relative_to(REPO_ROOT) if args.out.is_relative_to(REPO_ROOT) else args.out}")


if __name__ == "__main__":
    main()
