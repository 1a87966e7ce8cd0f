"""The warm sandbox: runs forked from one server per host process keep apart from each other and from it.

What a run could reach of another is what the fork shares: the server's memory (the modules it imported,
anything it held) and the server process itself. The hostile controllers reach the driver's globals and
the real `__import__` as in test_sandbox.py (the AST filter bypassed), so what is tested is the boundary.
"""

import os
import signal
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from app.controller import SandboxSettings, run_in_sandbox
from app.controller.sandbox_process import warm_server_pids
from app.robot import reference_code
from tests.controller.hostile import BUBBLEWRAP_MODES, CASE, REAL_IMPORT, ROBOT



def controller(init_body: str, control: str = "return 1.0, 0.0") -> str:
    body = "\n".join("        " + line for line in init_body.strip().splitlines())
    return REAL_IMPORT + f'''
class Controller:
    def __init__(self, v_max, w_max, dt):
{body}

    def control(self, state, t, waypoints):
        {control}
'''


def run(code: str, bubblewrap: str, **limits):
    return run_in_sandbox(code, ROBOT, [CASE], SandboxSettings(bubblewrap=bubblewrap, **{"wall_s": 10.0, **limits}))


def error_of(result) -> str:
    assert result.stopped is None, result.stopped
    return result.cases[0].error.message if result.cases[0].error else ""


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_what_a_run_changes_in_the_modules_it_shares_is_gone_for_the_next(bubblewrap):
    tamper = controller("""
math = real_import('math')
math.pi = 3.0
real_import('builtins').len = lambda value: 0
sys = real_import('sys')
sys.modules['json'].dumps = None
sys.t3_left_behind = 'by an earlier run'
""")
    assert error_of(run(tamper, bubblewrap)) == ""
    look = controller("""
math, sys = real_import('math'), real_import('sys')
raise RuntimeError(repr((math.pi, len('abc'), sys.modules['json'].dumps is None, hasattr(sys, 't3_left_behind'))))
""")
    assert error_of(run(look, bubblewrap)) == repr((3.141592653589793, 3, False, False))


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_a_run_finds_nothing_of_an_earlier_runs_code_in_its_memory(bubblewrap):
    secret = "t3-secret-of-plan-one-" + os.urandom(6).hex()
    first = controller(f"self.kept = {secret!r}", control=f"return (1.0 if {secret!r} else 0.0), 0.0")
    assert run(first, bubblewrap).cases[0].controls[0] == (1.0, 0.0)
    # The search's own code holds the secret in two halves, joined only when it runs (no constant folding).
    search = controller(f"""
gc, sys, linecache = real_import('gc'), real_import('sys'), real_import('linecache')
needle = ''.join([{secret[:22]!r}, {secret[22:]!r}])
texts = [entry for lines in linecache.cache.values() for entry in (lines[2] if len(lines) > 2 else [])]
for item in gc.get_objects():
    if isinstance(item, dict):
        texts += [value for value in item.values() if isinstance(value, str)]
    elif isinstance(item, (list, tuple)):
        texts += [value for value in item if isinstance(value, str)]
found = sorted({{text[:80] for text in texts if needle in text}})
raise RuntimeError('found ' + repr(found) + ' in ' + str(len(texts)))
""")
    message = error_of(run(search, bubblewrap))
    assert message.startswith("found [] in "), message
    assert int(message.rsplit(" ", 1)[1]) > 1000  # it did look through the heap's strings


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_signalling_its_supervisor_or_server_kills_the_run_and_the_server_serves_on(bubblewrap):
    run(reference_code(), bubblewrap)  # the server is up
    servers = warm_server_pids(bubblewrap != "off")
    for target in ("os.getppid()", str(servers[-1])):
        result = run(controller(f"os = real_import('os')\nos.kill({target}, 9)"), bubblewrap)
        assert result.stopped is not None and result.stopped.startswith("killed by the sandbox"), result.stopped
    assert set(servers) <= set(warm_server_pids(bubblewrap != "off"))
    assert run(reference_code(), bubblewrap).cases[0].error is None


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_a_server_that_died_is_started_again_at_the_next_run(bubblewrap):
    run(reference_code(), bubblewrap)
    mode = bubblewrap != "off"
    before = warm_server_pids(mode)
    os.kill(before[-1], signal.SIGKILL)  # the server's interpreter (bubblewrap's goes with it)
    deadline = time.monotonic() + 5
    while set(before) & set(warm_server_pids(mode)) and time.monotonic() < deadline:
        time.sleep(0.02)
    result = run(reference_code(), bubblewrap)
    assert result.stopped is None and result.cases[0].error is None
    assert warm_server_pids(mode) and not set(before) & set(warm_server_pids(mode))


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_runs_at_once_each_get_their_own_results(bubblewrap):
    def speed(index: int) -> tuple[float, float]:
        code = controller("import math", control=f"return {index / 10}, 0.0")
        result = run(code, bubblewrap)
        assert result.stopped is None
        return result.cases[0].controls[-1]

    with ThreadPoolExecutor(8) as pool:
        assert list(pool.map(speed, range(16))) == [(index / 10, 0.0) for index in range(16)]


@pytest.mark.parametrize("bubblewrap", BUBBLEWRAP_MODES)
def test_a_hung_run_is_killed_at_its_deadline_while_another_finishes(bubblewrap):
    with ThreadPoolExecutor(2) as pool:
        hung = pool.submit(run, controller("while True:\n    pass"), bubblewrap, wall_s=1.0, cpu_s=30)
        quick = pool.submit(run, reference_code(), bubblewrap)
        assert quick.result().cases[0].error is None
        assert hung.result().stopped == "timed out: the controller did not finish within the 1 s wall-clock limit (killed)"
