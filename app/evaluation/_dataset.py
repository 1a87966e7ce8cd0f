"""Evaluation datasets: JSON lines of instructions, ours (`scenarios/instructions/*.jsonl`) or the T3 authors'.

Accepted fields per row:
- `id` (required, unique), `instruction` (natural language), and the timed STL as `stl` (ours) or
  `STL` (the authors'); at least one of instruction and STL. The authors' `TASK_STL` (their
  bound-dropped copy) is ignored: the cascade derives the untimed formula itself.
- `difficulty`: simple | intermediate | advanced. When a row has none (the authors' dev set), it is
  derived from its STL by `derived_difficulty` and the report says so.
- `family` (optional): the kind of spec (as `t3 dataset build` names its generator's families); the
  report breaks the success rate down by it.

A dataset outside the project being worked in (the authors' dev set, say) must not be copied into it, so its
reports leave the rows' text out by default (`Dataset.in_repository`, `EvalReport.redacted`).
"""

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from app.core.paths import SCENARIOS_DIR


DIFFICULTIES = ("simple", "intermediate", "advanced")
DifficultySource = Literal["given", "derived"]

_TEMPORAL_OPERATOR = re.compile(r"\b(eventually|always|until)\b")

DIFFICULTY_HEURISTIC = (
    "rows without a difficulty are graded by the number of temporal operators "
    "(eventually, always, until) in their STL: 1-2 simple, 3-4 intermediate, 5 or more advanced"
)


class DatasetError(ValueError):
    """A dataset file that cannot be evaluated; the message names the file and line."""


@dataclass(frozen=True)
class EvalRow:
    id: str
    instruction: str | None
    stl: str | None
    difficulty: str
    difficulty_source: DifficultySource
    family: str | None = None


@dataclass(frozen=True)
class Dataset:
    path: Path
    rows: list[EvalRow]
    sha256: str

    @property
    def in_repository(self) -> bool:
        """Whether its text may be quoted in a committed report: one of our built-in instruction sets, or a file
        inside the working folder (the project whose reports get committed)."""
        resolved = self.path.resolve()
        return resolved.is_relative_to(SCENARIOS_DIR.resolve()) or resolved.is_relative_to(Path.cwd().resolve())

    @property
    def difficulty_source(self) -> str:
        """"given", "derived" or "mixed": where the rows' difficulties came from."""
        sources = {row.difficulty_source for row in self.rows}
        return sources.pop() if len(sources) == 1 else "mixed"


def derived_difficulty(stl: str | None) -> str:
    """The heuristic grade of a row without one (see `DIFFICULTY_HEURISTIC`); "unknown" without STL."""
    if not stl:
        return "unknown"
    operators = len(_TEMPORAL_OPERATOR.findall(stl))
    if operators <= 2:
        return "simple"
    return "intermediate" if operators <= 4 else "advanced"


def load_dataset(path: Path) -> Dataset:
    """Read a JSON-lines dataset; `DatasetError` naming the file and line of the first bad row."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read the dataset ({exc.strerror or exc})") from None
    rows: list[EvalRow] = []
    seen: set[str] = set()
    for number, line in enumerate(raw.decode("utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}, line {number}"
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{where}: not valid JSON ({exc.msg}, column {exc.colno})") from None
        if not isinstance(record, dict):
            raise DatasetError(f"{where}: expected a JSON object, got {type(record).__name__}")
        row = _row(record, where)
        if row.id in seen:
            raise DatasetError(f"{where}: duplicate id {row.id!r}")
        seen.add(row.id)
        rows.append(row)
    if not rows:
        raise DatasetError(f"{path}: the dataset has no rows")
    return Dataset(path=path, rows=rows, sha256=hashlib.sha256(raw).hexdigest())


def _row(record: dict, where: str) -> EvalRow:
    row_id = record.get("id")
    if not isinstance(row_id, (str, int)) or str(row_id).strip() == "":
        raise DatasetError(f"{where}: field 'id' is missing or empty")
    stl = record.get("stl", record.get("STL"))
    instruction = record.get("instruction")
    family = record.get("family")
    for name, value in (("stl", stl), ("instruction", instruction), ("family", family)):
        if value is not None and (not isinstance(value, str) or not value.strip()):
            raise DatasetError(f"{where}: field '{name}' must be a non-empty string")
    if stl is None and instruction is None:
        raise DatasetError(f"{where}: the row has neither 'instruction' nor 'stl' / 'STL'")
    difficulty = record.get("difficulty")
    if difficulty is None:
        return EvalRow(str(row_id), instruction, stl, derived_difficulty(stl), "derived", family)
    if difficulty not in DIFFICULTIES:
        raise DatasetError(f"{where}: field 'difficulty' is {difficulty!r}; expected one of {', '.join(DIFFICULTIES)}")
    return EvalRow(str(row_id), instruction, stl, difficulty, "given", family)


def derived_difficulty_note(scenario: str) -> str:
    """`DIFFICULTY_HEURISTIC` with how often it agrees with the given grades: on our instruction set of
    `scenario` and on all our graded sets (the measure of how far derived grades can be trusted)."""
    from app.scenarios import ScenarioError, load_instructions, scenario_names

    graded = {}
    for name in scenario_names():
        try:
            graded[name] = load_instructions(name)
        except ScenarioError:  # a scenario without an instruction set grades nothing
            continue

    def agreement(rows) -> str:
        agree = sum(derived_difficulty(row.stl) == row.difficulty for row in rows)
        return f"{agree} of {len(rows)} rows ({100 * agree / len(rows):.0f} %)"

    every = [row for rows in graded.values() for row in rows]
    if not every:
        return DIFFICULTY_HEURISTIC
    own = f"on our graded {scenario} set for {agreement(graded[scenario])}, " if graded.get(scenario) else ""
    return (f"{DIFFICULTY_HEURISTIC}; this heuristic agrees with the given grade {own}and on all "
            f"{len(graded)} of our graded sets for only {agreement(every)}")

