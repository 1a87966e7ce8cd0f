"""The host's simulation: requested controls -> clipped, flagged, integrated trajectory (our states only)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from app.controller import unicycle
from app.controller.sandbox import RobotLimits
from app.domain import KinematicFlags, Pose, TrajectorySample, step_time

_SLACK = 1e-9  # a request equal to the limit up to float noise is not a violation


def simulate(start: Pose, controls: Sequence[tuple[float, float]], robot: RobotLimits) -> tuple[list[TrajectorySample], KinematicFlags]:
    """Integrate `controls` (one pair per dt, as requested) from `start`, clipping to the limits.

    Sample k is the state at t = k dt with the clipped controls applied from then; the last sample
    (after the last control) carries v = w = 0. len(result) == len(controls) + 1.
    """
    x, y, theta = start.x, start.y, start.theta
    samples: list[TrajectorySample] = []
    v_exceeded = w_exceeded = 0
    worst_v = worst_w = 0.0
    for k, (v_requested, w_requested) in enumerate(controls):
        worst_v = max(worst_v, abs(v_requested) / robot.v_max)
        worst_w = max(worst_w, abs(w_requested) / robot.w_max)
        v_exceeded += abs(v_requested) > robot.v_max * (1 + _SLACK)
        w_exceeded += abs(w_requested) > robot.w_max * (1 + _SLACK)
        v, w = unicycle.clip(v_requested, robot.v_max), unicycle.clip(w_requested, robot.w_max)
        samples.append(TrajectorySample.model_construct(t=step_time(k, robot.dt), x=x, y=y, theta=theta, v=v, w=w))
        x, y, theta = unicycle.advance(x, y, theta, v, w, robot.dt)
    samples.append(TrajectorySample.model_construct(t=step_time(len(controls), robot.dt), x=x, y=y, theta=theta, v=0.0, w=0.0))
    flags = KinematicFlags(
        steps=len(controls), v_exceeded=v_exceeded, w_exceeded=w_exceeded, worst_v=worst_v, worst_w=worst_w
    )
    return samples, flags


def densified(samples: Sequence[TrajectorySample], max_step: float) -> tuple[list[float], list[float], list[float]]:
    """(t, x, y) on a uniform grid fine enough that consecutive points are at most `max_step` apart.

    Between two samples the Euler model moves on a straight line at constant speed, so linear
    interpolation is exactly the path the model drives; this keeps thin regions (a 0.2 m door) from
    being stepped over between two 0.1 s samples.
    """
    if len(samples) < 2:
        return [s.t for s in samples], [s.x for s in samples], [s.y for s in samples]
    longest = max(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(samples, samples[1:]))
    parts = max(1, math.ceil(longest / max_step - 1e-9))
    period = (samples[1].t - samples[0].t) / parts
    xs, ys = [], []
    for a, b in zip(samples, samples[1:]):
        for j in range(parts):
            f = j / parts
            xs.append(a.x + f * (b.x - a.x))
            ys.append(a.y + f * (b.y - a.y))
    xs.append(samples[-1].x)
    ys.append(samples[-1].y)
    start = samples[0].t
    return [start + i * period for i in range(len(xs))], xs, ys
