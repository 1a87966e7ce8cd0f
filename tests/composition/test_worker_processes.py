"""`t3 serve`'s worker supervision in-process: its wake line reaches every worker, from any thread; the
default number of workers follows the cores this process may use."""

import asyncio
import sys
import threading
import time

from app.composition.serving import default_worker_count
from app.composition.worker_processes import WorkerProcesses


def test_wake_writes_a_line_to_every_running_workers_stdin_from_another_thread(tmp_path):
    record = tmp_path / "lines"
    command = [sys.executable, "-c", f"import sys\nfor line in sys.stdin: open({str(record)!r}, 'a').write('line\\n')"]

    async def main() -> int:
        workers = WorkerProcesses(2, command, grace_seconds=1.0)
        running = asyncio.create_task(workers.run())
        while len(workers._running) < 2:
            await asyncio.sleep(0.02)
        thread = threading.Thread(target=workers.wake)  # as the API's POST route does, from its thread pool
        thread.start()
        thread.join()
        deadline = time.monotonic() + 10
        while (not record.exists() or record.read_text().count("line") < 2) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        workers.stop()
        await asyncio.wait_for(running, 10)
        return record.read_text().count("line")

    assert asyncio.run(main()) == 2


def test_serve_starts_two_workers_where_it_may_use_more_than_one_core(monkeypatch):
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1, 2, 3})
    assert default_worker_count() == 2
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0})
    assert default_worker_count() == 1
