"""What checking a user's scenario costs: `read_document` (the checks of POST /scenarios, `t3 scenarios
validate` and `t3 plan --scenario-file`) on a small invented map and on the largest document the default
caps admit, and compiling a stored version again (what a worker or the API does once per process).

The largest document: as many 128-vertex polygons (T3_MAX_POLYGON_VERTICES) as fit in T3_MAX_SCENARIO_BYTES
beside boxes up to T3_MAX_SCENARIO_REGIONS, with T3_MAX_SCENARIO_RULES standing rules over them.

    .venv/bin/python bench/scenario_bench.py [--repeat N] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.config import Settings
from app.scenarios import Scenario, ScenarioLimits, canonical_document, read_document
from tests.utils.user_maps import OFFICE

RESULTS = Path(__file__).resolve().parent / "results" / "scenario_bench.json"


def largest_document(limits: ScenarioLimits) -> bytes:
    """The most geometry the caps admit: polygons first, then boxes, then rules; under the byte cap."""
    side = 100.0
    def polygon(i: int) -> dict:
        cx, cy = 5 + (i % 8) * 11, 5 + (i // 8) * 11
        return {"name": f"P{i}", "kind": "obstacle", "colour": "gray", "polygon": [
            [round(cx + 4 * math.cos(2 * math.pi * k / limits.max_polygon_vertices), 3),
             round(cy + 4 * math.sin(2 * math.pi * k / limits.max_polygon_vertices), 3)]
            for k in range(limits.max_polygon_vertices)]}
    base = {
        "name": "largest", "title": "Largest admitted", "bounds": [0, side, 0, side],
        "robot": {"kind": "unicycle", "dt": 0.1, "v_max": 3.0, "w_max": 5.0, "start": {"x": 1, "y": 1, "theta": 0}},
        "regions": [], "rules": [],
    }
    while True:
        trial = {**base, "regions": [*base["regions"], polygon(len(base["regions"]))]}
        if len(yaml.safe_dump(trial).encode()) > limits.max_document_bytes * 0.7:
            break
        base = trial
    polygons = len(base["regions"])
    for i in range(limits.max_regions - polygons):
        x = 1 + (i % 30) * 3
        y = 92 + (i // 30) * 2.5
        base["regions"].append({"name": f"B{i}", "kind": "goal", "colour": "green", "box": [x, x + 1, y, y + 1]})
    names = [region["name"] for region in base["regions"]]
    for r in range(limits.max_rules):
        chosen = names[r % len(names):][:4]
        base["rules"].append({"name": f"rule{r}", "description": "avoid",
                              "stl": "always (not (" + " or ".join(f"in({n})" for n in chosen) + "))"})
    data = yaml.safe_dump(base).encode()
    while len(data) > limits.max_document_bytes:
        base["rules"].pop()
        data = yaml.safe_dump(base).encode()
    return data


def timed(function, repeat: int) -> float:
    samples = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        samples.append(time.perf_counter() - started)
    return statistics.median(samples) * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    limits = ScenarioLimits.from_settings(Settings())
    documents = {"office (7 regions, 4 polygons)": yaml.safe_dump(OFFICE).encode(), "largest admitted": largest_document(limits)}
    rows = []
    for label, data in documents.items():
        scenario = read_document(data, media="yaml", limits=limits)
        stored = canonical_document(scenario)
        polygons = sum(region.polygon is not None for region in scenario.regions)
        rows.append({
            "document": label, "bytes": len(data), "regions": len(scenario.regions), "polygons": polygons,
            "vertices": sum(len(region.polygon.vertices) for region in scenario.regions if region.polygon is not None),
            "rules": len(scenario.rules),
            "check_ms": timed(lambda: read_document(data, media="yaml", limits=limits), args.repeat),
            "compile_stored_ms": timed(lambda: Scenario.model_validate(stored).rule_formulas(), args.repeat),
        })
    print(f"{'document':32} {'bytes':>7} {'regions':>7} {'polygons':>8} {'vertices':>8} {'rules':>5} {'check ms':>9} {'compile ms':>10}")
    for row in rows:
        print(f"{row['document']:32} {row['bytes']:>7} {row['regions']:>7} {row['polygons']:>8} {row['vertices']:>8} "
              f"{row['rules']:>5} {row['check_ms']:>9.2f} {row['compile_stored_ms']:>10.2f}")
    result = {"rows": rows, "repeat": args.repeat, "python": platform.python_version(),
              "load_average_1m": os.getloadavg()[0], "cpus": os.cpu_count()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out} (1-minute load average {result['load_average_1m']:.1f} on {result['cpus']} CPUs)")


if __name__ == "__main__":
    main()
