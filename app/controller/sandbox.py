"""Running generated controller code: one isolated process per verification, one round trip.

Why this design. The controller must run apart from the host, and the trajectory must come from our
code. Stepping the controller over a pipe (host sends the state, child answers the control) costs a
round trip per step, thousands per verification. Instead the child runs OUR driver (`_driver.py`,
loaded with `python -I -S`), which imports the controller and steps OUR unicycle model
(`unicycle.py`) inside the sandbox for every case, then returns only the requested controls. The host
re-simulates those controls with its own copy of the model and uses only its own states; nothing the
child says about positions is read. So one verification is one process and one round trip, and a
hostile controller can at worst return bad controls, which our simulator clips and flags.

The boundary, outermost first (the AST check in `syntax.py` is only a first filter):
- bubblewrap (`bwrap`), when it works here: new user/net/ipc/uts namespaces, the host file system
  replaced by read-only binds of the interpreter and libraries (no /proc, no /etc but ld.so.cache),
  no capabilities. `bubblewrap="auto"`
  uses it when a probe succeeds, `"require"` refuses to run code without it, `"off"` skips it.
- a process of its own per run, running `python -I -S` with an empty environment: a fork of this host
  process's warm sandbox (`sandbox_process.py` says why that keeps the isolation), or with
  `warm=False` a fresh interpreter in a new bubblewrap, temporary directory and session;
- rlimits set by the driver before any untrusted code: CPU seconds, address space, file size, open
  files, processes (ignored for root, hence seccomp), no core dumps;
- a seccomp allow-list loaded after the imports and before the controller module runs: opening files
  fails with EACCES; sockets, fork/clone/vfork, execve, ptrace and signals to other processes kill the
  child with SIGSYS, which the host reports as a forbidden system call;
- a wall-clock deadline, and caps on what the host reads back.

Exceptions: `SandboxUnavailable` (isolation asked for cannot be provided here; a configuration
problem, never the controller's fault).
"""

from __future__ import annotations

import functools
import json
import math
import os
import selectors
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from app.controller.sandbox_process import (
    RunProcess,
    SandboxUnavailable,
    bwrap_prefix,
    interpreter,
    library_paths,
    start_run,
)
from app.robot import RobotKinematics, unicycle

_STDERR_CAP = 64 * 1024
# What one case's JSON line may take: each control pair is two floats of at most 24 characters plus
# punctuation; the rest (name, captured output, error) is bounded by the driver to a few kilobytes,
# JSON escaping included. A line is refused the moment it grows past this, before it is parsed.
_CONTROL_PAIR_BYTES = 56
_CASE_LINE_OVERHEAD_BYTES = 64 * 1024
_KILLED_WAIT_S = 10.0  # a killed run's exit status comes at once; this only bounds a wedged supervisor

BubblewrapMode = Literal["auto", "require", "off"]


@dataclass(frozen=True)
class SandboxSettings:
    """Limits for one sandboxed verification run (all cases of one controller share them)."""

    cpu_s: int = 10
    memory_mb: int = 512
    file_size_kb: int = 64
    open_files: int = 32
    wall_s: float = 20.0
    bubblewrap: BubblewrapMode = "auto"
    warm: bool = True  # fork each run from the warm sandbox (sandbox_process.py), else start one afresh


@dataclass(frozen=True)
class SandboxCase:
    """What the controller is run on: a start pose (x, y, theta), timed waypoints and a duration."""

    name: str
    start: tuple[float, float, float]
    waypoints: tuple[tuple[float, float, float], ...]
    duration: float


@dataclass(frozen=True)
class ControllerError:
    """An exception raised by the controller code (or at load), with the controller line when known."""

    type: str
    message: str
    line: int | None = None
    source: str | None = None
    t: float | None = None

    def describe(self) -> str:
        where = f" at line {self.line}" if self.line else ""
        code = f" (`{self.source.strip()}`)" if self.source else ""
        when = f" at t = {self.t:g} s" if self.t is not None else ""
        return f"{self.type}{where}{code}{when}: {self.message}"


