"""Sandbox driver: OUR code, run as a script by `python -I -S` in the isolated child process.

It is never imported by the host. Run plainly it is one run: it reads one JSON request from stdin, then
1. sets rlimits (CPU, address space, file size, open files, processes, core dumps);
2. imports everything it will need (the unicycle module and pyseccomp, both loaded by path);
3. loads a seccomp filter (allow-list; files, sockets, processes, ptrace and signals to others refused);
4. only then compiles and executes the controller module and steps OUR unicycle model with its controls,
   one case after the other, writing one JSON line per case to fd 1 as soon as the case ends.

Run with `--serve` it is the warm sandbox (see `sandbox.py`): it imports what a run needs once, then for
each run the host asks for forks a supervisor, which forks the run; the run takes the pipes the host
sent as its fds 0-2 and does steps 1, 3 and 4 above. The server and the supervisors never execute
controller code and never read a request: a run's code and results pass only through its own pipes.

The host trusts nothing here but the requested controls: it re-simulates them with its own copy of
the model. Standard library only (there are no site-packages in this interpreter).
"""

import builtins
import ctypes
import errno
import importlib.util
import io
import json
import linecache
import math
import os
import resource
import sys
import traceback
import types

# The driver's own references, bound before any controller code runs: a controller that reaches the
# builtins module and patches it (isinstance, str, ...) cannot change what the driver calls to report.
# mypy takes any name `TYPE_CHECKING` as true (the `typing` import would cost the sandbox start-up): it
# checks the driver against the builtins themselves, which are what these names hold.
TYPE_CHECKING = False
if not TYPE_CHECKING:
    isinstance, str, type, len, float, int, getattr = (
        builtins.isinstance, builtins.str, builtins.type, builtins.len, builtins.float, builtins.int, builtins.getattr
    )

CONTROLLER_FILE = "controller.py"
ALLOWED_MODULES = frozenset({"math"})
CAPTURED_OUTPUT_CHARS = 2000

# Syscalls a pure-Python computation and this driver need once the interpreter is up.
ALLOWED_SYSCALLS = (
    "read", "write", "readv", "writev", "pread64", "pwrite64", "close", "lseek", "fstat", "fcntl", "dup",
    "dup2", "dup3", "ioctl", "getdents64", "getcwd", "brk", "mmap", "munmap", "mremap", "mprotect", "madvise", "futex",
    "rt_sigaction", "rt_sigprocmask", "rt_sigreturn", "sigaltstack", "getpid", "gettid", "getppid",
    "getuid", "geteuid", "getgid", "getegid", "clock_gettime", "clock_getres", "gettimeofday", "time",
    "clock_nanosleep", "nanosleep", "getrandom", "sched_yield", "sched_getaffinity", "getrlimit", "sysinfo", "uname", "restart_syscall", "exit", "exit_group", "set_robust_list",
    "rseq", "poll", "ppoll", "select", "pselect6",
)
# Asking for one of these is an escape attempt: the kernel kills the process (SIGSYS) and the host
# reports it. Everything else outside the allow-list just fails with EPERM.
KILLED_SYSCALLS = (
    "socket", "socketpair", "connect", "bind", "listen", "accept", "accept4", "fork", "vfork", "clone",
    "clone3", "execve", "execveat", "ptrace", "process_vm_readv", "process_vm_writev", "kill", "tkill",
    "mount", "umount2", "pivot_root", "chroot", "unshare", "setns", "bpf", "perf_event_open",
    "init_module", "finit_module", "delete_module", "kexec_load", "reboot", "keyctl", "add_key",
    "request_key", "userfaultfd", "io_uring_setup", "memfd_create", "personality",
)
# Opening any file (read or write) after the filter is loaded fails with EACCES, and so does looking
# one up by path (stat, readlink): without bubblewrap that hides the host's files and the parent's
# /proc entries (its cwd, its command line) from a controller.
REFUSED_FILE_SYSCALLS = (
    "open", "openat", "openat2", "creat", "open_by_handle_at", "name_to_handle_at", "stat", "lstat",
    "readlink", "readlinkat", "access", "faccessat", "faccessat2",
)
# fstat on an open descriptor is newfstatat / statx with AT_EMPTY_PATH (glibc): allowed; by path: refused.
AT_EMPTY_PATH = 0x1000
STAT_AT_FLAGS_ARGUMENT = {"newfstatat": 3, "statx": 2}


