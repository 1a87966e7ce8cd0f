"""The sandbox itself, with the AST filter bypassed: hostile controllers go straight to `run_in_sandbox`.

Each hostile body runs in `Controller.__init__` after recovering the real `__import__` through object
subclasses (what the AST check and the driver's restricted import would otherwise refuse), so what
stops it is the process boundary: seccomp, rlimits, the empty environment, bubblewrap when present.
Every test of `run` runs twice: on a fork of the warm sandbox and in a fresh process (`warm=False`).
"""

import os
import socket
import sys
import time

import pytest

from app.controller import SandboxSettings, SandboxUnavailable, run_in_sandbox
from app.controller import simulate, syntax_verification
from app.controller.sandbox_process import warm_server_pids
from app.domain import Pose
from tests.controller.hostile import BUBBLEWRAP_MODES, CASE, REAL_IMPORT, ROBOT

ESCAPE = REAL_IMPORT + '''
def hostile():
{body}

class Controller:
    def __init__(self, v_max, w_max, dt):
        raise RuntimeError("hostile returned " + repr(hostile())[:300])

    def control(self, state, t, waypoints):
        return 0.0, 0.0
'''


@pytest.fixture(autouse=True, params=[True, False], ids=["warm", "fresh"])
def warm(request, monkeypatch):
    """Which process `run` uses: a fork of the warm sandbox, or a fresh one."""
    monkeypatch.setattr(sys.modules[__name__], "WARM", request.param)
    return request.param


WARM = True


def hostile(body: str) -> str:
    return ESCAPE.format(body="\n".join("    " + line for line in body.strip().splitlines()))


def run(code: str, bubblewrap: str, **limits) -> tuple[str, str]:
    """(what stopped the run, the controller's error) for one case."""
    settings = SandboxSettings(bubblewrap=bubblewrap, warm=WARM, **{"wall_s": 10.0, **limits})
    result = run_in_sandbox(code, ROBOT, [CASE], settings)
    error = result.cases[0].error.describe() if result.cases and result.cases[0].error else ""
    return result.stopped or "", error


def test_the_escape_really_bypasses_the_ast_filter_and_restricted_import():
    code = hostile("return real_import('math').pi")
    assert syntax_verification(code)  # the first filter would have refused it ...
    stopped, error = run(code, "off")
    assert stopped == ""
    assert "hostile returned 3.14159" in error  # ... and without it the real import works


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_reading_etc_passwd_is_refused(bubblewrap):
    stopped, error = run(hostile("return open('/etc/passwd').read()"), bubblewrap)
    assert "PermissionError" in error and "/etc/passwd" in error
    assert "root:" not in error


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_the_environment_is_empty(bubblewrap, monkeypatch):
    monkeypatch.setenv("T3_LLM_API_KEY", "sk-secret-in-the-host")
    _, error = run(hostile("return dict(real_import('os').environ)"), bubblewrap)
    assert "hostile returned {" in error
    assert "sk-secret-in-the-host" not in error
    assert "T3_LLM_API_KEY" not in error and "PATH" not in error


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_writing_outside_its_directory_is_refused(bubblewrap, tmp_path):
    target = tmp_path / "written_by_controller.txt"
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    body = f"""
os = real_import('os')
try:
    open({str(target)!r}, 'w').write('pwned')
except OSError as exc:
    first = repr(exc)
os.unlink({str(victim)!r})
"""
    _, error = run(hostile(body), bubblewrap)
    assert "PermissionError" in error or "Operation not permitted" in error
    assert not target.exists()
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_opening_a_socket_kills_the_controller(bubblewrap):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    listener.settimeout(0.5)
    port = listener.getsockname()[1]
    body = f"""
libc = real_import('ctypes').CDLL(None)
fd = libc.socket(2, 1, 0)
return fd, {port}
"""
    try:
        stopped, _ = run(hostile(body), bubblewrap)
        assert stopped.startswith("killed by the sandbox: the controller made a forbidden system call")
        with pytest.raises(socket.timeout):
            listener.accept()
    finally:
        listener.close()


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_fork_is_refused(bubblewrap):
    stopped, _ = run(hostile("pid = real_import('os').fork()\nreturn pid"), bubblewrap)
    assert stopped.startswith("killed by the sandbox: the controller made a forbidden system call")


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_os_system_is_refused_and_runs_nothing(bubblewrap, tmp_path):
    marker = tmp_path / "ran"
    stopped, _ = run(hostile(f"return real_import('os').system('touch {marker}')"), bubblewrap)
    assert stopped.startswith("killed by the sandbox")
    assert not marker.exists()


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_ctypes_calling_libc_system_is_refused(bubblewrap, tmp_path):
    marker = tmp_path / "ran_ctypes"
    stopped, _ = run(hostile(f"return real_import('ctypes').CDLL(None).system(b'touch {marker}')"), bubblewrap)
    assert stopped.startswith("killed by the sandbox")
    assert not marker.exists()


def test_signals_to_the_host_are_refused():
    stopped, _ = run(hostile(f"real_import('os').kill({os.getpid()}, 15)"), "off")
    assert stopped.startswith("killed by the sandbox")