@dataclass(frozen=True)
class CaseRun:
    """The controls the controller requested on one case, as returned by the child (unclipped)."""

    name: str
    controls: list[tuple[float, float]]
    error: ControllerError | None = None
    output: str = ""


@dataclass
class SandboxRun:
    """Everything one sandboxed run returned. `stopped` says why the child ended early, if it did."""

    cases: list[CaseRun] = field(default_factory=list)
    load_error: ControllerError | None = None
    stopped: str | None = None
    isolation: str = ""
    wall_s: float = 0.0


def run_in_sandbox(
    code: str,
    robot: RobotKinematics,
    cases: Sequence[SandboxCase],
    settings: SandboxSettings = SandboxSettings(),
    class_name: str = "Controller",
) -> SandboxRun:
    """Run `code`'s controller on every case in one isolated child; never raises for the code's sake."""
    use_bwrap = _decide_bubblewrap(settings.bubblewrap)
    request = {
        "code": code,
        "class_name": class_name,
        "robot": {"dt": robot.dt, "v_max": robot.v_max, "w_max": robot.w_max},
        "cases": [
            {"name": c.name, "start": list(c.start), "waypoints": [list(p) for p in c.waypoints], "duration": c.duration}
            for c in cases
        ],
        "limits": {
            "cpu_s": settings.cpu_s,
            "memory_mb": settings.memory_mb,
            "file_size_kb": settings.file_size_kb,
            "open_files": settings.open_files,
        },
        "library_paths": library_paths(),
    }
    started = time.monotonic()
    line_caps = [_case_line_cap(case, robot.dt) for case in cases] or [_CASE_LINE_OVERHEAD_BYTES]
    process, paths = start_run(use_bwrap, settings.warm)
    request.update(paths)
    output = _communicate(process, json.dumps(request).encode(), settings.wall_s, line_caps)
    run = _parse(output.lines, cases, robot.dt)
    run.isolation = isolation_name(use_bwrap)
    run.wall_s = time.monotonic() - started
    if output.overflow and run.stopped is None and run.load_error is None:
        run.stopped = output.overflow
    elif output.timed_out or (run.stopped is None and run.load_error is None and len(run.cases) < len(cases)):
        run.stopped = _why_stopped(output.returncode, output.timed_out, output.stderr, settings)
    return run


def isolation_name(use_bwrap: bool) -> str:
    return ("bubblewrap+" if use_bwrap else "") + "seccomp+rlimits"


def isolation_level(mode: BubblewrapMode) -> tuple[str, str | None]:
    """The isolation generated controllers get under this bubblewrap mode here, and, when it is less
    than bubblewrap, a warning saying why and what to do (for start-up logs and readiness probes)."""
    if mode == "off":
        return isolation_name(False), (
            "generated controller code runs without bubblewrap (sandbox setting bubblewrap='off'): only seccomp "
            "and rlimits isolate it; set T3_SANDBOX_BUBBLEWRAP=auto or require on a host with bubblewrap"
        )
    works, why = _probe_bubblewrap()
    if works:
        return isolation_name(True), None
    if mode == "require":
        return "unavailable", (
            f"bubblewrap is required (T3_SANDBOX_BUBBLEWRAP=require) but cannot run here: {why}; plans needing "
            "generated controllers will fail"
        )
    return isolation_name(False), (
        f"generated controller code will run without bubblewrap ({why}): only seccomp and rlimits isolate it. "
        "Install bubblewrap (`apt-get install -y bubblewrap`) on a host that allows user namespaces, or set "
        "T3_SANDBOX_BUBBLEWRAP=require to refuse to run it unisolated"
    )


def _case_line_cap(case: SandboxCase, dt: float) -> int:
    return unicycle.step_count(case.duration, dt) * _CONTROL_PAIR_BYTES + _CASE_LINE_OVERHEAD_BYTES