_ENCODER = json.JSONEncoder(allow_nan=False)


def emit(record: dict) -> None:
    # iterencode(_one_shot) goes straight to the C encoder, which no patched builtin reaches.
    data = ("".join(_ENCODER.iterencode(record, _one_shot=True)) + "\n").encode()
    while data:
        written = os.write(1, data)
        data = data[written:]


def set_limits(limits: dict) -> None:
    cpu = int(limits["cpu_s"])
    memory = int(limits["memory_mb"]) * 1024 * 1024
    for name, value in (
        (resource.RLIMIT_CPU, (cpu, cpu + 1)),
        (resource.RLIMIT_AS, (memory, memory)),
        (resource.RLIMIT_FSIZE, (int(limits["file_size_kb"]) * 1024,) * 2),
        (resource.RLIMIT_NOFILE, (int(limits["open_files"]),) * 2),
        (resource.RLIMIT_NPROC, (0, 0)),  # ignored for root; seccomp is what refuses fork there
        (resource.RLIMIT_CORE, (0, 0)),
    ):
        resource.setrlimit(name, value)


def load_by_path(name: str, path: str):
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"{path} cannot be loaded as a module")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_seccomp(library_paths: dict, pyseccomp_path: str):
    # pyseccomp looks its libraries up with ctypes.util (which imports subprocess and runs ldconfig:
    # tens of milliseconds); the host resolved them already, so a stand-in module answers instead.
    finder = types.ModuleType("ctypes.util")
    setattr(finder, "find_library", library_paths.get)  # a module made here: mypy knows no such attribute
    sys.modules["ctypes.util"] = finder
    setattr(ctypes, "util", finder)
    return load_by_path("pyseccomp", pyseccomp_path)


def build_filter(seccomp):
    pid = os.getpid()
    rules = seccomp.SyscallFilter(defaction=seccomp.ERRNO(errno.EPERM))
    for name in ALLOWED_SYSCALLS:
        _add_rule(seccomp, rules, seccomp.ALLOW, name)
    for name in KILLED_SYSCALLS:
        _add_rule(seccomp, rules, seccomp.KILL_PROCESS, name)
    for name in REFUSED_FILE_SYSCALLS:
        _add_rule(seccomp, rules, seccomp.ERRNO(errno.EACCES), name)
    for name, flags in STAT_AT_FLAGS_ARGUMENT.items():
        _add_rule(seccomp, rules, seccomp.ALLOW, name, seccomp.Arg(flags, seccomp.MASKED_EQ, AT_EMPTY_PATH, AT_EMPTY_PATH))
        _add_rule(seccomp, rules, seccomp.ERRNO(errno.EACCES), name, seccomp.Arg(flags, seccomp.MASKED_EQ, AT_EMPTY_PATH, 0))
    # Reading limits is fine; raising them is not (root keeps CAP_SYS_RESOURCE outside bubblewrap).
    _add_rule(seccomp, rules, seccomp.ALLOW, "prlimit64", seccomp.Arg(2, seccomp.EQ, 0))
    # Python raises signals at itself (abort); any other target is refused.
    _add_rule(seccomp, rules, seccomp.ALLOW, "tgkill", seccomp.Arg(0, seccomp.EQ, pid))
    _add_rule(seccomp, rules, seccomp.KILL_PROCESS, "tgkill", seccomp.Arg(0, seccomp.NE, pid))
    return rules


def _add_rule(seccomp, rules, action, name, *args) -> None:
    try:
        rules.add_rule(action, name, *args)
    except (OSError, RuntimeError, ValueError):
        pass  # a syscall this architecture does not have (e.g. `open` on arm64)


def restricted_import(name, globals=None, locals=None, fromlist=(), level=0):
    """First filter in depth only; the seccomp filter and rlimits are the boundary."""
    if level != 0 or name.split(".")[0] not in ALLOWED_MODULES:
        raise ImportError(f"import of {name!r} is not allowed in a controller (allowed: {sorted(ALLOWED_MODULES)})")
    return _real_import(name, globals, locals, fromlist, level)


_real_import = builtins.__import__
# The builtins module's loader and spec load any built-in module by name (`__loader__.load_module('posix')`).
WITHHELD_BUILTINS = frozenset({"__loader__", "__spec__"})


