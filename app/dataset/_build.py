"""`build_dataset`: draw specs, solve each, write the verified examples, then the exports and the card.

The folder holds the build's state: `build.json` (scenario and its hashes, seed, effort; `t3 eval DIR`
reads it to find the scenario again, by `scenario_content_hash` as `t3 scenarios validate` prints it),
`specs.jsonl` (one line per spec drawn: solved, or left out and why, with its time), and
`examples.jsonl` (every verified example with its metadata). A second run with the same seed and folder
reads them and only draws, solves and writes the specs not yet there; the exports (train and test by
spec family, LLaMA-Factory alpaca and sharegpt with `dataset_info.json`, OpenAI chat JSONL) and the
card are rewritten from `examples.jsonl` each run.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from app.dataset._examples import build_examples, inside_intervals, retry_examples
from app.dataset._specgen import FAMILIES, SpecGenerator
from app.evaluation._sft import ALPACA_FILE, SHAREGPT_FILE, SftExample, dataset_info
from app.scenarios import Scenario, canonical_document, content_hash, load_scenario, load_scenario_file
from app.solver import MAX_EFFORT, solve

OPENAI_FILE = "t3_openai_chat.jsonl"
STAGES = ("task", "time", "task-retry", "time-retry")  # a retry: a wrong first answer, its feedback, the fix
SPLITS = ("train", "test")
TEST_FAMILY_SHARE = 0.2
DEFAULT_EFFORT = 40_000
CALIBRATION_EFFORT = 20_000
MAX_REDRAWS = 20  # draws per spec index before a repeat of an earlier spec is given up on (small maps run out)
MAX_SPECS = 1_000_000
CHARS_PER_TOKEN = 3


class DatasetError(ValueError):
    """A build that cannot run as asked (the message names the problem)."""


@dataclass(frozen=True)
class ScenarioSource:
    """A built-in scenario by name, or a scenario file (what worker processes load again)."""

    name: str | None = None
    file: str | None = None

    def load(self) -> Scenario:
        return _load(self)


@lru_cache(maxsize=8)
def _load(source: ScenarioSource) -> Scenario:
    return load_scenario_file(source.file) if source.file else load_scenario(source.name or "")


def scenario_hash(scenario: Scenario) -> str:
    """sha256 of the scenario's validated content (any edit to its map, robot or rules changes it)."""
    return hashlib.sha256(scenario.model_dump_json().encode()).hexdigest()


def held_out_families(seed: int) -> list[str]:
    """The families held out for the test split: drawn from the whole catalogue by seed, so the split is
    the same however many specs a run adds."""
    count = max(1, round(len(FAMILIES) * TEST_FAMILY_SHARE))
    return sorted(random.Random(f"split:{seed}").sample(FAMILIES, count))


def calibrate(scenario: Scenario, effort: int, budget_s: float) -> dict[str, float]:
    """Seconds from the start until the solver's plan for `eventually in(R)` enters R, per target region
    (those it could not solve are left to the generator's distance estimate)."""
    start = scenario.robot.start
    reach: dict[str, float] = {}
    for region in SpecGenerator(scenario).targets:
        result = solve(scenario.spec(f"eventually in({region.name})"), scenario, budget_s, effort=effort)
        if not result.solved:
            continue
        path = [(float(start.x), float(start.y), 0.0), *((p.x, p.y, p.t) for p in result.timed_waypoints)]
        spans = inside_intervals(region.geometry, path)
        if spans:
            reach[region.name] = round(spans[0][0], 3)
    return reach


