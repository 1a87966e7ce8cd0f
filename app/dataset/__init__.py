"""Training data without a teacher: the cascade's own task and time prompts for specs drawn over any
scenario, answered from the solver's verified plans, every answer passed through the stage's verifier.

    summary = build_dataset(ScenarioSource(name="chip"), 100, Path("out"), seed=0)
    summary.by_stage, summary.left_out     # what this run added, and what it left out and why

`t3 dataset build` is in `cli`; the spec families in `_specgen`, the examples and their reasoning in
`_examples`.
"""

from app.dataset._build import (
    DEFAULT_EFFORT,
    BuildSummary,
    DatasetError,
    ScenarioSource,
    build_dataset,
    dataset_statistics,
    scenario_hash,
    held_out_families,
)
from app.dataset._examples import build_examples, plan_context
from app.dataset._specgen import FAMILIES, SpecDraft, SpecGenerator

__all__ = [
    "DEFAULT_EFFORT",
    "FAMILIES",
    "BuildSummary",
    "DatasetError",
    "ScenarioSource",
    "SpecDraft",
    "SpecGenerator",
    "build_dataset",
    "build_examples",
    "dataset_statistics",
    "plan_context",
    "scenario_hash",
    "held_out_families",
]
