"""`t3 verify`: robustness of a trajectory, timed waypoints or a path against an STL formula.

By default the trace is held at its final sample to the formula's horizon (the robot stays where it
ends: docs/stl.md, "Holding the final state"); `--finite-trace` gives the plain finite-trace value,
rtamt's, for comparisons. Regions are resolved through a built-in scenario (`--scenario`) or a scenario
file of the user's (`--scenario-file`). Exit status: 0 satisfied (rho >= 0), 1 violated, 2 bad input
(formula, file, scenario).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from app.core.config import Settings
from app.scenarios import Scenario, ScenarioError, ScenarioInvalid, ScenarioLimits, load_scenario, read_document_file
from app.stl import (
    DEFAULT_MAX_STEP,
    Formula,
    Signal,
    StlError,
    StlSyntaxError,
    explain,
    horizon,
    parse,
    relax_untimed,
)
from app.verification.signals import path_point_samples
from app.verification.verdicts import judged_signal

__all__ = ["register"]

_UNIFORM = 1e-6
_DEFAULT_RESAMPLE_PERIOD = 0.1


class BadInput(Exception):
    """Input the command cannot use; the message says what and where."""


def _read_formula(value: str) -> str:
    if not value.startswith("@"):
        return value
    path = Path(value[1:])
    try:
        return path.read_text().strip()
    except OSError as exc:
        raise BadInput(f"cannot read the formula file {path}: {exc.strerror}") from exc


def _rows(path: Path) -> tuple[str | None, list[Any]]:
    """The file's points and the key they were found under (None for a bare list)."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise BadInput(f"cannot read the trajectory file {path}: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise BadInput(f"{path} is not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from exc
    if isinstance(data, dict):
        for key in ("trajectory", "timed_waypoints", "waypoints", "path"):
            if key in data:
                data = data[key]
                break
        else:
            key = None
    else:
        key = None
    if not isinstance(data, list) or not data:
        raise BadInput(f"{path} must hold a non-empty list of points")
    return key, data


def _point(row: Any, index: int) -> tuple[float, float, float | None]:
    """One row as (x, y, t or None): [x, y, t], [[x, y], t], [x, y] or {"x":, "y":, "t":}."""
    try:
        if isinstance(row, dict):
            t = row.get("t")
            return float(row["x"]), float(row["y"]), None if t is None else float(t)
        if len(row) == 2 and isinstance(row[0], list):
            (x, y), t = row
            return float(x), float(y), float(t)
        if len(row) == 3:
            return float(row[0]), float(row[1]), float(row[2])
        if len(row) == 2:
            return float(row[0]), float(row[1]), None
    except (TypeError, ValueError, KeyError):
        pass
    raise BadInput(f"point {index} ({json.dumps(row)[:60]}) is not [x, y, t], [[x, y], t], [x, y] or {{x, y, t}}")


def _signal(path: Path, untimed: bool, period: float | None, max_step: float) -> tuple[Signal, list[float] | None]:
    """The trace, and the signal time of each of its points when they are a model's waypoints (a path, or
    timed waypoints) rather than a dense trajectory: an explanation then names waypoints, the first
    point being the start. Timed points are waypoints when the file says so (`timed_waypoints`,
    `waypoints`, `path`) or their time steps are uneven (a simulated trajectory has one step)."""
    key, data = _rows(path)
    points = [_point(row, index) for index, row in enumerate(data)]
    timed = [p[2] is not None for p in points]
    if any(timed) and not all(timed):
        raise BadInput(f"{path}: some points have a time and some do not (first untimed: point {timed.index(False)})")
    if not any(timed):
        if not untimed:
            raise BadInput(f"{path} is a path without times: pass --untimed to check it in index time")
        xy = [(x, y) for x, y, _ in points]
        signal = Signal.from_path(xy, max_step=max_step)
        return signal, path_point_samples(signal, xy)
    rows = [(t, x, y) for x, y, t in points if t is not None]  # every point is timed here (checked above)
    times = np.array([t for t, _, _ in rows])
    steps = np.diff(times)
    uniform = bool(len(steps) > 0 and np.all(np.abs(steps - steps[0]) <= _UNIFORM * max(steps[0], 1e-12)))
    if period is None:
        period = float(steps[0]) if uniform and steps[0] > 0 else _DEFAULT_RESAMPLE_PERIOD
    signal = Signal.from_timed_waypoints(rows, period=period, max_step=max_step)
    waypoints = key in ("timed_waypoints", "waypoints", "path") or (key is None and not uniform)
    return signal, [0.0] + [float(t) for t in times[1:]] if waypoints else None  # the trace starts at t = 0


def _json_number(value: float) -> float | str:
    # the project-wide JSON convention for infinite robustness (see app/domain.py)
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return value