def solve_spec(
    source: ScenarioSource, seed: int, index: int, redraw: int, effort: int, budget_s: float,
    reach_s: dict[str, float], retries: bool = False,
) -> dict[str, Any]:
    """Spec `index`: solved and turned into examples, or left out and why (runs in a worker process)."""
    scenario = source.load()
    started, cpu = time.perf_counter(), time.process_time()
    draft = SpecGenerator(scenario, seed, reach_s).draft(index, redraw)
    spec = scenario.spec(draft.stl)
    result = solve(spec, scenario, budget_s, effort=effort, seed=index)
    line: dict[str, Any] = {
        "index": index, "redraw": redraw, "stl": draft.stl, "family": draft.family, "params": draft.params, "status": result.status,
        "solver_rho": result.rho, "effort_used": result.stats.get("effort_used"), "examples": [], "rejected": [],
    }
    if not result.solved:
        line["why"] = (result.reason or result.status).splitlines()[0][:300]
    else:
        examples, rejected = build_examples(scenario, draft, result.timed_waypoints)
        if retries and examples:
            task, time_example = examples[0], examples[1] if len(examples) > 1 else None
            more, refused = retry_examples(scenario, draft, task, time_example)
            examples, rejected = examples + more, rejected + refused
        line["rejected"] = [{"stage": r.stage, "why": r.why[:300]} for r in rejected]
        for example in examples:
            turns = list(example.messages)
            system = turns.pop(0)["content"] if turns[0]["role"] == "system" else None
            history = [[turns[i]["content"], turns[i + 1]["content"]] for i in range(0, len(turns) - 1, 2)]
            line["examples"].append({
                "stage": example.stage, "system": system, "history": history, "prompt": turns[-1]["content"],
                "answer": example.answer, "parsed": example.parsed, "rho": example.rho, "check": example.check,
                "mistake": example.mistake,
            })
    line["wall_s"] = round(time.perf_counter() - started, 4)
    line["cpu_s"] = round(time.process_time() - cpu, 4)
    return line


@dataclass
class BuildSummary:
    folder: Path
    specs_total: int
    specs_new: int
    examples_new: int
    by_stage: Counter = field(default_factory=Counter)
    left_out: Counter = field(default_factory=Counter)
    files: list[Path] = field(default_factory=list)


def _read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """The complete lines of `path` (an interrupted run may leave a torn last line: it is skipped)."""
    if not path.exists():
        return
    with path.open(encoding="utf-8") as handle:
        for text in handle:
            try:
                yield json.loads(text)
            except json.JSONDecodeError:
                continue


def _example_key(system: str | None, history: list[list[str]], prompt: str, answer: str) -> str:
    return SftExample(system, [(user, assistant) for user, assistant in history], prompt, answer, {}).key()


def _check_manifest(folder: Path, manifest: dict[str, Any]) -> dict[str, float] | None:
    """The stored build's calibration when `folder` holds one made with these settings (None when empty)."""
    path = folder / "build.json"
    if not path.exists():
        return None
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc.msg}); move the folder away or fix it") from None
    for key in ("scenario", "scenario_sha256", "seed", "effort", "retries"):
        if stored.get(key, False if key == "retries" else None) != manifest[key]:
            raise DatasetError(
                f"{folder} holds a build with {key} {stored.get(key)!r}, not {manifest[key]!r}: resume it with the "
                "same settings or choose another --out folder"
            )
    return stored.get("reach_s") or None


