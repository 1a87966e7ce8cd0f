"""The worker process: claim plans, hold their leases, run them with a `PlanRunner`, persist every attempt.

`t3 worker` (in `app.composition`) builds the runner and starts a `Worker`.
"""

from workers.liveness import default_worker_id
from workers.runner import PlanRunner
from workers.worker import Worker

__all__ = [
    "PlanRunner",
    "Worker",
    "default_worker_id",
]
