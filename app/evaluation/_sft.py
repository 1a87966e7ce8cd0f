"""`t3 export-sft`: verified LLM answers as a LLaMA-Factory supervised fine-tuning dataset.

The teacher data for distilling a small model (the T3 paper distils into Qwen3-4B): every LLM attempt
that passed its verifier (logical, temporal or motional verification, or a translation that parses),
by default only from plans that succeeded. Each example is the prompt exactly as the model received it
(system message, user message, any earlier turns as history: a retry's conversation), and the answer
as the model wrote it (its reasoning first: a `reasoning` field or prose before the JSON), with the
endpoint's separate reasoning in front as `<think>...</think>` (the Qwen3 convention) when it sent some.

Formats (https://github.com/hiyouga/LLaMA-Factory/blob/main/data/README.md):
- alpaca: `{"instruction", "input", "output", "system", "history": [[user, assistant], ...]}`
- sharegpt: `{"conversations": [{"from": "human"|"gpt", "value"}...], "system"}`
Both are JSON lines; `dataset_info.json` describes them with their column mapping. Each example also
carries a `t3` object (plan, attempt, stage, model, scenario) that LLaMA-Factory ignores.

Examples are deduplicated on (system, history, prompt, answer). Every text passes through
`app.llm.redact` with the configured API keys as a second line of defence (the database never holds
keys; this makes sure an echoed one cannot reach a training set).
"""

import hashlib
import json
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeGuard, get_args

from sqlalchemy import select

from app.domain import Attempt
from app.llm import redact
from app.storage import Database, Plan, PlanAttempt

SFT_STAGES = ("translation", "task", "time", "controller")
Format = Literal["alpaca", "sharegpt", "both"]
ALPACA_FILE = "t3_sft_alpaca.jsonl"
SHAREGPT_FILE = "t3_sft_sharegpt.jsonl"


class SftError(ValueError):
    """An export that cannot be made as asked."""


class NothingToExport(SftError):
    """No attempt in the database is an example under the selection; nothing was written."""


@dataclass(frozen=True)
class SftFilter:
    scenarios: Sequence[str] = ()
    stages: Sequence[str] = ()
    models: Sequence[str] = ()
    succeeded_plans_only: bool = True
    with_reasoning: bool = True

    def __post_init__(self) -> None:
        unknown = [stage for stage in self.stages if stage not in SFT_STAGES]
        if unknown:
            raise SftError(f"unknown stage {unknown[0]!r}; the LLM stages are {', '.join(SFT_STAGES)}")


@dataclass(frozen=True)
class SftExample:
    system: str | None
    history: list[tuple[str, str]]
    prompt: str
    answer: str
    meta: dict[str, str | int]

    def key(self) -> str:
        body = json.dumps([self.system, self.history, self.prompt, self.answer], ensure_ascii=False)
        return hashlib.sha256(body.encode()).hexdigest()

    def alpaca(self) -> dict:
        return {
            "instruction": self.prompt, "input": "", "output": self.answer, "system": self.system or "",
            "history": [list(turn) for turn in self.history], "t3": self.meta,
        }

    def sharegpt(self) -> dict:
        turns = []
        for user, assistant in self.history:
            turns += [{"from": "human", "value": user}, {"from": "gpt", "value": assistant}]
        turns += [{"from": "human", "value": self.prompt}, {"from": "gpt", "value": self.answer}]
        return {"conversations": turns, "system": self.system or "", "t3": self.meta}


@dataclass
class SftExport:
    folder: Path
    files: list[Path]
    examples: int
    duplicates: int
    by_stage: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)  # why candidate attempts were left out


def _thinking(reasoning: str | None, answer: str) -> str:
    """The attempt's reasoning not already written in the answer itself: an answer whose JSON carries a
    `reasoning` field, or that reasons in prose before its JSON, keeps that reasoning where it is."""
    parts = [part.strip() for part in (reasoning or "").split("\n\n") if part.strip()]
    return "\n\n".join(part for part in parts if part not in answer and json.dumps(part)[1:-1] not in answer)


