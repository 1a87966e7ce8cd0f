"""The LLM-free backend: a search over region visits verified by the STL engine.

    result = solve(scenario.spec(stl), scenario, effort=40_000)   # budget_s: the caller's deadline, if any
    result.status            # "solved" | "unsatisfiable" | "gave_up"
    result.timed_waypoints   # after the start; rho >= 0 on the densified timed path when solved

`SolverTaskPlanner` / `SolverTimePlanner` put it behind the cascade's stage interfaces, and
`solver_planners()` makes the pair for one plan (imported on first use, so `solve` works without the
cascade). Design: docs/solver.md.
"""

from app.solver._solve import (
    DEFAULT_EFFORT,
    MAX_BUDGET_S,
    MAX_EFFORT,
    AcceptCheck,
    ProgressCallback,
    SolverResult,
    SolverStatus,
    solve,
    solve_times,
)
from app.solver._tracking import reference_tracking, stage_acceptance

__all__ = [
    "DEFAULT_EFFORT",
    "MAX_BUDGET_S",
    "MAX_EFFORT",
    "AcceptCheck",
    "ProgressCallback",
    "SolverResult",
    "SolverStatus",
    "SolverTaskPlanner",
    "SolverTimePlanner",
    "reference_tracking",
    "solver_planners",
    "solve",
    "solve_times",
    "stage_acceptance",
]


def __getattr__(name: str):
    if name in ("SolverTaskPlanner", "SolverTimePlanner", "solver_planners"):
        from app.solver import _backend

        return getattr(_backend, name)
    raise AttributeError(f"module 'app.solver' has no attribute {name!r}")
