"""Whether a worker's process still runs: the owner name a worker puts on its leases, and what it tells.

A lease owner is `<domain>:<pid>:<tag>`. The domain (`local_process_domain`) is where a pid means one
process: this host's name plus its pid namespace, so containers on one host, which share the name's
prefix but not their pid namespaces, never judge each other's pids. The random tag tells two workers
of one pid apart (an earlier worker of this process, or an earlier process that had this pid).
"""

import os
import secrets
import socket
from collections.abc import Collection


def local_process_domain() -> str:
    """This host's name plus its pid namespace (just the name where the namespace cannot be read)."""
    try:
        namespace = os.readlink("/proc/self/ns/pid").removeprefix("pid:").strip("[]")
    except OSError:
        namespace = ""
    host = socket.gethostname()
    return f"{host}~{namespace}" if namespace else host


def default_worker_id() -> str:
    """`<domain>:<pid>:<random tag>`: a new worker's owner name, the form `owner_gone` reads."""
    return f"{local_process_domain()}:{os.getpid()}:{secrets.token_hex(3)}"


def process_alive(pid: int) -> bool:
    """Whether process `pid` exists here and is not a zombie (a killed child nobody has waited for)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            state = stat.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in (b"Z", b"X")


def owner_gone(owner: str, *, domain: str, live_owners: Collection[str]) -> bool:
    """Whether the worker that named itself `owner` (a name of `domain`) is gone: its pid does not run here
    any more, or it is this very process and `owner` is not one of `live_owners` (this process's running
    workers). A pid reused by another process looks alive, and names of other domains or of another form
    are never judged gone: their leases simply expire."""
    prefix = domain + ":"
    if not owner.startswith(prefix):
        return False
    pid_text, _, _tag = owner[len(prefix):].partition(":")
    if not pid_text.isdigit():
        return False
    pid = int(pid_text)
    if pid == os.getpid():
        return owner not in live_owners
    return not process_alive(pid)
