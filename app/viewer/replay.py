"""Attempts as things to replay: a timed track per attempt, its colours by progress, and where it fails.

A task attempt's waypoints have no times: its track is paced at the robot's top speed so that it
can be replayed like the others (the side panel says so). A time attempt moves in straight lines
between its timed waypoints; a trajectory attempt is the simulator's own samples, headings included.
The verifier's violation is recomputed by `app.verification` (`violations`) on the signal of the check
that judged the attempt, built there as for the verifier, so the map can mark the place and the moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.domain import Check, Pose, TimedWaypoint, TrajectorySample, Waypoint
from app.scenarios import Scenario
from app.stl import Signal
from app.verification import (
    checked_formula,
    path_points,
    path_signal,
    timed_path,
    timed_path_signal,
    trajectory_signal,
    trajectory_step,
    violations,
)
from app.viewer.source import AttemptRecord, PlanRecord

TrackKind = Literal["waypoints", "timed", "trajectory"]


@dataclass(frozen=True)
class Violation:
    """The worst failing clause: where and when, and the verifier's words."""

    x: float
    y: float
    time: float
    label: str
    text: str


@dataclass(frozen=True)
class Track:
    """A replayable path: times (seconds from the start), positions and headings, one row per sample."""

    kind: TrackKind
    t: np.ndarray
    xy: np.ndarray
    theta: np.ndarray
    corners: np.ndarray  # the waypoints themselves (for markers), (k, 2)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def pose_at(self, time: float) -> tuple[float, float, float]:
        """Position and heading at `time`, interpolated; clamped to the track's ends."""
        t = self.t
        if time <= t[0] or len(t) == 1:
            return float(self.xy[0, 0]), float(self.xy[0, 1]), float(self.theta[0])
        if time >= t[-1]:
            return float(self.xy[-1, 0]), float(self.xy[-1, 1]), float(self.theta[-1])
        i = int(np.searchsorted(t, time, side="right")) - 1
        span = t[i + 1] - t[i]
        f = 0.0 if span <= 0 else (time - t[i]) / span
        x, y = self.xy[i] + f * (self.xy[i + 1] - self.xy[i])
        return float(x), float(y), float(self.theta[i] if self.kind != "trajectory" else _lerp_angle(
            self.theta[i], self.theta[i + 1], f))

    def segments(self) -> np.ndarray:
        """Consecutive point pairs as a (n-1, 2, 2) array (the line segments to draw)."""
        return np.stack([self.xy[:-1], self.xy[1:]], axis=1)

    @property
    def length(self) -> float:
        """The distance travelled along the track (metres)."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum()) if len(self.xy) > 1 else 0.0

    def settled_at(self, tolerance: float = 0.02) -> float:
        """The time (from the start) the robot last moves: from then on it holds within `tolerance` metres of
        its final position (a plan that arrives at 5 s and waits to 25 s settles at 5 s)."""
        away = np.hypot(*(self.xy - self.xy[-1]).T) > tolerance
        if not away.any():
            return 0.0
        last = int(np.nonzero(away)[0][-1])  # the last sample still away; the next one has arrived
        return float(self.t[min(last + 1, len(self.t) - 1)] - self.t[0])

    def segment_colours(self) -> np.ndarray:
        """One RGB colour per segment (uint8, (n-1, 3)) by progress along the path: the share of its length
        travelled, from the start (dark blue) to the end (yellow). Not by time: a long hold at the goal would
        squeeze the whole movement into the first colours."""
        if len(self.xy) < 2:
            return np.zeros((0, 3), dtype=np.uint8)
        steps = np.hypot(*np.diff(self.xy, axis=0).T)
        total = steps.sum()
        if total <= 0:
            return path_colours(np.zeros(len(steps)))
        travelled = np.cumsum(steps) - steps / 2
        return path_colours(travelled / total)


# viridis, five anchors: "dark = start, bright = end" (the side panel's legend draws the same ramp)
PATH_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float)


def path_colours(fraction: np.ndarray) -> np.ndarray:
    """Colours on the path ramp for fractions in [0, 1]."""
    fraction = np.clip(np.asarray(fraction, dtype=float), 0.0, 1.0) * (len(PATH_RAMP) - 1)
    low = np.floor(fraction).astype(int).clip(0, len(PATH_RAMP) - 2)
    f = (fraction - low)[:, None]
    return np.round(PATH_RAMP[low] * (1 - f) + PATH_RAMP[low + 1] * f).astype(np.uint8)


def _lerp_angle(a: float, b: float, f: float) -> float:
    delta = math.atan2(math.sin(b - a), math.cos(b - a))
    return a + f * delta


def start_pose(plan: PlanRecord, scenario: Scenario) -> Pose:
    return plan.start or scenario.robot.start


def _headings(xy: np.ndarray, first: float) -> np.ndarray:
    """Heading of each sample: the direction of the segment leaving it (the last keeps the previous)."""
    theta = np.full(len(xy), first, dtype=float)
    for i in range(len(xy) - 1):
        dx, dy = xy[i + 1] - xy[i]
        theta[i] = math.atan2(dy, dx) if (dx or dy) else (theta[i - 1] if i else first)
    if len(xy) > 1:
        theta[-1] = theta[-2]
    return theta


def _number_rows(value: Any, width: int) -> np.ndarray | None:
    """`value` as an (n, width) float array, or None when it is not a list of numeric rows."""
    try:
        rows = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if rows.ndim != 2 or rows.shape[0] == 0 or rows.shape[1] < width or not np.all(np.isfinite(rows[:, :width])):
        return None
    return rows[:, :width]


def track_of(attempt: AttemptRecord, start: Pose, v_max: float) -> Track | None:
    """The attempt's path as a track, or None for stages without one (translation, controller)."""
    parsed = attempt.parsed
    if attempt.stage == "task":
        rows = _number_rows(parsed, 2)
        if rows is None:
            return None
        xy = np.asarray(path_points(start, [Waypoint(x=float(x), y=float(y)) for x, y in rows]), dtype=float)
        steps = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        t = np.concatenate([[0.0], np.cumsum(steps) / v_max])
        return Track("waypoints", t, xy, _headings(xy, start.theta), xy.copy())
    if attempt.stage == "time":
        rows = _number_rows(parsed, 3)
        if rows is None:
            return None
        timed = timed_path(start, [TimedWaypoint(x=float(x), y=float(y), t=float(t)) for x, y, t in rows])
        if any(b[0] < a[0] for a, b in zip(timed, timed[1:])):
            timed.sort(key=lambda row: row[0])  # impossible times: still show the places, in time order
        t = np.array([row[0] for row in timed])
        xy = np.array([row[1:] for row in timed])
        return Track("timed", t, xy, _headings(xy, start.theta), xy.copy())
    if attempt.stage == "trajectory":
        return trajectory_track(parsed)
    return None