def build_dataset(
    source: ScenarioSource, specs: int, folder: Path, *, seed: int = 0, concurrency: int = 1,
    effort: int = DEFAULT_EFFORT, budget_s: float = 120.0, retries: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> BuildSummary:
    """Bring `folder` to `specs` specs for the scenario (adding only those missing) and rewrite the exports."""
    if not 1 <= specs <= MAX_SPECS:
        raise DatasetError(f"--specs must be between 1 and {MAX_SPECS:,}, not {specs}")
    if not 1 <= effort <= MAX_EFFORT:
        raise DatasetError(f"--effort must be between 1 and {MAX_EFFORT:,}, not {effort}")
    if not 1 <= concurrency <= 256:
        raise DatasetError(f"--concurrency must be between 1 and 256, not {concurrency}")
    scenario = source.load()
    folder.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {"scenario": scenario.name, "scenario_sha256": scenario_hash(scenario), "seed": seed, "effort": effort,
                "source": source.file or source.name, "retries": retries,
                "scenario_content_hash": content_hash(canonical_document(scenario))}
    reach_s = _check_manifest(folder, manifest) or calibrate(scenario, min(effort, CALIBRATION_EFFORT), budget_s)
    (folder / "build.json").write_text(json.dumps({**manifest, "reach_s": reach_s}, indent=2) + "\n", encoding="utf-8")
    generator = SpecGenerator(scenario, seed, reach_s)
    specs_path, examples_path = folder / "specs.jsonl", folder / "examples.jsonl"
    done = {line["index"]: line for line in _read_jsonl(specs_path)}
    seen_stl = {line["stl"] for line in done.values()}
    keys = {record["key"] for record in _read_jsonl(examples_path)}
    summary = BuildSummary(folder, specs_total=specs, specs_new=0, examples_new=0)

    todo: list[tuple[int, int]] = []  # (index, redraw)
    duplicates = []
    for index in range(specs):
        if index in done:
            continue
        for redraw in range(MAX_REDRAWS):
            draft = generator.draft(index, redraw)
            if draft.stl not in seen_stl:
                break
        if draft.stl in seen_stl:
            duplicates.append({"index": index, "redraw": redraw, "stl": draft.stl, "family": draft.family,
                               "params": draft.params, "status": "duplicate",
                               "why": f"every one of {MAX_REDRAWS} draws repeated an earlier spec"})
            continue
        seen_stl.add(draft.stl)
        todo.append((index, redraw))

    with specs_path.open("a", encoding="utf-8") as spec_log, examples_path.open("a", encoding="utf-8") as example_log:
        def record(line: dict[str, Any]) -> None:
            for example in line.pop("examples", []):
                key = _example_key(example["system"], example["history"], example["prompt"], example["answer"])
                if key in keys:
                    continue
                keys.add(key)
                meta = {
                    "scenario": scenario.name, "scenario_sha256": manifest["scenario_sha256"],
                    "spec_id": f"{scenario.name}-s{seed}-{line['index']:06d}", "spec_index": line["index"],
                    "stl": line["stl"], "spec": scenario.spec_text(line["stl"]), "family": line["family"],
                    "params": line["params"], "stage": example["stage"], "answer": example["parsed"],
                    "rho": example["rho"], "check": example["check"], "solver_rho": line["solver_rho"],
                    "solver_effort": effort, "solver_effort_used": line["effort_used"], "seed": seed,
                    **({"mistake": example["mistake"]} if example["mistake"] else {}),
                }
                example_log.write(json.dumps({
                    "key": key, "system": example["system"], "history": example["history"], "prompt": example["prompt"],
                    "answer": example["answer"], "t3": meta,
                }, ensure_ascii=False) + "\n")
                summary.examples_new += 1
                summary.by_stage[example["stage"]] += 1
            example_log.flush()
            spec_log.write(json.dumps(line, ensure_ascii=False) + "\n")
            spec_log.flush()
            summary.specs_new += 1
            if line["status"] != "solved":
                summary.left_out[f"spec {line['status']}"] += 1
            for rejected in line.get("rejected", []):
                summary.left_out[f"{rejected['stage']}: {rejected['why'].split(':')[0]}"] += 1
            if progress is not None:
                progress(summary.specs_new, len(todo) + len(duplicates))

        for line in duplicates:
            record(line)
        if concurrency == 1 or len(todo) <= 1:
            for index, redraw in todo:
                record(solve_spec(source, seed, index, redraw, effort, budget_s, reach_s, retries))
        else:
            pool = ProcessPoolExecutor(max_workers=min(concurrency, len(todo)))
            try:
                futures = [pool.submit(solve_spec, source, seed, index, redraw, effort, budget_s, reach_s, retries)
                           for index, redraw in todo]
                for future in as_completed(futures):
                    record(future.result())
            except BaseException:  # Ctrl-C: what finished is kept, what is queued is dropped (a resume redoes it)
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()

    summary.files = write_exports(folder, seed)
    summary.files.append(write_card(folder, manifest))
    return summary


def write_exports(folder: Path, seed: int) -> list[Path]:
    """train/ and test/ (split by family), each with alpaca, sharegpt and OpenAI chat files, and dataset_info.json."""
    held_out = set(held_out_families(seed))
    handles = {}
    files = []
    for split in SPLITS:
        (folder / split).mkdir(exist_ok=True)
        for name in (ALPACA_FILE, SHAREGPT_FILE, OPENAI_FILE):
            path = folder / split / name
            files.append(path)
            handles[(split, name)] = path.with_suffix(".jsonl.partial").open("w", encoding="utf-8")
    seen: set[str] = set()
    try:
        for record in _read_jsonl(folder / "examples.jsonl"):
            if record["key"] in seen:
                continue
            seen.add(record["key"])
            split = "test" if record["t3"]["family"] in held_out else "train"
            meta = {k: record["t3"][k] for k in ("scenario", "spec_id", "stage", "family")}
            history = [(user, assistant) for user, assistant in record.get("history", [])]
            example = SftExample(record["system"], history, record["prompt"], record["answer"], meta)
            handles[(split, ALPACA_FILE)].write(json.dumps(example.alpaca(), ensure_ascii=False) + "\n")
            handles[(split, SHAREGPT_FILE)].write(json.dumps(example.sharegpt(), ensure_ascii=False) + "\n")
            messages = [{"role": "system", "content": record["system"]}] if record["system"] else []
            for user, assistant in history:
                messages += [{"role": "user", "content": user}, {"role": "assistant", "content": assistant}]
            messages += [{"role": "user", "content": record["prompt"]}, {"role": "assistant", "content": record["answer"]}]
            handles[(split, OPENAI_FILE)].write(json.dumps({"messages": messages}, ensure_ascii=False) + "\n")
    finally:
        for handle in handles.values():
            handle.close()
    for path in files:
        path.with_suffix(".jsonl.partial").replace(path)
    info = {}
    for split in SPLITS:
        for key, entry in dataset_info(f"t3_dataset_{split}", ("alpaca", "sharegpt")).items():
            info[key] = {**entry, "file_name": f"{split}/{entry['file_name']}"}
    info_path = folder / "dataset_info.json"
    info_path.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return [*files, info_path]


def _quantiles(values: list[float]) -> tuple[float, float, float]:
    """(median, p95, max) of `values` (zeros when empty)."""
    if not values:
        return (0.0, 0.0, 0.0)
    ordered = sorted(values)
    at = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))]
    return (at(0.5), at(0.95), ordered[-1])