def bubblewrap_available() -> tuple[bool, str]:
    """Whether `bwrap` can start our interpreter here, and why not (probed once per process)."""
    return _probe_bubblewrap()


def _decide_bubblewrap(mode: BubblewrapMode) -> bool:
    if mode == "off":
        return False
    works, why = _probe_bubblewrap()
    if mode == "require" and not works:
        raise SandboxUnavailable(
            f"bubblewrap is required (sandbox setting bubblewrap='require') but cannot run here: {why}. "
            "Install it (`apt-get install -y bubblewrap`) on a host that allows user namespaces, "
            "or set bubblewrap='auto'."
        )
    return works


@functools.cache
def _probe_bubblewrap() -> tuple[bool, str]:
    if shutil.which("bwrap") is None:
        return False, "the `bwrap` program is not installed"
    with tempfile.TemporaryDirectory(prefix="t3-probe-") as workdir:
        argv = bwrap_prefix(Path(workdir)) + [interpreter(), "-I", "-S", "-c", "pass"]
        try:
            done = subprocess.run(argv, env={}, capture_output=True, timeout=10, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return False, f"`bwrap` failed to start: {exc}"
    if done.returncode != 0:
        return False, f"`bwrap` exited {done.returncode}: {done.stderr.decode(errors='replace').strip()[:300]}"
    return True, "ok"


@dataclass
class _ChildOutput:
    lines: list[bytes]
    overflow: str | None  # why reading stopped early: a line over its cap, or more lines than cases
    stderr: bytes
    returncode: int | None
    timed_out: bool


class _LineReader:
    """Splits the child's stdout into lines, refusing each the moment it outgrows its cap."""

    def __init__(self, caps: Sequence[int]) -> None:
        self.caps = caps
        self.lines: list[bytes] = []
        self.partial = bytearray()
        self.overflow: str | None = None

    def feed(self, chunk: bytes) -> bool:
        """Take a chunk; False once a line broke its cap (stop reading and kill the child)."""
        while chunk:
            if len(self.lines) >= len(self.caps):
                self.overflow = f"the sandbox wrote more than the {len(self.caps)} result lines expected (one per case)"
                return False
            cap = self.caps[len(self.lines)]
            end = chunk.find(b"\n")
            piece = chunk if end < 0 else chunk[:end]
            if len(self.partial) + len(piece) > cap:
                self.overflow = (
                    f"the sandbox wrote a result line of more than {cap} bytes for case {len(self.lines) + 1} "
                    "(more than its controls can take); the host stopped reading it"
                )
                return False
            self.partial += piece
            if end < 0:
                return True
            self.lines.append(bytes(self.partial))
            self.partial.clear()
            chunk = chunk[end + 1:]
        return True

    def finish(self) -> list[bytes]:
        if self.partial and self.overflow is None:
            self.lines.append(bytes(self.partial))
        return self.lines


def _communicate(proc: RunProcess, request: bytes, wall_s: float, line_caps: Sequence[int]) -> _ChildOutput:
    """Send the request, read stdout line by line within `line_caps` and stderr within its cap, kill
    the run at the deadline or when a line breaks its cap."""
    deadline = time.monotonic() + wall_s
    # A thread writes the request so that a child which never reads cannot block the host past the deadline.
    writer = threading.Thread(target=_write_request, args=(proc.stdin, request), daemon=True)
    writer.start()
    reader = _LineReader(line_caps)
    stderr = bytearray()
    timed_out = False
    try:
        with selectors.DefaultSelector() as selector:
            for stream in (proc.stdout, proc.stderr):
                selector.register(stream, selectors.EVENT_READ)
            while selector.get_map() and reader.overflow is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    timed_out = True
                    break
                for key, _ in selector.select(timeout=remaining):
                    chunk = os.read(key.fd, 65536)
                    if not chunk:
                        selector.unregister(key.fileobj)
                    elif key.fileobj is proc.stdout:
                        if not reader.feed(chunk):
                            break
                    else:
                        stderr += chunk[: max(0, _STDERR_CAP - len(stderr))]
        if timed_out or reader.overflow:
            proc.kill()
        try:
            returncode = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except TimeoutError:
            timed_out = True
            proc.kill()
            returncode = proc.wait(timeout=_KILLED_WAIT_S)
    finally:
        proc.close()
    return _ChildOutput(reader.finish(), reader.overflow, bytes(stderr), returncode, timed_out)


def _write_request(stream, request: bytes) -> None:
    try:
        stream.write(request)
        stream.close()
    except (BrokenPipeError, OSError, ValueError):
        pass  # the child is gone (or killed at the deadline); its exit status says why


def _parse(lines: Sequence[bytes], cases: Sequence[SandboxCase], dt: float) -> SandboxRun:
    run = SandboxRun()
    expected = iter(cases)
    for line in lines:
        try:
            record = json.loads(line)
            event = record["event"]
        except (ValueError, KeyError, TypeError):
            run.stopped = "the sandbox returned output the host could not read (the controller wrote to fd 1?)"
            break
        if event == "load_error":
            run.load_error = _error(record)
            break
        if event == "case":
            case = next(expected, None)
            problem = _check_case(record, case, dt)
            if problem:
                run.stopped = problem
                break
            assert case is not None  # _check_case refuses a case the host did not send
            run.cases.append(
                CaseRun(
                    name=case.name,
                    controls=[(float(v), float(w)) for v, w in record["controls"]],
                    error=_error(record["error"]) if record.get("error") else None,
                    output=str(record.get("output", ""))[:2000],
                )
            )
    return run


def _check_case(record: dict, case: SandboxCase | None, dt: float) -> str | None:
    if case is None or record.get("name") != case.name:
        return "the sandbox returned a case the host did not send"
    controls = record.get("controls")
    if not isinstance(controls, list):
        return f"case {case.name}: the sandbox returned no control list"
    steps = unicycle.step_count(case.duration, dt)
    # Only a run that raised may end early; a short "successful" run would shorten the checked trajectory.
    if len(controls) > steps or (not record.get("error") and len(controls) != steps):
        return f"case {case.name}: the sandbox returned {len(controls)} controls for {steps} steps"
    for pair in controls:
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) for value in pair)
        ):
            return f"case {case.name}: the sandbox returned a malformed control {pair!r:.80}"
    return None


