"""Which lease owners `workers.liveness` judges gone: only names of this domain whose process is not running."""

import os
import signal
import subprocess
import sys
import time

from workers.liveness import default_worker_id, local_process_domain, owner_gone, process_alive


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_new_worker_id_names_this_domain_and_this_pid():
    domain, pid, tag = default_worker_id().rsplit(":", 2)
    assert (domain, int(pid), len(tag)) == (local_process_domain(), os.getpid(), 6)
    assert default_worker_id() != default_worker_id()


def test_an_owner_is_gone_when_its_pid_runs_no_more_here():
    domain = local_process_domain()
    assert owner_gone(f"{domain}:{_dead_pid()}:aaaaaa", domain=domain, live_owners=())
    assert not owner_gone(f"{domain}:{os.getppid()}:aaaaaa", domain=domain, live_owners=())


def test_this_process_owners_are_gone_unless_they_are_its_running_workers():
    domain, me = local_process_domain(), default_worker_id()
    assert owner_gone(me, domain=domain, live_owners=())
    assert not owner_gone(me, domain=domain, live_owners={me})


def test_owners_of_other_domains_and_of_another_form_are_never_judged():
    domain = local_process_domain()
    assert not owner_gone(f"other-host:{_dead_pid()}:aaaaaa", domain=domain, live_owners=())
    assert not owner_gone(f"{domain}:worker-a:aaaaaa", domain=domain, live_owners=())
    assert not owner_gone("worker-a", domain=domain, live_owners=())


def test_a_killed_child_nobody_waited_for_is_not_alive():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert process_alive(child.pid)
        os.kill(child.pid, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while process_alive(child.pid) and time.monotonic() < deadline:  # a zombie until waited for
            time.sleep(0.01)
        assert not process_alive(child.pid)
    finally:
        child.wait()