def dataset_statistics(folder: Path, seed: int) -> dict[str, Any]:
    """What the card reports, read from the folder's state files."""
    held_out = set(held_out_families(seed))
    examples = {record["key"]: record for record in _read_jsonl(folder / "examples.jsonl")}.values()
    specs = list(_read_jsonl(folder / "specs.jsonl"))
    by_stage: Counter = Counter()
    by_family: dict[str, Counter] = {}
    rho: dict[str, list[float]] = {}
    tokens: dict[str, dict[str, list[float]]] = {}
    for record in examples:
        meta = record["t3"]
        by_stage[meta["stage"]] += 1
        by_family.setdefault(meta["family"], Counter())[meta["stage"]] += 1
        rho.setdefault(meta["stage"], []).append(float(meta["rho"]))
        prompt_chars = len(record["prompt"]) + len(record["system"] or "") + sum(
            len(user) + len(assistant) for user, assistant in record.get("history", []))
        lengths = tokens.setdefault(meta["stage"], {"prompt": [], "answer": []})
        lengths["prompt"].append(prompt_chars / CHARS_PER_TOKEN)
        lengths["answer"].append(len(record["answer"]) / CHARS_PER_TOKEN)
    left_out: Counter = Counter()
    for line in specs:
        if line["status"] != "solved":
            left_out[f"spec {line['status']}"] += 1
        for rejected in line.get("rejected", []):
            left_out[f"{rejected['stage']}: {rejected['why'].split(':')[0]}"] += 1
    return {
        "specs": len(specs),
        "specs_solved": sum(line["status"] == "solved" for line in specs),
        "examples": sum(by_stage.values()),
        "by_stage": dict(by_stage),
        "by_family": {family: dict(counts) for family, counts in sorted(by_family.items())},
        "held_out_families": sorted(held_out),
        "left_out": dict(left_out),
        "rho": {stage: dict(zip(("median", "p95", "max"), _quantiles(values)), min=min(values))
                for stage, values in rho.items()},
        "tokens": {stage: {part: dict(zip(("median", "p95", "max"), _quantiles(values))) for part, values in parts.items()}
                   for stage, parts in tokens.items()},
        "wall_s": sum(float(line.get("wall_s", 0)) for line in specs),
        "cpu_s": sum(float(line.get("cpu_s", 0)) for line in specs),
    }