def trajectory_track(samples: Any) -> Track | None:
    """A track from trajectory samples (`app.domain.TrajectorySample` dicts)."""
    if not isinstance(samples, list) or not samples or not all(isinstance(s, dict) for s in samples):
        return None
    try:
        t = np.array([float(s["t"]) for s in samples])
        xy = np.array([[float(s["x"]), float(s["y"])] for s in samples])
        theta = np.array([float(s.get("theta", 0.0)) for s in samples])
    except (KeyError, TypeError, ValueError):
        return None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xy))):
        return None
    return Track("trajectory", t, xy, theta, xy[[0, -1]])


def violations_of(
    attempt: AttemptRecord, track: Track | None, plan: PlanRecord, scenario: Scenario, limit: int = 3
) -> list[Violation]:
    """Where the failing clauses fail (worst first), recomputed on the signal the cascade's verifier used."""
    if track is None or attempt.verdict == "pass" or not plan.spec_stl:
        return []
    check = attempt.check or _CHECK_OF_TRACK[track.kind]
    try:
        formula = checked_formula(check, scenario.spec(plan.spec_stl))
        result = violations(formula, _judged_signal(track, scenario), limit=limit)
    except Exception:  # a spec or path the verifier refused: the stored explanation still says why
        return []
    marked = []
    for clause in result.clauses[:limit]:
        if clause.x is None or clause.y is None:
            continue
        if track.kind == "waypoints":
            # index time: the clause's time is a sample of the densified path; replay time is paced
            moment = track_time_at(track, clause.x, clause.y)
            label = f"{clause.text}: path point {int(round(clause.time))}"
        else:
            moment = float(clause.time)
            label = f"{clause.text}: t = {moment:.2f} s"
        marked.append(Violation(float(clause.x), float(clause.y), moment, label, clause.message))
    return marked


# Attempts stored before each attempt named its check were judged by these.
_CHECK_OF_TRACK: dict[TrackKind, Check] = {"waypoints": "logical_relaxed", "timed": "temporal", "trajectory": "trajectory"}


def _judged_signal(track: Track, scenario: Scenario) -> Signal:
    """The signal the verifier judged for this track."""
    if track.kind == "waypoints":
        return path_signal(scenario, [(float(x), float(y)) for x, y in track.xy])
    if track.kind == "timed":
        return timed_path_signal(scenario, [(float(t), float(x), float(y)) for t, (x, y) in zip(track.t, track.xy)])
    samples = [
        TrajectorySample.model_construct(t=float(t), x=float(x), y=float(y), theta=float(theta))
        for t, (x, y), theta in zip(track.t, track.xy, track.theta)
    ]
    return trajectory_signal(samples, trajectory_step(scenario))


def track_time_at(track: Track, x: float, y: float) -> float:
    """The track time of the point nearest to (x, y) on the track's segments."""
    if len(track.xy) < 2:
        return float(track.t[0])
    a, b = track.xy[:-1], track.xy[1:]
    d = b - a
    length2 = np.maximum((d**2).sum(axis=1), 1e-12)
    f = np.clip(((np.array([x, y]) - a) * d).sum(axis=1) / length2, 0, 1)
    nearest = a + f[:, None] * d
    i = int(np.argmin(((nearest - [x, y]) ** 2).sum(axis=1)))
    return float(track.t[i] + f[i] * (track.t[i + 1] - track.t[i]))
