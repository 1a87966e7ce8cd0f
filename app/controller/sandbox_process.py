"""The process a sandboxed run happens in: forked from this host process's warm sandbox, or started fresh.

Why a warm sandbox. A fresh run pays bubblewrap's namespaces and a new interpreter importing json,
ctypes and pyseccomp: about 50 ms of CPU, half a plan's, every time, for the reference controller as
for an LLM's. The warm sandbox is one `python -I -S _driver.py --serve` per host process (and bubblewrap
mode), inside the same bubblewrap as a fresh run, that has done those imports; each run is a fork of it,
so a run costs a fork and its seccomp filter.

Why this keeps each run's isolation. Every run is still its own process, and gets, before any of its
code runs, its own rlimits and its own seccomp filter (loaded in that process: the server and its
supervisors run none, and never run controller code). What a run starts from is the server's memory as
it was at the fork: our driver and the modules it imports, nothing else. No plan's data is ever in the
server: a run's request and results go over the run's own pipes, which the host hands to the server as
file descriptors it passes on without reading, so no run can find another's code or results in its
memory; a run's changes (a patched builtin, a rewritten module) are copy-on-write, its own, and end with
it. What runs of one server share is what seccomp already keeps them from: the bubblewrap namespaces
and its empty /tmp and work folder (opening any file fails, sockets and new processes kill the run) and
each other's process ids (signals to any other process, ptrace and process_vm_* kill the run). Forks
share the server's address-space layout and hash seed, which only matter to an attack on the
interpreter's memory, which the run's own process boundary still contains. The reference controller
(our own code) goes the same way: running it in the host would skip the limits that bound the whole
run, and a warm run costs milliseconds.

Shape: host -> server (a SOCK_SEQPACKET socket; each message carries a run's stdin, stdout and stderr
pipes and a status socket) -> supervisor (a fork of the server: forks the run, kills it when the host
asks on the status socket or the host goes away, reports its exit status there) -> the run. A server
that has died is started again at the next run. `T3_SANDBOX_WARM=false` (or a kernel without pidfd,
Linux < 5.3) gives every run a fresh bubblewrap and interpreter instead, as before.
"""

from __future__ import annotations

import atexit
import ctypes.util
import functools
import importlib.util
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO, Protocol

from app.robot import UNICYCLE_MODULE

logger = logging.getLogger("app.controller")

_PACKAGE_DIR = Path(__file__).resolve().parent
_DRIVER = _PACKAGE_DIR / "_driver.py"
_SERVER_START_S = 10.0


class SandboxUnavailable(RuntimeError):
    """The isolation the settings ask for cannot be provided on this machine."""


class RunProcess(Protocol):
    """One run's process as the host sees it: three pipes, its exit status, a kill."""

    @property
    def stdin(self) -> IO[bytes]: ...

    @property
    def stdout(self) -> IO[bytes]: ...

    @property
    def stderr(self) -> IO[bytes]: ...

    def wait(self, timeout: float) -> int | None:
        """The exit status (-N: killed by signal N; None: unknown); TimeoutError if still running."""

    def kill(self) -> None: ...

    def close(self) -> None: ...


def start_run(use_bwrap: bool, warm: bool) -> tuple[RunProcess, dict[str, str]]:
    """A process for one run, and the file paths its request must name (none for a warm one)."""
    if warm and _forks_supported():
        return _forked_run(use_bwrap), {}
    return _FreshProcess.start(use_bwrap)


def warm_server_pids(use_bwrap: bool | None = None) -> list[int]:
    """The processes of this process's warm sandbox servers (bubblewrap and the server under it; never a
    run), of both bubblewrap modes or the one given: the benches add up their CPU (a run's is in its
    server's, which reaps it), the tests tell them from a run left behind."""
    with _servers_lock:
        servers = [
            server for mode, server in _servers.items() if use_bwrap in (None, mode)
        ] if _servers_pid == os.getpid() else []
    return [pid for server in servers if server.alive() for pid in server.pids()]


# --- a fresh process per run ---------------------------------------------------------------------------