def _error(record: dict) -> ControllerError:
    line = record.get("line")
    t = record.get("t")
    return ControllerError(
        type=str(record.get("type", "Error"))[:100],
        message=str(record.get("message", ""))[:500],
        line=line if isinstance(line, int) else None,
        source=str(record["source"])[:200] if record.get("source") else None,
        t=float(t) if isinstance(t, (int, float)) else None,
    )


def _why_stopped(returncode: int | None, timed_out: bool, stderr: bytes, settings: SandboxSettings) -> str:
    if timed_out:
        return f"timed out: the controller did not finish within the {settings.wall_s:g} s wall-clock limit (killed)"
    if returncode == -signal.SIGSYS:
        return (
            "killed by the sandbox: the controller made a forbidden system call (sockets, new processes, "
            "exec, ptrace and signals to other processes are refused)"
        )
    if returncode in (-signal.SIGXCPU, -signal.SIGKILL):
        return f"killed: the controller used more than the {settings.cpu_s} s CPU limit"
    if returncode in (-signal.SIGSEGV, -signal.SIGABRT, -signal.SIGBUS):
        return f"crashed with signal {signal.Signals(-returncode).name} (memory limit {settings.memory_mb} MB)"
    tail = stderr.decode(errors="replace").strip().splitlines()[-3:]
    if returncode is None:
        return "the sandbox process ended without an exit status" + (f": {' | '.join(tail)[:400]}" if tail else "")
    return f"the sandbox process exited with status {returncode}" + (f": {' | '.join(tail)[:400]}" if tail else "")