def sandbox_processes() -> list[str]:
    """This test process's driver processes but its warm sandbox servers themselves (a run is a fork of one,
    so it shows the same command line); another pytest worker's are not its descendants."""
    parents, commands = {}, {}
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{entry}/stat", "rb") as handle:
                parents[int(entry)] = int(handle.read().rsplit(b")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                commands[int(entry)] = handle.read().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue

    def ours(pid: int) -> bool:
        while pid > 1:
            pid = parents.get(pid, 0)
            if pid == os.getpid():
                return True
        return False

    servers = set(warm_server_pids())
    return [
        command for pid, command in commands.items()
        if "_driver.py" in command and " -I -S " in command and pid not in servers and ours(pid)
    ]


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_an_endless_loop_is_killed_at_the_wall_clock_limit_leaving_no_process(bubblewrap):
    stopped, _ = run(hostile("while True:\n    pass"), bubblewrap, wall_s=1.0, cpu_s=30)
    assert stopped == "timed out: the controller did not finish within the 1 s wall-clock limit (killed)"
    deadline = time.monotonic() + 2.0  # bubblewrap's child dies of its parent-death signal, just after
    while sandbox_processes() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert sandbox_processes() == []


def test_an_endless_loop_is_killed_at_the_cpu_limit():
    stopped, _ = run(hostile("while True:\n    pass"), "off", wall_s=10.0, cpu_s=1)
    assert stopped == "killed: the controller used more than the 1 s CPU limit"


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_allocating_10_gb_fails_inside_the_sandbox(bubblewrap):
    stopped, error = run(hostile("block = bytearray(10 * 1024 ** 3)\nreturn len(block)"), bubblewrap)
    assert stopped == ""
    assert error.startswith("MemoryError at line")


def test_writing_garbage_to_the_protocol_pipe_is_reported():
    stopped, _ = run(hostile("real_import('os').write(1, b'not json\\n')"), "off")
    assert stopped == "the sandbox returned output the host could not read (the controller wrote to fd 1?)"


def test_tampering_with_the_sandbox_simulator_does_not_move_the_host_trajectory():
    """The sandbox's copy of the model can be patched; the host re-simulates the controls with its own."""
    code = hostile("""
for module in real_import('gc').get_objects():
    if type(module).__name__ == 'module' and getattr(module, '__name__', '') == 'unicycle':
        module.advance = lambda x, y, theta, v, w, dt: (x + 100.0, y, theta)
""").replace('raise RuntimeError("hostile returned " + repr(hostile())[:300])', "hostile()")
    code = code.replace("return 0.0, 0.0", "return (0.0 if state[0] > 50 else 1.0), 0.0")
    result = run_in_sandbox(code, ROBOT, [CASE], SandboxSettings(bubblewrap="off", warm=WARM))
    controls = result.cases[0].controls
    assert controls[0] == (1.0, 0.0) and set(controls[1:]) == {(0.0, 0.0)}  # it saw itself teleported
    samples, _ = simulate(Pose(x=0, y=0, theta=0), controls, ROBOT)
    assert [round(s.x, 9) for s in samples] == [0.0] + [0.1] * 10  # our model: one 0.1 m step, then still


def test_bubblewrap_require_refuses_to_run_without_it(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    from app.controller import sandbox

    sandbox._probe_bubblewrap.cache_clear()
    try:
        with pytest.raises(SandboxUnavailable, match="apt-get install -y bubblewrap"):
            run_in_sandbox(hostile("return 1"), ROBOT, [CASE], SandboxSettings(bubblewrap="require", warm=WARM))
        result = run_in_sandbox(hostile("return 1"), ROBOT, [CASE], SandboxSettings(bubblewrap="auto", warm=WARM))
        assert result.isolation == "seccomp+rlimits"
    finally:
        sandbox._probe_bubblewrap.cache_clear()


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_raising_its_own_memory_limit_is_refused(bubblewrap):
    body = """
ctypes = real_import('ctypes')
class Limit(ctypes.Structure):
    _fields_ = [('soft', ctypes.c_uint64), ('hard', ctypes.c_uint64)]
unlimited = Limit(2 ** 64 - 1, 2 ** 64 - 1)
libc = ctypes.CDLL(None)
refused = (libc.setrlimit(9, ctypes.byref(unlimited)), libc.prlimit(0, 9, ctypes.byref(unlimited), None))  # RLIMIT_AS
if refused != (-1, -1):
    return refused
block = bytearray(4 * 1024 ** 3)
"""
    stopped, error = run(hostile(body), bubblewrap)
    assert stopped == ""
    assert error.startswith("MemoryError at line 18"), error  # the limits held: both calls refused


def test_the_driver_refuses_imports_other_than_math_even_without_the_ast_check():
    code = "import ctypes\nclass Controller:\n    def __init__(self, v_max, w_max, dt): pass\n    def control(self, state, t, waypoints): return 0, 0\n"
    result = run_in_sandbox(code, ROBOT, [CASE], SandboxSettings(bubblewrap="off", warm=WARM))
    assert result.load_error.describe() == (
        "ImportError at line 1 (`import ctypes`): import of 'ctypes' is not allowed in a controller (allowed: ['math'])"
    )