class _FreshProcess:
    """A new bubblewrap and interpreter for one run, in its own session and work folder."""

    def __init__(self, process: subprocess.Popen, workdir: tempfile.TemporaryDirectory, use_bwrap: bool) -> None:
        self._process = process
        self._workdir = workdir
        self._use_bwrap = use_bwrap
        assert process.stdin is not None and process.stdout is not None and process.stderr is not None
        self.stdin, self.stdout, self.stderr = process.stdin, process.stdout, process.stderr

    @classmethod
    def start(cls, use_bwrap: bool) -> tuple[_FreshProcess, dict[str, str]]:
        workdir = tempfile.TemporaryDirectory(prefix="t3-controller-")
        argv, paths = command(Path(workdir.name), use_bwrap, die_with_parent=True)
        process = subprocess.Popen(
            argv, cwd=workdir.name, env={}, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            start_new_session=True, close_fds=True,
        )
        return cls(process, workdir, use_bwrap), paths

    def wait(self, timeout: float) -> int | None:
        try:
            code = self._process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError from None
        return 128 - code if self._use_bwrap and code > 128 else code  # bwrap: killed by signal N -> 128 + N

    def kill(self) -> None:
        try:
            os.killpg(self._process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def close(self) -> None:
        self.stdout.close()
        self.stderr.close()
        self._workdir.cleanup()


# --- the warm sandbox ----------------------------------------------------------------------------------


class _ForkedRun:
    """A run forked by the warm server: its pipes, and the status socket its supervisor answers on."""

    def __init__(self, stdin: int, stdout: int, stderr: int, status: socket.socket) -> None:
        self.stdin = os.fdopen(stdin, "wb")
        self.stdout = os.fdopen(stdout, "rb", buffering=0)
        self.stderr = os.fdopen(stderr, "rb", buffering=0)
        self._status = status

    def wait(self, timeout: float) -> int | None:
        self._status.settimeout(max(timeout, 0.001))
        try:
            reply = self._status.recv(64)  # TimeoutError while the run lasts
        except ConnectionResetError:
            return None
        return int(reply) if reply.lstrip(b"-").isdigit() else None

    def kill(self) -> None:
        try:
            self._status.send(b"kill")
        except OSError:
            pass  # the supervisor has reported and gone

    def close(self) -> None:
        self.stdout.close()
        self.stderr.close()
        self._status.close()


class _WarmServer:
    """`_driver.py --serve` in its own bubblewrap (or none) and work folder; fd 0 is its control socket."""

    def __init__(self, use_bwrap: bool) -> None:
        # Not a TemporaryDirectory: its finalizer would remove the folder in a forked copy of this process.
        self._workdir = tempfile.mkdtemp(prefix="t3-sandbox-")
        # No --die-with-parent: bubblewrap ties that to the thread that started it, and a worker's threads
        # come and go. The server ends when its control socket closes, the host's death included.
        argv, paths = command(Path(self._workdir), use_bwrap, die_with_parent=False)
        control, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._process = subprocess.Popen(
                [*argv, "--serve"], cwd=self._workdir, env={}, stdin=theirs.fileno(),
                stdout=subprocess.DEVNULL, start_new_session=True, close_fds=True,
            )
        finally:
            theirs.close()
        self._control = control
        self._use_bwrap = use_bwrap
        control.send(json.dumps({**paths, "library_paths": library_paths()}).encode())

    def alive(self) -> bool:
        return self._process.poll() is None

    def pids(self) -> list[int]:
        """The server's processes: the interpreter, and bubblewrap above it when it runs in one."""
        pid = self._process.pid
        if not self._use_bwrap:
            return [pid]
        try:
            children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        except OSError:
            children = []
        return [pid, *map(int, children)]

    def start(self) -> _ForkedRun:
        """Hand the server a new run's pipes and status socket; the host keeps the other ends."""
        stdin_read, stdin_write = os.pipe()
        stdout_read, stdout_write = os.pipe()
        stderr_read, stderr_write = os.pipe()
        status, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            socket.send_fds(self._control, [b"run"], [stdin_read, stdout_write, stderr_write, theirs.fileno()])
        except OSError:
            for fd in (stdin_read, stdin_write, stdout_read, stdout_write, stderr_read, stderr_write):
                os.close(fd)
            status.close()
            raise
        finally:
            theirs.close()
        for fd in (stdin_read, stdout_write, stderr_write):
            os.close(fd)
        return _ForkedRun(stdin_write, stdout_read, stderr_read, status)

    def close(self) -> None:
        self._control.close()
        try:
            self._process.wait(timeout=_SERVER_START_S)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        shutil.rmtree(self._workdir, ignore_errors=True)


_servers_lock = threading.Lock()
_servers: dict[bool, _WarmServer] = {}
_servers_pid = os.getpid()  # a forked host process starts its own servers; the parent's stay the parent's
_inherited: list[_WarmServer] = []  # a forked host's copies of its parent's servers: kept, never closed


def _forked_run(use_bwrap: bool) -> _ForkedRun:
    """A run forked by this process's warm server for this bubblewrap mode, (re)starting the server
    when there is none or it has died."""
    global _servers_pid
    with _servers_lock:
        if _servers_pid != os.getpid():
            _inherited.extend(_servers.values())
            _servers.clear()
            _servers_pid = os.getpid()
        server = _servers.get(use_bwrap)
        if server is not None and server.alive():
            try:
                return server.start()
            except OSError as exc:
                logger.warning("the warm controller sandbox stopped (%s); starting it again", exc)
        if server is not None:
            server.close()
        server = _servers[use_bwrap] = _WarmServer(use_bwrap)
        return server.start()


@atexit.register
def _close_servers() -> None:
    with _servers_lock:
        if _servers_pid == os.getpid():
            for server in _servers.values():
                server.close()
            _servers.clear()


@functools.cache
def _forks_supported() -> bool:
    """Whether a supervisor can wait for its run with a pidfd (Linux 5.3+); else every run starts fresh."""
    try:
        os.close(os.pidfd_open(os.getpid()))
    except (AttributeError, OSError) as exc:
        logger.warning("no warm controller sandbox here (pidfd_open: %s); each run starts a fresh one", exc)
        return False
    return True


# --- what a sandbox process is started with ------------------------------------------------------------


@functools.cache
def library_paths() -> dict[str, str | None]:
    paths = {name: ctypes.util.find_library(name) for name in ("c", "seccomp")}
    if paths["seccomp"] is None:
        raise SandboxUnavailable("libseccomp is not installed: `apt-get install -y libseccomp2`")
    return paths


def _pyseccomp_path() -> Path:
    spec = importlib.util.find_spec("pyseccomp")
    if spec is None or spec.origin is None:
        raise SandboxUnavailable("the `pyseccomp` package is not installed (it is a dependency of t3-planner)")
    return Path(spec.origin).resolve()


def interpreter() -> str:
    return os.path.realpath(sys.executable)


def bwrap_prefix(workdir: Path, *, die_with_parent: bool = True) -> list[str]:
    # Every namespace but the pid one: with a pid namespace bwrap leaves its in-namespace init as an
    # orphan zombie for the host's pid 1 to reap, which a container's pid 1 often never does. Without
    # it no /proc is mounted, so host processes stay hidden, and seccomp refuses signals and ptrace.
    argv = [
        "bwrap", "--unshare-user-try", "--unshare-ipc", "--unshare-net", "--unshare-uts", "--unshare-cgroup-try",
        *(["--die-with-parent"] if die_with_parent else []), "--new-session", "--cap-drop", "ALL",
    ]
    for top in ("/usr", "/lib", "/lib64", "/lib32", "/bin", "/sbin"):
        if os.path.islink(top):
            argv += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            argv += ["--ro-bind", top, top]
    prefix = os.path.realpath(sys.base_prefix)
    if not prefix.startswith("/usr/"):
        argv += ["--ro-bind", prefix, prefix]
    if os.path.exists("/etc/ld.so.cache"):
        argv += ["--ro-bind", "/etc/ld.so.cache", "/etc/ld.so.cache"]
    argv += ["--dev", "/dev", "--tmpfs", "/tmp", "--bind", str(workdir), "/t3/work", "--chdir", "/t3/work"]
    return argv


def command(workdir: Path, use_bwrap: bool, *, die_with_parent: bool) -> tuple[list[str], dict[str, str]]:
    """The driver's command line, and the paths (as the driver sees them) of the modules it loads."""
    files = {"driver": _DRIVER, "unicycle_path": UNICYCLE_MODULE, "pyseccomp_path": _pyseccomp_path()}
    if not use_bwrap:
        paths = {name: str(path) for name, path in files.items()}
        return [interpreter(), "-I", "-S", paths.pop("driver")], paths
    argv = bwrap_prefix(workdir, die_with_parent=die_with_parent)
    inside = {}
    for name, path in files.items():
        inside[name] = f"/t3/lib/{path.name}"
        argv += ["--ro-bind", str(path), inside[name]]
    return argv + [interpreter(), "-I", "-S", inside.pop("driver")], inside
