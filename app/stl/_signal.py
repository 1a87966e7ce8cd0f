"""Discrete-time traces: uniform time stamps with an explicit period, and named value arrays.

Three constructors match the three things the cascade checks:
- `Signal.from_path`: a waypoint path without times, densified, index time (period 1).
- `Signal.from_timed_waypoints`: piecewise-linear motion between timed waypoints, resampled.
- `Signal.from_samples`: a simulated trajectory (uniform time stamps, or resampled at `period`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol, TypeAlias, TypeGuard

import numpy as np
import numpy.typing as npt

from ._errors import StlSignalError

__all__ = ["DEFAULT_MAX_STEP", "MAX_SAMPLES", "Signal"]


class _HasXY(Protocol):
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...


class _HasTXY(_HasXY, Protocol):
    @property
    def t(self) -> float: ...


# What the constructors accept as points: objects with `.x .y` (`.t .x .y`), rows of numbers, or an array.
PointsLike: TypeAlias = Iterable[_HasXY | Sequence[float]] | npt.NDArray[Any]
TimedPointsLike: TypeAlias = Iterable[_HasTXY | Sequence[float]] | npt.NDArray[Any]

# A quarter of the thinnest region in the reference scenarios (walls and doors are 0.2 m thick).
DEFAULT_MAX_STEP = 0.05
# The most samples a constructor builds (16 MB a column): counted before anything is allocated, so a
# waypoint at 1e12 m or two waypoints a nanosecond apart are an StlSignalError, not a MemoryError.
MAX_SAMPLES = 2_000_000
_UNIFORM_TOLERANCE = 1e-6  # relative deviation of a time step still counted as uniform


def _as_array(name: str, values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise StlSignalError(f"signal {name!r} must be one-dimensional, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        index = int(np.flatnonzero(~np.isfinite(array))[0])
        raise StlSignalError(f"signal {name!r} has a non-finite value at sample {index}")
    return array


class Signal:
    """A trace: `t` (seconds, uniform with step `period`) and value arrays such as `x`, `y`.

    `period` is the spacing of the samples (what time windows count in). `base_period` is the time
    step the trace was made at before densification (the scenario's dt), a whole multiple of
    `period`: `next` steps by it, so densifying a trace does not change what `next` means.
    `held`: the trace stands for a robot that stays at its final sample forever (see `hold`), and
    robustness looks past the last sample as if it repeated.

    Formulas read variables by name; `t` and `time` read the time stamps unless the trace has a
    signal of that name.
    """

    __slots__ = ("t", "period", "base_period", "base_stride", "values", "index_time", "held")

    def __init__(
        self,
        t: npt.ArrayLike,
        values: Mapping[str, npt.ArrayLike],
        period: float,
        index_time: bool = False,
        base_period: float | None = None,
        held: bool = False,
    ) -> None:
        self.index_time = index_time  # True for a path without times (sample i at "time" i)
        self.held = held
        self.t = _as_array("t", t)
        if len(self.t) == 0:
            raise StlSignalError("a trace needs at least one sample")
        if not (math.isfinite(period) and period > 0):
            raise StlSignalError(f"the sampling period must be a positive number of seconds, not {period}")
        self.period = float(period)
        self.base_period = self.period if base_period is None else float(base_period)
        stride = self.base_period / self.period
        if not (math.isfinite(stride) and stride >= 1 - _UNIFORM_TOLERANCE):
            raise StlSignalError(
                f"the base period ({base_period} s) must be a positive multiple of the sampling period ({period:g} s)"
            )
        self.base_stride = round(stride)  # samples per base period
        if abs(stride - self.base_stride) > _UNIFORM_TOLERANCE * stride:
            raise StlSignalError(
                f"the base period {base_period:g} s must be a whole multiple of the sampling period {period:g} s"
            )
        self.values = {name: _as_array(name, array) for name, array in values.items()}
        for name, array in self.values.items():
            if len(array) != len(self.t):
                raise StlSignalError(f"signal {name!r} has {len(array)} samples but the trace has {len(self.t)}")

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        names = ", ".join(self.values)
        base = f", base period {self.base_period:g} s" if self.base_stride > 1 else ""
        held = ", held" if self.held else ""
        return f"Signal({len(self)} samples, period {self.period:g} s{base}{held}, signals {names})"

    @property
    def x(self) -> np.ndarray:
        return self.values["x"]

    @property
    def y(self) -> np.ndarray:
        return self.values["y"]

    def variable(self, name: str) -> np.ndarray:
        if name in self.values:
            return self.values[name]
        if name in ("t", "time"):
            return self.t
        known = ", ".join(sorted(self.values)) or "none"
        raise StlSignalError(f"the formula reads signal {name!r}, which this trace lacks (it has: {known})")

    def position(self, index: int) -> tuple[float, float] | None:
        if "x" in self.values and "y" in self.values:
            return float(self.values["x"][index]), float(self.values["y"][index])
        return None

    # -- constructors ----------------------------------------------------------------------------
    @classmethod
    def from_samples(
        cls, t: npt.ArrayLike, x: npt.ArrayLike, y: npt.ArrayLike, period: float | None = None,
        max_step: float | None = None, **others: npt.ArrayLike,
    ) -> Signal:
        """A sampled trajectory. Uniform time stamps are kept as they are (period = their step).

        With `period`, samples are resampled linearly on a grid of that step from the first time stamp.
        With `max_step`, the step is further divided by the smallest integer that keeps consecutive
        positions at most `max_step` apart (linear interpolation): pass it when thin regions matter,
        since at 3 m/s a 0.1 s step jumps 0.3 m, over a 0.2 m door; the undivided step stays the
        `base_period` (what `next` steps by). Time stamps must strictly
        increase; uneven stamps need `period`. One sample is a valid trace (period 1 s unless given:
        no window other than [0, ...] reaches another sample anyway).
        """
        signal = cls._from_samples(t, x, y, period, others)
        if max_step is None or len(signal) < 2:
            return signal
        if not max_step > 0:
            raise StlSignalError(f"max_step must be a positive distance, not {max_step}")
        with np.errstate(over="ignore"):  # a jump or part count past float range is inf, refused below
            jumps = np.hypot(np.diff(signal.x), np.diff(signal.y))
            widest = int(np.argmax(jumps))
            parts_needed = max(1.0, float(np.ceil(jumps[widest] / max_step - 1e-9)))
        _check_count(
            (len(signal) - 1) * parts_needed + 1,
            f"the trajectory resampled so that samples are at most {max_step:g} m apart (its widest step, "
            f"from sample {widest} to {widest + 1}, is {jumps[widest]:.3g} m)",
        )
        parts = int(parts_needed)
        if parts == 1:
            return signal
        step = signal.period / parts
        grid = signal.t[0] + step * np.arange((len(signal) - 1) * parts + 1)
        values = {name: np.interp(grid, signal.t, column) for name, column in signal.values.items()}
        return cls(grid, values, step, base_period=signal.period)

    @classmethod
    def _from_samples(
        cls, t: npt.ArrayLike, x: npt.ArrayLike, y: npt.ArrayLike, period: float | None,
        others: Mapping[str, npt.ArrayLike],
    ) -> Signal:
        times = _as_array("t", t)
        columns = {"x": _as_array("x", x), "y": _as_array("y", y)}
        columns.update({name: _as_array(name, value) for name, value in others.items()})
        for name, column in columns.items():
            if len(column) != len(times):
                raise StlSignalError(f"signal {name!r} has {len(column)} samples but t has {len(times)}")
        if len(times) == 0:
            raise StlSignalError("a trace needs at least one sample")
        steps = np.diff(times)
        if np.any(steps <= 0):
            index = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise StlSignalError(
                f"time stamps must strictly increase: sample {index} has t = {times[index]:g} s after "
                f"t = {times[index - 1]:g} s"
            )
        if len(times) == 1:
            return cls(times, columns, period if period is not None else 1.0)
        step = float((times[-1] - times[0]) / (len(times) - 1))
        uniform = bool(np.all(np.abs(steps - step) <= _UNIFORM_TOLERANCE * step))
        if period is None:
            if not uniform:
                index = int(np.argmax(np.abs(steps - step))) + 1
                raise StlSignalError(
                    f"time stamps are uneven (step before sample {index} is {steps[index - 1]:g} s, mean "
                    f"{step:g} s): pass a sampling period to resample the trajectory"
                )
            return cls(times[0] + step * np.arange(len(times)), columns, step)
        if uniform and abs(step - period) <= _UNIFORM_TOLERANCE * period:
            return cls(times[0] + period * np.arange(len(times)), columns, period)
        span = float(times[-1] - times[0])
        _check_count(span / period + 1, f"the trajectory resampled every {period:g} s over its {span:g} s")
        count = int(math.floor(span / period + 1e-9)) + 1
        grid = times[0] + period * np.arange(count)
        return cls(grid, {name: np.interp(grid, times, column) for name, column in columns.items()}, period)

    @classmethod
    def from_path(cls, points: PointsLike, max_step: float = DEFAULT_MAX_STEP) -> Signal:
        """A waypoint path without times: every segment split so samples are at most `max_step` apart.

        Sample i is at time i (index time, period 1), as the authors' logical verification does. Every
        waypoint is a sample; repeated consecutive waypoints count once.
        """
        xy = _points(points, "path")
        if max_step is None or not (max_step > 0):
            raise StlSignalError(f"max_step must be a positive distance, not {max_step}")
        starts, ends = xy[:-1], xy[1:]
        with np.errstate(over="ignore"):  # a length or piece count past float range is inf, refused below
            lengths = np.hypot(*(ends - starts).T)
            pieces = np.where(lengths > 0, np.maximum(1, np.ceil(lengths / max_step - 1e-9)), 0)
        if len(lengths):
            longest = int(np.argmax(lengths))
            _check_count(
                float(pieces.sum()) + 1,
                f"the path with samples at most {max_step:g} m apart (its longest segment, from point {longest} "
                f"({_xy_text(starts[longest])}) to point {longest + 1} ({_xy_text(ends[longest])}), is "
                f"{lengths[longest]:.3g} m long)",
            )
        pieces = pieces.astype(int)
        owner = np.repeat(np.arange(len(lengths)), pieces)
        first = np.cumsum(pieces) - pieces
        fraction = (np.arange(int(pieces.sum())) - first[owner]) / np.maximum(pieces[owner], 1)
        samples = starts[owner] + fraction[:, None] * (ends[owner] - starts[owner])
        samples = np.vstack([samples, xy[-1:]])
        return cls(np.arange(len(samples), dtype=float), {"x": samples[:, 0], "y": samples[:, 1]}, 1.0, index_time=True)

    @classmethod
    def from_timed_waypoints(cls, txy: TimedPointsLike, period: float, max_step: float | None = DEFAULT_MAX_STEP) -> Signal:
        """Straight-line motion between timed waypoints `(t, x, y)` (or objects with `.t .x .y`).

        The trace starts at t = 0 (the robot waits at the first waypoint until its time) and ends at
        the first grid point at or after the last waypoint's time (waiting there). The grid step is
        `period`, divided by the smallest integer that keeps consecutive samples at most `max_step`
        apart (bounds stay whole multiples of the original period, which is the `base_period`). Times
        must not decrease; two
        waypoints at the same time must be at the same place.
        """
        rows = _timed_rows(txy)
        times, xy = rows[:, 0], rows[:, 1:]
        if not (math.isfinite(period) and period > 0):
            raise StlSignalError(f"the sampling period must be a positive number of seconds, not {period}")
        if times[0] < 0:
            raise StlSignalError(f"waypoint 0 has a negative time ({times[0]:g} s)")
        gaps = np.diff(times)
        with np.errstate(over="ignore"):  # a distance or speed past float range is inf, refused below
            distances = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        for index in np.flatnonzero(gaps < 0):
            raise StlSignalError(
                f"waypoint times must not decrease: waypoint {index + 1} at {times[index + 1]:g} s comes after "
                f"waypoint {index} at {times[index]:g} s"
            )
        for index in np.flatnonzero((gaps == 0) & (distances > 0)):
            raise StlSignalError(
                f"waypoints {index} and {index + 1} share time {times[index]:g} s but are "
                f"{distances[index]:.3g} m apart (an instant jump)"
            )
        kept = np.flatnonzero(np.concatenate([[True], gaps > 0]))
        times, xy = times[kept], xy[kept]
        parts, why = 1.0, ""
        if max_step is not None and len(times) > 1:
            with np.errstate(over="ignore"):
                speeds = np.hypot(*np.diff(xy, axis=0).T) / np.diff(times)
            fastest = int(np.argmax(speeds))
            parts = max(1.0, float(speeds[fastest]) * period / max_step)
            why = (
                f", divided so that samples are at most {max_step:g} m apart at its fastest segment (from "
                f"waypoint {kept[fastest]} to {kept[fastest + 1]}, {speeds[fastest]:.3g} m/s)"
            )
        parts = float(np.ceil(parts - 1e-9))  # a float: it is inf for two waypoints a few picoseconds apart
        _check_count(
            float(times[-1]) / period * parts + 1, f"the timed path to t = {times[-1]:g} s on a {period:g} s grid{why}"
        )
        step = period / int(parts)
        count = int(math.ceil(times[-1] / step - 1e-9)) + 1
        grid = step * np.arange(count)
        columns = {"x": np.interp(grid, times, xy[:, 0]), "y": np.interp(grid, times, xy[:, 1])}
        return cls(grid, columns, step, base_period=period)


def _check_count(count: float, what: str) -> None:
    """Refuse a trace of more than `MAX_SAMPLES` samples before it is allocated; `what` says which and why."""
    if not count <= MAX_SAMPLES:  # also a count that overflowed to inf
        shown = f"{count:,.0f}" if count < 1e15 else f"{count:.3g}"
        raise StlSignalError(f"{what} needs {shown} samples, more than the {MAX_SAMPLES:,} a trace may have")


def _xy_text(point: npt.NDArray[np.float64]) -> str:
    return f"{point[0]:g}, {point[1]:g}"


def _points(points: PointsLike, what: str) -> npt.NDArray[np.float64]:
    rows = [(p.x, p.y) if hasattr(p, "x") and hasattr(p, "y") else p for p in points]
    try:
        xy = np.asarray(rows, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StlSignalError(f"the {what} must be a list of [x, y] points") from exc
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0:
        raise StlSignalError(f"the {what} must be a non-empty list of [x, y] points, got shape {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise StlSignalError(f"the {what} has a non-finite coordinate")
    return xy


def _is_timed_point(point: object) -> TypeGuard[_HasTXY]:
    return hasattr(point, "t")


def _timed_rows(txy: TimedPointsLike) -> npt.NDArray[np.float64]:
    rows = [(p.t, p.x, p.y) if _is_timed_point(p) else p for p in txy]
    try:
        array = np.asarray(rows, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StlSignalError("timed waypoints must be a list of (t, x, y) rows") from exc
    if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
        raise StlSignalError(f"timed waypoints must be a non-empty list of (t, x, y) rows, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise StlSignalError("a timed waypoint has a non-finite value")
    return array
