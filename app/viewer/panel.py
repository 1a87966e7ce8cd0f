"""The side panel's words: picker labels and the plan/attempt details as markdown."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from datetime import datetime

from app.scenarios import Scenario
from app.viewer.scene import end_text, grid_steps, span_of
from app.viewer.replay import PATH_RAMP, Track, Violation
from app.viewer.source import AttemptRecord, PlanRecord, PlanSummary

_STAGE_OUTPUT = {
    "translation": "STL translation", "task": "task planner waypoints", "time": "time planner timed waypoints",
    "controller": "controller (motional verification)", "trajectory": "simulated trajectory",
}
_MARK = {"pass": "PASS", "fail": "FAIL", "error": "ERROR"}
LOADING_MARKDOWN = "### Loading the plan…"


def rho_text(rho: float | str | None) -> str:
    if rho is None:
        return "n/a"
    value = float(rho)
    if math.isinf(value):
        return "+inf" if value > 0 else "-inf"
    return f"{value:.3g}"


def plan_label(plan: PlanSummary | PlanRecord) -> str:
    return f"{plan.created_at:%m-%d %H:%M:%S} · {plan.scenario} · {plan.status} · {plan.id[:8]}"


_GAVE_UP = {"gave_up": "GAVE UP", "unsatisfiable": "UNSATISFIABLE"}


def verdict_tag(attempt: AttemptRecord) -> str:
    """PASS, FAIL, ERROR, or what a solver's answer without a plan was: GAVE UP (its budget spent, the
    spec perhaps unsatisfiable) or UNSATISFIABLE (proved). A solver that ends its stage is no error."""
    stats = attempt.data.get("solver_stats") or {}
    if attempt.verdict == "error" and attempt.data.get("backend") == "solver":
        status = stats.get("status")
        if status in _GAVE_UP:
            return _GAVE_UP[status]
        for status, tag in _GAVE_UP.items():  # attempts stored before the stats named the status
            if (attempt.explanation or "").startswith(f"solver: {status.replace('_', ' ')}"):
                return tag
    return _MARK.get(attempt.verdict, attempt.verdict)


def attempt_label(attempt: AttemptRecord) -> str:
    return f"#{attempt.seq} {attempt.stage} · {verdict_tag(attempt)} · rho {rho_text(attempt.rho)}"


_MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]<>()#+\-.!|~])")


def _plain(text: str) -> str:
    """Text shown as is: every markdown character escaped (LLM output must not become markup)."""
    return _MARKDOWN_SPECIAL.sub(r"\\\1", text)


def _code(text: str) -> str:
    """Inline code (it wraps in the narrow panel, unlike a fenced block); backticks cannot close it."""
    return "`` " + text.replace("`", "'") + " ``"


def _markdown(lines: list[str]) -> str:
    """Blocks apart by blank lines; consecutive list items stay one (tight) list."""
    out = ""
    for previous, line in zip([None, *lines], lines):
        if previous is not None:
            out += "\n" if previous.startswith("- ") and line.startswith("- ") else "\n\n"
        out += line
    return out


def _lines(text: str) -> list[str]:
    return [f"- {_plain(line.strip())}" for line in text.splitlines() if line.strip()]


def _duration(start: datetime | None, end: datetime | None) -> str:
    if start is None or end is None:
        return "n/a"
    return f"{(end - start).total_seconds():.1f} s"


def details_markdown(
    plan: PlanRecord, attempt: AttemptRecord | None, track: Track | None, violations: Sequence[Violation],
    scenario: Scenario,
) -> str:
    lines = [
        f"### Plan `{plan.id[:8]}`: {plan.status}",
        f"**Scenario:** {scenario.title} (`{scenario.name}`)",
    ]
    if plan.instruction:
        lines += [f"**Instruction:** {_plain(plan.instruction)}"]
    lines += [f"**STL:** {_code(plan.spec_stl) if plan.spec_stl else '(not translated yet)'}"]
    lines += [
        f"- status: **{plan.status}**" + (f" at stage {plan.stage}" if plan.stage and plan.status == "running" else ""),
        f"- rho: {rho_text(plan.rho)}",
        f"- attempts: {plan.attempts_count}, LLM calls: {plan.llm_calls}",
        f"- tokens: {plan.prompt_tokens} prompt + {plan.completion_tokens} completion",
        f"- created {plan.created_at:%Y-%m-%d %H:%M:%S} UTC; run time {_duration(plan.started_at, plan.finished_at)}",
    ]
    explanation = attempt.explanation if attempt is not None else None
    # a failed plan's reason quotes its best attempt's explanation: say it once
    repeated = bool(plan.reason and explanation and explanation.strip() in plan.reason)
    if plan.reason:
        lines += [f"- reason: {_plain(plan.reason)}"]
    if attempt is None:
        if track is not None:
            lines += ["---", "### Final trajectory (from the outcome)"]
        return _markdown(lines)
    data = attempt.data
    lines += [
        "---",
        f"### Attempt #{attempt.seq}: {_STAGE_OUTPUT.get(attempt.stage, attempt.stage)}",
        f"**{verdict_tag(attempt)}**, rho {rho_text(attempt.rho)}",
        f"- backend: {_plain(str(data.get('backend', 'n/a')))}"
        + (f", model {_plain(str(data['model']))}" if data.get("model") else ""),
        f"- latency {float(data.get('latency_s') or 0):.2f} s, tokens {data.get('prompt_tokens', 0)} + "
        f"{data.get('completion_tokens', 0)}, LLM calls {len(data.get('calls') or [])}",
    ]
    if track is not None:
        lines.append(f"- {len(track.xy)} points, {track.length:.2f} m, {track.duration:.2f} s; {end_text(track)}")
    elif verdict_tag(attempt) in _GAVE_UP.values():
        lines.append("- no path to draw: the solver proposed none (the robot is shown at its start)")
    elif attempt.stage == "translation" and isinstance(attempt.parsed, str):
        lines += [f"**Translated STL:** {_code(attempt.parsed)}"]
    for violation in violations:
        place = f"({violation.x:.2f}, {violation.y:.2f})"
        lines.append(f"- violation (red marker): **{_plain(violation.label)}** at {place}")
    if explanation and repeated:
        lines += ["**Verifier:** as the reason above"]
    elif explanation:
        lines += ["**Verifier:**", *_lines(explanation)]
    return _markdown(lines)


def cannot_draw_markdown(plan: PlanRecord, problem: Exception) -> str:
    return f"### Plan `{plan.id[:8]}`: {plan.status}\n\n**Cannot draw this plan:** {_plain(str(problem))}"


def not_found_markdown(plan_id: str) -> str:
    return (f"### Plan not found\n\nThere is no plan {_code(plan_id)} in this database. "
            "Choose one in the Plan picker above.")


def refused_markdown(title: str, message: str) -> str:
    return f"### {title}\n\n{message}"


def no_plans_markdown() -> str:
    return "### No plans yet\n\nSubmit one (`POST /plans` or `t3 plan`); it appears here as it runs."


def legend_html(track: Track | None, scenario: Scenario | None = None) -> str:
    """The key to the map: the path's progress colours (start to end, with the track's length) and the
    grid's squares and the scale bar, in this map's sizes."""
    stops = ", ".join(f"rgb({r:.0f},{g:.0f},{b:.0f})" for r, g, b in PATH_RAMP)
    end = f"end ({track.length:.1f} m)" if track is not None else "end"
    lines = [
        '<div style="font-size:0.8em;line-height:1.5">',
        "<div>Path colour = progress along the path (green disc: start, red disc: end)</div>",
        '<div style="display:flex;align-items:center;gap:0.4em"><span>start</span>'
        f'<span style="flex:1;height:0.7em;border-radius:2px;background:linear-gradient(90deg, {stops})"></span>'
        f"<span>{end}</span></div>",
    ]
    if scenario is not None:
        cell, section = grid_steps(span_of(scenario))
        lines.append(f"<div>Grid: {cell:g} m squares, bold lines every {section:g} m; the bar under the map is "
                     f"{section:g} m long</div>")
    lines.append("</div>")
    return "".join(lines)