def verify(
    stl: Annotated[str, typer.Option("--stl", help="The formula, or @FILE to read it from a file.")],
    trajectory: Annotated[
        Path, typer.Option("--trajectory", help="JSON: [[x, y, t], ...], [[[x, y], t], ...] or, with --untimed, [[x, y], ...].")
    ],
    scenario: Annotated[
        Optional[str],
        typer.Option("--scenario", help="Resolve in(Name) through this built-in scenario and add its standing rules."),
    ] = None,
    scenario_file: Annotated[
        Optional[Path],
        typer.Option(
            "--scenario-file", metavar="FILE",
            help="The same with a scenario file of your own (YAML, or JSON ending in .json), checked as `t3 scenarios "
            "validate` checks it.",
        ),
    ] = None,
    period: Annotated[
        Optional[float], typer.Option("--period", min=1e-6, help="Resampling period in seconds (default: the file's own step, else 0.1).")
    ] = None,
    untimed: Annotated[
        bool, typer.Option("--untimed", help="Check the sound untimed relaxation on the path in index time (logical verification).")
    ] = False,
    rules: Annotated[
        bool, typer.Option("--rules/--no-rules", help="With --scenario or --scenario-file: conjoin its standing rules.")
    ] = True,
    max_step: Annotated[
        Optional[float], typer.Option("--max-step", min=1e-6, help="Densify so samples are at most this many metres apart.")
    ] = None,
    finite_trace: Annotated[
        bool,
        typer.Option(
            "--finite-trace",
            help="Judge the trace as it is, without holding its final state (rtamt's finite-trace value).",
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of text.")] = False,
) -> None:
    """Verify a trajectory against an STL formula: prints rho and why it fails (exit 0 ok, 1 violated, 2 bad input).

    The final state is held to the formula's horizon unless --finite-trace is given."""
    loaded: Scenario | None = None
    try:
        text = _read_formula(stl)
        step = max_step if max_step is not None else DEFAULT_MAX_STEP
        loaded = _scenario(scenario, scenario_file)
        if loaded is not None:
            formula = loaded.spec(text) if rules else loaded.parse(text)
            feature = getattr(loaded, "min_feature_size", None)
            if max_step is None and feature:
                step = min(step, feature / 2)
        else:
            formula = parse(text)
        checked = relax_untimed(formula) if untimed else formula
        trace, waypoint_times = _signal(trajectory, untimed, period, step)
        signal = trace if finite_trace else judged_signal(checked, trace)
        report = explain(checked, signal, waypoint_times=waypoint_times)
    except StlSyntaxError as exc:
        if loaded is None and "no region table was given" in exc.message:
            typer.echo("error: in(Name) names a scenario's region: pass --scenario NAME (see `t3 scenarios`) or "
                       "--scenario-file FILE", err=True)
        else:
            typer.echo(f"error: bad formula: {exc}", err=True)
        raise typer.Exit(2) from exc
    except (StlError, BadInput) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    if as_json:
        payload = {
            "rho": _json_number(report.rho),
            "satisfied": report.satisfied,
            "explanation": report.text,
            "clauses": [
                {
                    "clause": clause.text,
                    "time": clause.time,
                    "x": clause.x,
                    "y": clause.y,
                    "margin": _json_number(clause.margin),
                    "reason": clause.reason,
                }
                for clause in report.clauses
            ],
            "samples": len(signal),
            "period": signal.period,
            "base_period": signal.base_period,
            "index_time": signal.index_time,
            "checked": "relaxed untimed" if untimed else "timed",
            "horizon": horizon(checked, next_step=signal.base_period),
            "trace_end": float(trace.t[-1]),
            "held": signal.held,
            "held_until": float(signal.t[-1]) if signal.held else None,
        }
        typer.echo(json.dumps(payload))
    else:
        unit = " (index time)" if signal.index_time else " s"
        typer.echo(f"rho = {report.rho:.6g} ({'satisfied' if report.satisfied else 'violated'}); "
                   f"{len(signal)} samples, period {signal.period:g}{unit}")
        typer.echo(_holding_line(checked, trace, signal))
        if not report.satisfied:
            typer.echo(report.text)
    raise typer.Exit(0 if report.satisfied else 1)


def _holding_line(formula: Formula, trace: Signal, judged: Signal) -> str:
    reach = f"horizon {horizon(formula, next_step=trace.base_period):g} s"
    if not judged.held:
        return f"finite trace: judged as it ends at t = {trace.t[-1]:g} s, not held ({reach})"
    return (f"final state held from t = {trace.t[-1]:g} s to t = {judged.t[-1]:g} s ({reach}); "
            "--finite-trace for the value without holding")


def _scenario(name: str | None, file: Path | None) -> Scenario | None:
    """The built-in scenario `name`, or the scenario `file` holds, checked as `t3 scenarios validate` checks a
    file (a file may take a built-in's name here, as with `t3 plan`: nothing else in this process means it)."""
    if name is not None and file is not None:
        raise BadInput("give --scenario NAME or --scenario-file FILE, not both")
    try:
        if file is not None:
            return read_document_file(file, limits=ScenarioLimits.from_settings(Settings()))
        return None if name is None else load_scenario(name)
    except ScenarioInvalid as invalid:
        raise BadInput(f"{file}: {invalid}") from invalid
    except ScenarioError as exc:
        raise BadInput(str(exc)) from exc


def register(cli: typer.Typer) -> None:
    cli.command("verify")(verify)
