"""Resources as clients see them (the API and `t3 plan --json`), built from domain records."""

from app.resources.plans import (
    AttemptResource,
    PlanLinks,
    PlanResource,
    PlanState,
    attempt_resource,
    in_process_state,
    plan_resource,
)

__all__ = [
    "AttemptResource",
    "PlanLinks",
    "PlanResource",
    "PlanState",
    "attempt_resource",
    "in_process_state",
    "plan_resource",
]