def write_card(folder: Path, manifest: dict[str, Any]) -> Path:
    """README.md: what the dataset holds and how it was made."""
    stats = dataset_statistics(folder, manifest["seed"])
    held_out = set(stats["held_out_families"])
    lines = [
        f"# T3 solver dataset: {manifest['scenario']}",
        "",
        "Examples of the T3 cascade's own first prompts (task planner, time planner) for STL specs drawn over "
        "this scenario's regions, answered from the LLM-free solver's verified plans. Every answer was parsed as "
        "the stage parses it and passed the stage's verifier (logical verification for task, temporal for "
        "time) before it was written; the rest are counted below and left out.",
        "",
        f"- Scenario: `{manifest['scenario']}` (content sha256 `{manifest['scenario_sha256'][:16]}...`, "
        f"from `{manifest['source']}`)",
        f"- Seed {manifest['seed']}, solver effort {manifest['effort']:,} per spec",
        f"- Specs drawn: {stats['specs']}, solved: {stats['specs_solved']}; examples: {stats['examples']} "
        f"({', '.join(f'{stage} {count}' for stage, count in sorted(stats['by_stage'].items()))})",
        f"- Split by spec family (no family in both): test = {', '.join(stats['held_out_families'])}; train = the rest",
        "- Files: `train/` and `test/`, each with LLaMA-Factory alpaca (`t3_sft_alpaca.jsonl`) and sharegpt "
        "(`t3_sft_sharegpt.jsonl`), described in `dataset_info.json`, and OpenAI chat (`t3_openai_chat.jsonl`); "
        "`examples.jsonl` holds every example with its metadata (spec, family, parameters, parsed answer, rho, "
        "solver effort), `specs.jsonl` every spec drawn and what became of it.",
        "",
        "## Examples per family and stage",
        "",
        f"| family | split | {' | '.join(STAGES)} |",
        f"|---|---|{'---:|' * len(STAGES)}",
    ]
    for family, counts in stats["by_family"].items():
        split = "test" if family in held_out else "train"
        lines.append(f"| {family} | {split} | {' | '.join(str(counts.get(stage, 0)) for stage in STAGES)} |")
    lines += ["", "## Left out", ""]
    lines += [f"- {why}: {count}" for why, count in sorted(stats["left_out"].items())] or ["- nothing"]
    lines += ["", "## Robustness (rho of the stage's verifier)", "", "| stage | min | median | p95 | max |", "|---|---:|---:|---:|---:|"]
    for stage, q in sorted(stats["rho"].items()):
        lines.append(f"| {stage} | {q['min']:.3f} | {q['median']:.3f} | {q['p95']:.3f} | {q['max']:.3f} |")
    lines += ["", f"## Lengths (estimated tokens, {CHARS_PER_TOKEN} characters per token)", "",
              "| stage | prompt median | prompt p95 | answer median | answer p95 |", "|---|---:|---:|---:|---:|"]
    for stage, parts in sorted(stats["tokens"].items()):
        lines.append(f"| {stage} | {parts['prompt']['median']:.0f} | {parts['prompt']['p95']:.0f} | "
                     f"{parts['answer']['median']:.0f} | {parts['answer']['p95']:.0f} |")
    lines.append("")
    path = folder / "README.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def default_concurrency() -> int:
    return max(1, (os.cpu_count() or 2) - 1)