def example_from_attempt(
    attempt: Attempt, *, plan_id: str, scenario: str, seq: int, secrets: Sequence[str | None] = (),
    with_reasoning: bool = True,
) -> tuple[SftExample | None, str | None]:
    """The example of one passing LLM attempt, or None and why it cannot be one."""
    if attempt.verdict != "pass":
        return None, "not passed"
    if attempt.backend != "llm":
        return None, "not an LLM answer"
    if not attempt.messages or not (attempt.raw_reply or "").strip():
        return None, "no prompt or answer stored"
    messages = [dict(m) for m in attempt.messages]
    system = None
    if messages[0].get("role") == "system":
        system = messages.pop(0).get("content", "")
    if not messages or messages[-1].get("role") != "user":
        return None, "the prompt does not end with a user message"
    history: list[tuple[str, str]] = []
    earlier = messages[:-1]
    if len(earlier) % 2 or any(
        earlier[i].get("role") != "user" or earlier[i + 1].get("role") != "assistant" for i in range(0, len(earlier), 2)
    ):
        return None, "the earlier turns do not alternate user / assistant"
    clean = lambda text: redact(text or "", secrets)
    for i in range(0, len(earlier), 2):
        history.append((clean(earlier[i].get("content")), clean(earlier[i + 1].get("content"))))
    answer = (attempt.raw_reply or "").strip()
    thinking = _thinking(attempt.reasoning, answer) if with_reasoning else ""
    if thinking:
        answer = f"<think>\n{thinking}\n</think>\n\n{answer}"
    meta: dict[str, str | int] = {"plan_id": plan_id, "attempt_seq": seq, "stage": attempt.stage, "model": attempt.model or "",
            "scenario": scenario}
    return SftExample(clean(system) if system is not None else None, history, clean(messages[-1].get("content")),
                      clean(answer), meta), None


def iter_examples(db: Database, selection: SftFilter, secrets: Sequence[str | None] = ()) -> Iterator[
    tuple[SftExample | None, str | None]
]:
    """Candidate examples in plan and attempt order (an example, or None and why it was skipped)."""
    query = (
        select(PlanAttempt.plan_id, PlanAttempt.seq, PlanAttempt.data, Plan.scenario)
        .join(Plan, Plan.id == PlanAttempt.plan_id)
        .where(PlanAttempt.verdict == "pass", PlanAttempt.stage.in_(selection.stages or SFT_STAGES))
        .order_by(Plan.created_at, Plan.id, PlanAttempt.seq)
    )
    if selection.succeeded_plans_only:
        query = query.where(Plan.status == "succeeded")
    if selection.scenarios:
        query = query.where(Plan.scenario.in_(selection.scenarios))
    with db.read() as session:
        for plan_id, seq, data, scenario in session.execute(query.execution_options(yield_per=500)):
            attempt = Attempt.model_validate(data)
            if selection.models and attempt.model not in selection.models:
                yield None, "another model"
                continue
            yield example_from_attempt(
                attempt, plan_id=plan_id, scenario=scenario, seq=seq, secrets=secrets,
                with_reasoning=selection.with_reasoning,
            )


def dataset_info(name: str, formats: Iterable[str]) -> dict:
    """The `dataset_info.json` entries for the files written (names `<name>_alpaca`, `<name>_sharegpt`)."""
    info = {}
    if "alpaca" in formats:
        info[f"{name}_alpaca"] = {
            "file_name": ALPACA_FILE,
            "formatting": "alpaca",
            "columns": {"prompt": "instruction", "query": "input", "response": "output", "system": "system",
                        "history": "history"},
        }
    if "sharegpt" in formats:
        info[f"{name}_sharegpt"] = {
            "file_name": SHAREGPT_FILE,
            "formatting": "sharegpt",
            "columns": {"messages": "conversations", "system": "system"},
            "tags": {"role_tag": "from", "content_tag": "value", "user_tag": "human", "assistant_tag": "gpt"},
        }
    return info