def controller_builtins() -> dict:
    """The builtins a controller runs with: the module's, without its loader and spec, importing `math` only."""
    names = {name: value for name, value in vars(builtins).items() if name not in WITHHELD_BUILTINS}
    return {**names, "__import__": restricted_import}


class BoundedText(io.TextIOBase):
    """What the controller prints: kept up to a few thousand characters for the feedback."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.size = 0

    def writable(self) -> bool:
        return True

    def write(self, text) -> int:
        text = str(text)
        if self.size < CAPTURED_OUTPUT_CHARS:
            self.parts.append(text[: CAPTURED_OUTPUT_CHARS - self.size])
            self.size += len(self.parts[-1])
        return len(text)

    def take(self) -> str:
        text = "".join(self.parts)
        self.parts, self.size = [], 0
        return text


def describe_exception(exc: BaseException) -> dict:
    """The error as the LLM should see it: type, message, and the controller line that raised it.

    Never raises: an exception whose __str__ (or whose traceback) cannot be rendered is reported with
    what can be said about it."""
    name = exception_type_name(exc)
    try:
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename == CONTROLLER_FILE]
        line = frames[-1].lineno if frames else None
        source = frames[-1].line if frames else None
    except BaseException:  # a controller-made object broke the traceback machinery
        line, source = None, None
    if line is None:
        try:
            lineno = getattr(exc, "lineno", None)  # a SyntaxError's
        except BaseException:
            lineno = None
        line = lineno if type(lineno) is int else None
    message = exception_message(exc)
    if isinstance(exc, OSError) and exc.errno in (errno.EACCES, errno.EPERM):
        message = f"{message} (the sandbox refuses files, network and processes to controllers)"
    return {"type": name, "message": message[:500], "line": line, "source": source if type(source) is str else None}


def exception_type_name(exc: BaseException) -> str:
    try:
        name = type(exc).__name__
    except BaseException:  # a metaclass's __name__ raised
        name = None
    return name if type(name) is str else "Exception"


def exception_message(exc: BaseException) -> str:
    try:
        message = str(exc)
    except BaseException as inner:  # its __str__ raised
        return f"(the exception's message could not be shown: its __str__ raised {type(inner).__name__})"
    return message if type(message) is str else "(the exception's message is not text)"


def as_control(value) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise TypeError(f"control() must return a pair (v, w), got {type(value).__name__}")
    pair = []
    for name, item in zip(("v", "w"), value):
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise TypeError(f"control() returned {name} of type {type(item).__name__}, expected a number")
        item = float(item)
        if not math.isfinite(item):
            raise ValueError(f"control() returned {name} = {item}")
        pair.append(item)
    return pair[0], pair[1]


def run_case(controller_class, robot: dict, case: dict, unicycle, output: BoundedText) -> dict:
    dt, v_max, w_max = robot["dt"], robot["v_max"], robot["w_max"]
    x, y, theta = case["start"]
    waypoints = [tuple(point) for point in case["waypoints"]]
    controls: list[list[float]] = []
    result = {"event": "case", "name": case["name"], "controls": controls, "error": None}
    step = 0
    try:
        controller = controller_class(v_max, w_max, dt)
        for step in range(unicycle.step_count(case["duration"], dt)):
            t = step * dt
            v, w = as_control(controller.control((x, y, theta), t, list(waypoints)))
            controls.append([v, w])
            x, y, theta = unicycle.advance(
                x, y, theta, unicycle.clip(v, v_max), unicycle.clip(w, w_max), dt
            )
    except BaseException as exc:  # every controller failure (SystemExit too) is reported
        result["error"] = {**describe_exception(exc), "step": step, "t": round(step * dt, 9)}
    result["output"] = output.take()
    return result


def read_all(fd: int) -> bytes:
    chunks: list[bytes] = []
    while True:
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def run(request: dict, unicycle, seccomp) -> None:
    """One run: the rlimits and the seccomp filter first, then the controller on every case."""
    set_limits(request["limits"])
    if unicycle is None:  # a one-shot run imports its modules under its limits
        unicycle = load_by_path("unicycle", request["unicycle_path"])
        seccomp = load_seccomp(request["library_paths"], request["pyseccomp_path"])
    rules = build_filter(seccomp)
    source = request["code"]
    linecache.cache[CONTROLLER_FILE] = (len(source), None, source.splitlines(True), CONTROLLER_FILE)
    rules.load()
    try:
        code = compile(source, CONTROLLER_FILE, "exec")
    except SyntaxError as exc:
        emit({"event": "load_error", "type": "SyntaxError", "message": exc.msg, "line": exc.lineno, "source": None})
        return

    output = BoundedText()
    sys.stdout = sys.stderr = output
    namespace = {"__name__": "controller", "__builtins__": controller_builtins()}
    try:
        exec(code, namespace)
        controller_class = namespace.get(request["class_name"])
        if not isinstance(controller_class, type):
            raise NameError(f"the code defines no class named {request['class_name']!r}")
    except BaseException as exc:
        emit({"event": "load_error", **describe_exception(exc), "output": output.take()})
        return
    for case in request["cases"]:
        try:
            record = run_case(controller_class, request["robot"], case, unicycle, output)
            emit(record)
        except BaseException as exc:  # the controller broke the driver's own reporting
            emit({
                "event": "case", "name": case["name"], "controls": [], "output": "",
                "error": {
                    "type": "SandboxError", "line": None, "source": None, "t": None,
                    "message": "the controller broke the sandbox's reporting of this case "
                    f"({exception_type_name(exc)}: {exception_message(exc)[:200]}); do not patch builtins or the driver",
                },
            })


# --- the warm sandbox ---------------------------------------------------------------------------------

RUN_FDS = 4  # the run's stdin, stdout and stderr pipes, and its status socket (host <-> supervisor)


def serve() -> None:
    """The warm sandbox: fd 0 is the host's control socket. Each message carries a run's four fds; the
    server forks a supervisor for it and forgets them. Ends when the host closes the socket."""
    import select
    import signal
    import socket

    control = socket.socket(fileno=0)
    config = json.loads(control.recv(1 << 16))
    unicycle = load_by_path("unicycle", config["unicycle_path"])
    seccomp = load_seccomp(config["library_paths"], config["pyseccomp_path"])
    # Supervisors are reaped as they end, so their CPU (and their run's) adds up in this process's.
    wake_read, wake_write = os.pipe()
    os.set_blocking(wake_write, False)
    signal.set_wakeup_fd(wake_write)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    while True:
        ready, _, _ = select.select([control.fileno(), wake_read], [], [])
        if wake_read in ready:
            os.read(wake_read, 1024)
            _reap_children()
        if control.fileno() not in ready:
            continue
        message, fds, _, _ = socket.recv_fds(control, 64, RUN_FDS)
        if not message:
            return
        if len(fds) == RUN_FDS and os.fork() == 0:
            control.close()
            signal.set_wakeup_fd(-1)
            os.close(wake_read)
            os.close(wake_write)
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            code = 1
            try:
                supervise(fds, unicycle, seccomp)
                code = 0
            finally:
                os._exit(code)
        for fd in fds:
            os.close(fd)


def _reap_children() -> None:
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def supervise(fds: list, unicycle, seccomp) -> None:
    """Fork the run onto its pipes, kill it when the host asks (or goes away), report its exit status."""
    import select
    import signal
    import socket

    stdin, stdout, stderr, status_fd = fds
    pid = os.fork()
    if pid == 0:
        os.dup2(stdin, 0)
        os.dup2(stdout, 1)
        os.dup2(stderr, 2)
        os.closerange(3, 1 << 20)
        code = 1
        try:
            run(json.loads(read_all(0)), unicycle, seccomp)
            code = 0
        except BaseException:  # the driver itself failed: say why on the run's stderr
            os.write(2, traceback.format_exc().encode(errors="replace")[-4000:])
        finally:
            os._exit(code)
    for fd in (stdin, stdout, stderr):
        os.close(fd)
    status = socket.socket(fileno=status_fd)
    ended = os.pidfd_open(pid)
    ready, _, _ = select.select([ended, status_fd], [], [])
    if ended not in ready:  # the host asked for the kill, or is gone; the run is not reaped yet, so pid is its
        os.kill(pid, signal.SIGKILL)
    if status_fd in ready:
        status.recv(64)  # read the request: closing over an unread message would reset the host's end
    _, wait_status = os.waitpid(pid, 0)
    try:
        status.send(str(os.waitstatus_to_exitcode(wait_status)).encode())
    except OSError:
        pass  # the host is gone


def main() -> None:
    if sys.argv[1:] == ["--serve"]:
        serve()
    else:
        run(json.loads(read_all(0)), None, None)


if __name__ == "__main__":
    main()
