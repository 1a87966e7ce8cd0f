"""An independent check of what the solver returns: the timed path's robustness recomputed here, and
the reference controller's trajectory on it."""

import math

from app.domain import Pose, TimedWaypoint
from app.solver import reference_tracking
from app.stl import Signal, hold_to_horizon, robustness


def independent_check(spec, scenario, timed: list[TimedWaypoint], start: Pose | None = None) -> tuple[float, float]:
    """(rho on the densified timed path held at its end, rho of the reference controller's trajectory),
    recomputed here.

    Also asserts the timing is physically possible: times increase and no segment is faster than v_max.
    """
    start = start or scenario.robot.start
    path = [(0.0, start.x, start.y)] + [(p.t, p.x, p.y) for p in timed]
    for (t0, x0, y0), (t1, x1, y1) in zip(path, path[1:]):
        assert t1 >= t0, f"times go backwards: {t0} -> {t1}"
        distance = math.hypot(x1 - x0, y1 - y0)
        assert distance <= scenario.robot.v_max * (t1 - t0) + 1e-6, f"segment faster than v_max at t={t1}"
    signal = Signal.from_timed_waypoints(path, period=scenario.robot.dt, max_step=0.025)
    return float(robustness(spec, hold_to_horizon(spec, signal))), reference_tracking(spec, scenario, start)(path)
