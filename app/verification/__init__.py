"""STL verification of plans: the one place that builds the signal a verifier judges, and its verdict.

    verdict = logical_verification(logical_spec(spec), scenario, start, waypoints)
    verdict = temporal_verification(spec, scenario, start, timed_waypoints)
    verdict = trajectory_verification(spec, samples, trajectory_step(scenario))
    verdict.passed, verdict.rho, verdict.explanation, verdict.check
    violations(checked_formula(check, spec), signal).clauses   # why a check failed, worst first

The cascade's verifiers, the controller stage, the solver (its search, its acceptance check) and the
replay page all call these, and nothing else holds a signal or explains a verdict (signals in
`signals`, verdicts in `verdicts`); `t3 verify` is in `cli`.
"""

from app.domain import Check
from app.verification.signals import (
    TRAJECTORY_TAIL_S,
    checked_formula,
    densified,
    held_timed_waypoints,
    held_trajectory,
    path_point_samples,
    path_points,
    path_signal,
    path_step,
    timed_path,
    timed_path_signal,
    trajectory_signal,
    trajectory_step,
)
from app.verification.verdicts import (
    MAX_PLAN_S,
    LogicalMode,
    Verdict,
    judged_robustness,
    judged_signal,
    logical_check,
    logical_spec,
    logical_verification,
    temporal_verification,
    trajectory_verification,
    violations,
)

__all__ = [
    "MAX_PLAN_S",
    "TRAJECTORY_TAIL_S",
    "Check",
    "LogicalMode",
    "Verdict",
    "checked_formula",
    "densified",
    "held_timed_waypoints",
    "held_trajectory",
    "judged_robustness",
    "judged_signal",
    "logical_check",
    "logical_spec",
    "logical_verification",
    "path_point_samples",
    "path_points",
    "path_signal",
    "path_step",
    "temporal_verification",
    "timed_path",
    "timed_path_signal",
    "trajectory_signal",
    "trajectory_step",
    "trajectory_verification",
    "violations",
]