def sft_format(value: str) -> Format:
    """`value` as a dataset format; an `SftError` unless it names one."""
    if not _is_format(value):
        raise SftError(f"unknown format {value!r}; choose alpaca, sharegpt or both")
    return value


def _is_format(value: str) -> TypeGuard[Format]:
    return value in get_args(Format)


def export_sft(
    db: Database, folder: Path, selection: SftFilter, *, fmt: Format = "both", name: str = "t3_sft",
    secrets: Sequence[str | None] = (),
) -> SftExport:
    """Write the dataset files and `dataset_info.json` (merged into an existing one) into `folder`."""
    fmt = sft_format(fmt)
    formats = ("alpaca", "sharegpt") if fmt == "both" else (fmt,)
    folder.mkdir(parents=True, exist_ok=True)
    info_path = folder / "dataset_info.json"
    try:
        info = json.loads(info_path.read_text(encoding="utf-8")) if info_path.exists() else {}
    except json.JSONDecodeError as exc:
        raise SftError(f"{info_path}: not valid JSON ({exc.msg}); move it away or fix it") from None
    paths = {"alpaca": folder / ALPACA_FILE, "sharegpt": folder / SHAREGPT_FILE}
    export = SftExport(folder=folder, files=[paths[f] for f in formats], examples=0, duplicates=0)
    seen: set[str] = set()
    partial = {f: paths[f].with_suffix(".jsonl.partial") for f in formats}
    handles = {f: partial[f].open("w", encoding="utf-8") for f in formats}
    try:
        for example, skipped in iter_examples(db, selection, secrets):
            if example is None:
                export.skipped[skipped] += 1
                continue
            key = example.key()
            if key in seen:
                export.duplicates += 1
                continue
            seen.add(key)
            export.examples += 1
            export.by_stage[example.meta["stage"]] += 1
            for f in formats:
                record = example.alpaca() if f == "alpaca" else example.sharegpt()
                handles[f].write(json.dumps(record, ensure_ascii=False) + "\n")
    except BaseException:
        for f in formats:
            handles[f].close()
            partial[f].unlink(missing_ok=True)
        raise
    for handle in handles.values():
        handle.close()
    if export.examples == 0:  # empty files would look like a dataset: write nothing and say why
        for f in formats:
            partial[f].unlink(missing_ok=True)
        raise NothingToExport(nothing_to_export_reason(selection, export.skipped, export.duplicates))
    for f in formats:
        partial[f].replace(paths[f])  # complete files only: an interrupted export leaves the old ones
    info.update(dataset_info(name, formats))
    info_path.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    export.files.append(info_path)
    return export


def nothing_to_export_reason(selection: SftFilter, skipped: Counter, duplicates: int) -> str:
    """Why an export found no example, and what would give one."""
    plans = "succeeded plans" if selection.succeeded_plans_only else "plans"
    narrowed = [f"{name} {', '.join(values)}" for name, values in (
        ("scenario", selection.scenarios), ("stage", selection.stages), ("model", selection.models)) if values]
    where = f" ({'; '.join(narrowed)})" if narrowed else ""
    if not skipped and not duplicates:
        more = "; --all-plans also takes plans that did not succeed" if selection.succeeded_plans_only else ""
        return f"nothing to export: no verified attempt of an LLM stage in the database's {plans}{where}{more}"
    left_out = ", ".join(f"{why}: {count}" for why, count in sorted(skipped.items()))
    solver = (" (plans run on the solver backend have no LLM answers; run plans with backend 'llm' or "
              "'translate+solver' for a dataset)") if skipped.get("not an LLM answer") else ""
    return f"nothing to export: every verified attempt in the database's {plans}{where} was left out ({left_out}){solver}"
