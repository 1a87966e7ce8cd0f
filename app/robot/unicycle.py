"""The unicycle model, stepped by OUR code only: x' = x + v cos(th) dt, y' = y + v sin(th) dt, th' = th + w dt.

This module is standard library only on purpose: the sandbox driver loads it by path inside the
isolated interpreter (no site-packages there) to feed the controller its state, and the host imports
it to re-simulate the returned controls. Both runs execute the same float operations in the same
order, so the host's states are bit-for-bit the states the controller saw.
"""

import math


def clip(value: float, limit: float) -> float:
    """`value` limited to [-limit, limit]."""
    return max(-limit, min(limit, value))


def advance(x: float, y: float, theta: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """One explicit Euler step of the unicycle under already-clipped controls (v, w) held for dt."""
    return x + v * math.cos(theta) * dt, y + v * math.sin(theta) * dt, theta + w * dt


def step_count(duration: float, dt: float) -> int:
    """Steps needed to cover `duration` seconds (a whole number of dt, rounding up past float noise)."""
    return max(0, math.ceil(duration / dt - 1e-9))
