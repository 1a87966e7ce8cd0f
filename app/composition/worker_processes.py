"""`t3 serve`'s planning: `t3 worker` subprocesses it starts, restarts when one dies and stops with itself.

Planning is CPU-bound; run in the API's process it would hold the GIL while requests wait. Each worker is
`python -m app worker` with serve's environment, data folder and runner, and:
- a lower CPU priority (niceness 10), so that on a small machine requests do not queue behind planning;
- a process group of its own: a terminal's Ctrl-C reaches serve alone, which sends each worker one SIGTERM
  (a second signal would end the worker's grace period and re-queue its in-flight plans);
- a pipe as its standard input (`--stop-when-stdin-closes`): when serve dies without stopping it, the
  pipe closes and the worker stops as on SIGTERM instead of running on without a supervisor; a line on it
  (`wake()`, at every plan the API queues) has an idle worker claim at once, not after its idle wait.
A worker that exits while serve runs is started again after a delay that grows while it keeps dying soon
after its start. Its plans are re-queued by the new worker's start (this host's dead worker pids).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from pathlib import Path

log = logging.getLogger(__name__)

RESTART_DELAYS_S = (0.5, 1.0, 2.0, 5.0, 10.0, 30.0)
STEADY_RUN_S = 60.0  # a worker that ran this long before it exited restarts after the first delay again
KILL_MARGIN_S = 10.0  # past its grace period, a worker that has not exited after SIGTERM is killed
# Planning (and the controller sandboxes it starts, which inherit it) yields the cores to the API: at
# niceness 10 a busy worker gets about a tenth of the scheduler's weight of the API when both want a core.
WORKER_NICENESS = 10


def worker_command(data_dir: Path, runner: str) -> list[str]:
    """The command line of one supervised worker, at a lower CPU priority than the API (`nice`)."""
    return ["nice", "-n", str(WORKER_NICENESS), sys.executable, "-m", "app", "worker", "--data-dir", str(data_dir), "--runner", runner,
            "--stop-when-stdin-closes"]


class WorkerProcesses:
    """`count` worker processes running `command`, kept running until `stop()`."""

    def __init__(self, count: int, command: list[str], *, grace_seconds: float) -> None:
        self.count = count
        self.command = command
        self.grace_seconds = grace_seconds
        self._stopping = asyncio.Event()
        self._running: dict[int, asyncio.subprocess.Process] = {}
        self._loop: asyncio.AbstractEventLoop | None = None

    def wake(self) -> None:
        """A plan was queued: tell every worker to claim now. Callable from any thread (the API's routes)."""
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._write_wake_line)

    def _write_wake_line(self) -> None:
        for process in self._running.values():
            stdin = process.stdin
            # A line still unsent (the pipe full: the worker is not reading) wakes it as well as two would.
            if stdin is not None and not stdin.is_closing() and not stdin.transport.get_write_buffer_size():
                stdin.write(b"\n")

    def stop(self) -> None:
        """Send every worker SIGTERM (once) and start no more; `run()` returns when all have exited."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        for process in self._running.values():
            with contextlib.suppress(ProcessLookupError):  # exited, not yet waited for
                process.send_signal(signal.SIGTERM)

    async def run(self) -> None:
        self._loop = asyncio.get_running_loop()
        await asyncio.gather(*(self._keep_running(slot) for slot in range(self.count)))

    async def _keep_running(self, slot: int) -> None:
        loop = asyncio.get_running_loop()
        quick_exits = 0
        while not self._stopping.is_set():
            started = loop.time()
            process = await asyncio.create_subprocess_exec(*self.command, stdin=asyncio.subprocess.PIPE, process_group=0)
            self._running[slot] = process
            if self._stopping.is_set():  # stop() came while this one was starting
                process.send_signal(signal.SIGTERM)
            log.info("worker process %d started (pid %d)", slot, process.pid)
            try:
                code = await self._wait(process)
            finally:
                del self._running[slot]
                if process.stdin is not None:  # always, with stdin=PIPE
                    process.stdin.close()
            if self._stopping.is_set():
                log.info("worker process %d (pid %d) stopped (%s)", slot, process.pid, _exit_status(code))
                return
            quick_exits = 0 if loop.time() - started >= STEADY_RUN_S else quick_exits + 1
            delay = RESTART_DELAYS_S[min(quick_exits, len(RESTART_DELAYS_S) - 1)]
            log.warning(
                "worker process %d (pid %d) exited (%s); starting it again in %.1fs",
                slot, process.pid, _exit_status(code), delay,
            )
            try:
                await asyncio.wait_for(self._stopping.wait(), delay)
            except TimeoutError:
                pass

    async def _wait(self, process: asyncio.subprocess.Process) -> int:
        """The exit status; once stopping, a worker still running past its grace period is killed."""
        exited = asyncio.ensure_future(process.wait())
        stopping = asyncio.ensure_future(self._stopping.wait())
        await asyncio.wait({exited, stopping}, return_when=asyncio.FIRST_COMPLETED)
        stopping.cancel()
        if exited.done():
            return exited.result()
        try:
            return await asyncio.wait_for(asyncio.shield(exited), self.grace_seconds + KILL_MARGIN_S)
        except TimeoutError:
            log.error("worker pid %d did not stop within its grace period; killing it", process.pid)
            process.kill()
            return await exited


def _exit_status(code: int) -> str:
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit status {code}"
