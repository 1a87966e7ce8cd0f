"""A folder `t3 dataset build` wrote, as an evaluation dataset: the specs of its test split (or its train split).

The folder's `build.json` names the scenario it was built on (`scenario`; `source`: a built-in's name or
the scenario file; `scenario_content_hash`, in folders built since it was recorded). A split's specs are
those of the examples in `<split>/t3_sft_alpaca.jsonl`, the file a model is trained on or held out
from; each spec's STL and family come from `examples.jsonl`. The rows are STL only (the cascade's task
prompt for an STL request is what the examples hold), graded by the STL heuristic, grouped by family.
"""

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.evaluation._dataset import Dataset, DatasetError, EvalRow, derived_difficulty
from app.evaluation._sft import ALPACA_FILE

BUILD_FILE = "build.json"
EXAMPLES_FILE = "examples.jsonl"
SPLITS = ("test", "train")


@dataclass(frozen=True)
class BuiltDataset:
    """The rows of one split and the scenario the folder was built on, as its `build.json` records it."""

    dataset: Dataset
    split: str
    scenario: str
    source: str  # a built-in scenario's name, or the scenario file's path as `t3 dataset build` was given it
    content_hash: str | None  # None in a folder built before the hash was recorded


def is_built_dataset(path: Path) -> bool:
    return path.is_dir() and (path / BUILD_FILE).is_file()


def load_built_dataset(folder: Path, split: str = "test") -> BuiltDataset:
    """The specs of `split`; `DatasetError` naming the file (and line) that is missing or wrong."""
    if split not in SPLITS:
        raise DatasetError(f"--split must be {' or '.join(SPLITS)}, not {split!r}")
    build = _build_manifest(folder / BUILD_FILE)
    split_file = folder / split / ALPACA_FILE
    in_split = {_meta(record, split_file, line)["spec_id"] for line, record in _records(split_file)}
    if not in_split:
        raise DatasetError(f"{split_file}: the {split} split holds no example; build more specs (--specs) so that "
                           "its families are drawn")
    specs: dict[str, dict[str, Any]] = {}
    for line, record in _records(folder / EXAMPLES_FILE):
        meta = _meta(record, folder / EXAMPLES_FILE, line)
        if meta["spec_id"] in in_split:
            specs.setdefault(meta["spec_id"], meta)
    missing = sorted(in_split - set(specs))
    if missing:
        raise DatasetError(f"{folder / EXAMPLES_FILE}: no example of spec {missing[0]!r}, which {split_file} holds; "
                           "run the same `t3 dataset build` again to rewrite the splits")
    ordered = sorted(specs.values(), key=lambda meta: (meta.get("spec_index", 0), meta["spec_id"]))
    rows = [EvalRow(meta["spec_id"], None, meta["stl"], derived_difficulty(meta["stl"]), "derived", meta["family"])
            for meta in ordered]
    digest = hashlib.sha256("".join(
        json.dumps([row.id, row.stl, row.family], ensure_ascii=False) + "\n" for row in rows
    ).encode()).hexdigest()
    return BuiltDataset(Dataset(folder, rows, digest), split, build["scenario"], build["source"],
                        build.get("scenario_content_hash"))


def _build_manifest(path: Path) -> dict[str, Any]:
    try:
        build = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read the build manifest ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    for key in ("scenario", "source"):
        if not isinstance(build.get(key) if isinstance(build, dict) else None, str):
            raise DatasetError(f"{path}: field {key!r} is missing; is this a folder `t3 dataset build` wrote?")
    return build


def _records(path: Path) -> Iterator[tuple[int, Any]]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read it ({exc.strerror or exc}); run `t3 dataset build` to write it") from None
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            try:
                yield number, json.loads(line)
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{path}, line {number}: not valid JSON ({exc.msg}, column {exc.colno})") from None


def _meta(record: Any, path: Path, line: int) -> dict[str, Any]:
    """An example's `t3` metadata, with the fields a row needs checked."""
    meta = record.get("t3") if isinstance(record, dict) else None
    if not isinstance(meta, dict) or not isinstance(meta.get("spec_id"), str):
        raise DatasetError(f"{path}, line {line}: the example has no `t3.spec_id`")
    if path.name == EXAMPLES_FILE:
        for key in ("stl", "family"):
            if not isinstance(meta.get(key), str) or not meta[key].strip():
                raise DatasetError(f"{path}, line {line}: field 't3.{key}' must be a non-empty string")
    return meta
