"""Polling for a condition another thread or process makes true."""

import time


def wait_for(condition, timeout: float = 10.0, what: str = "condition"):
    """The first truthy value of `condition()`, polled every 50 ms; AssertionError naming `what` after `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} did not happen within {timeout} s")
