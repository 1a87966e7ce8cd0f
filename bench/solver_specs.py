"""Fresh solver specs with witnesses by construction: a tuning split and a held-out split per scenario.

Each row is composed from a template (reach, deadline, dwell, nested windows, any order, avoidance,
until, late and long windows, conditionals, patrols, charging, key chains) over the scenario's
regions. Its witness is built independently of the solver: a grid shortest path (Dijkstra on 0.1 m
cells, obstacles inflated by a clearance) between region points, smoothed by line of sight, driven
at a fixed speed below v_max, with dwells and waits as the template needs; the template's time
bounds are then read off that witness's timeline with some slack. Closed doors are obstacles until
their key is visited (keys fetched recursively), navigation goals until a 3.6 s charge. A row is
kept only when app.stl gives its witness rho >= 0 on the full spec (instruction and standing rules),
sampled as the instruction-set tests sample witnesses.

    .venv/bin/python bench/solver_specs.py            # writes bench/data/solver_{tuning,heldout}_<scenario>.jsonl
    .venv/bin/python bench/solver_specs.py --key-chains   # writes bench/data/solver_keychains_chip.jsonl

The seeds are fixed (tuning 1, held-out 2): the same rows on every run. `--key-chains` writes a
tuning set of the hardest class only (seeds 11 and 12, never the held-out seed): chip rows with a
time window whose witness visits at least three keys, i.e. long key chains with tight or late windows.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.scenarios import load_scenario
from app.solver._geometry import segments_hit
from app.solver._ir import Box
from app.stl import Signal, robustness

DATA = Path(__file__).resolve().parent / "data"
SPLITS = {"tuning": 1, "heldout": 2}
SCENARIOS = ("chip", "navigation", "household")
CELL = 0.1
CLEARANCE = {"chip": 0.22, "navigation": 0.3, "household": 0.3}
WITNESS_STEP = 0.02  # max_step of the witness check (the instruction-set tests use a tenth of a chip wall)
CHARGE_S = 3.6
KEY_CHAIN_SEEDS = {11: 400, 12: 300}  # seed: drafts drawn; the rows kept are those of the key-chain class
WINDOWED = {
    "deadline", "dwell-deadline", "nested-windows", "late-window", "always-window", "conditional", "dwell-then",
    "long-horizon", "stay-out-first",
}


class World:
    """A scenario's regions, its standing obstacles and gates, and a grid path planner among them."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.scenario = load_scenario(name)
        b = self.scenario.bounds
        self.bounds = Box(b.x_min, b.x_max, b.y_min, b.y_max)
        self.boxes = {r.name: Box(r.box.x_min, r.box.x_max, r.box.y_min, r.box.y_max) for r in self.scenario.regions if r.box}
        self.kinds = {r.name: r.kind for r in self.scenario.regions}
        self.hard = [n for n, k in self.kinds.items() if k in ("wall", "obstacle")]
        self.doors = {n: n.replace("door", "key") for n, k in self.kinds.items() if k == "door"}  # chip: doorN needs keyN
        self.goals = [n for n, k in self.kinds.items() if k == "goal"] if name == "navigation" else []
        self.chargers = [n for n, k in self.kinds.items() if k == "charger"]
        self.targets = [n for n, k in self.kinds.items() if k in ("room", "key", "goal", "charger")]
        self.xs = np.arange(b.x_min + CELL / 2, b.x_max, CELL)
        self.ys = np.arange(b.y_min + CELL / 2, b.y_max, CELL)
        self.gx, self.gy = np.meshgrid(self.xs, self.ys, indexing="ij")
        self.clearance = CLEARANCE[name]
        self._graphs: dict[frozenset, tuple] = {}
        start = self.scenario.robot.start
        self.start = (float(start.x), float(start.y))

    def point(self, name: str) -> tuple[float, float]:
        box = self.boxes[name]
        return box.centre

    def inside(self, name: str, p) -> bool:
        return self.boxes[name].depth(*p) > 0

    def _graph(self, blocked_names: frozenset):
        cached = self._graphs.get(blocked_names)
        if cached is not None:
            return cached
        blocked = np.zeros(self.gx.shape, dtype=bool)
        inflated = [self.boxes[n].inflate(self.clearance) for n in blocked_names]
        for box in inflated:
            blocked |= (self.gx > box.x_lo) & (self.gx < box.x_hi) & (self.gy > box.y_lo) & (self.gy < box.y_hi)
        nx, ny = blocked.shape
        index = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):  # cell (i, j) -> (i + dx, j + dy)
            a = index[max(-dx, 0) : nx - max(dx, 0), max(-dy, 0) : ny - max(dy, 0)].ravel()
            b = index[max(dx, 0) : nx - max(-dx, 0), max(dy, 0) : ny - max(-dy, 0)].ravel()
            ok = ~blocked.ravel()[a] & ~blocked.ravel()[b]
            rows.append(a[ok])
            cols.append(b[ok])
            weights.append(np.full(ok.sum(), math.hypot(dx, dy) * CELL))
        graph = coo_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny)
        ).tocsr()
        arr = np.array([[b.x_lo, b.x_hi, b.y_lo, b.y_hi] for b in inflated]) if inflated else np.zeros((0, 4))
        self._graphs[blocked_names] = (graph, blocked, arr)
        return self._graphs[blocked_names]

    def _cell(self, p) -> int:
        i = int(np.clip(round((p[0] - self.xs[0]) / CELL), 0, len(self.xs) - 1))
        j = int(np.clip(round((p[1] - self.ys[0]) / CELL), 0, len(self.ys) - 1))
        return i * len(self.ys) + j

    def path(self, a, b, blocked_names: frozenset) -> list[tuple[float, float]] | None:
        graph, blocked, arr = self._graph(blocked_names)
        if not segments_hit(np.array([a]), np.array([b]), arr).any():
            return [a, b]
        source, goal = self._cell(a), self._cell(b)
        if blocked.ravel()[source] or blocked.ravel()[goal]:
            return None
        dist, pred = dijkstra(graph, directed=False, indices=source, return_predecessors=True)
        if not math.isfinite(dist[goal]):
            return None
        cells = [goal]
        while cells[-1] != source:
            cells.append(int(pred[cells[-1]]))
        cells.reverse()
        ny = len(self.ys)
        points = [a] + [(float(self.xs[c // ny]), float(self.ys[c % ny])) for c in cells[1:-1]] + [b]
        smooth = [points[0]]  # line-of-sight string pulling
        k = 0
        while k < len(points) - 1:
            j = len(points) - 1
            while j > k + 1 and segments_hit(np.array([points[k]]), np.array([points[j]]), arr).any():
                j -= 1
            smooth.append(points[j])
            k = j
        return smooth


class Witness:
    """A timed path from the start built leg by leg: `go(region)`, `dwell(s)`, `wait(s)`."""

    def __init__(self, world: World, speed: float, avoid: set[str] = frozenset()) -> None:
        self.world = world
        self.speed = speed
        self.avoid = set(avoid)
        self.points = [(world.start[0], world.start[1], 0.0)]
        self.visited: set[str] = {n for n in world.targets if world.inside(n, world.start)}
        self.charged = False
        self.arrivals: dict[str, float] = {}

    @property
    def t(self) -> float:
        return self.points[-1][2]

    @property
    def position(self):
        return self.points[-1][:2]

    def _blocked(self, goal: str) -> frozenset:
        w = self.world
        names = set(w.hard) | {n for n in self.avoid if n != goal}
        names |= {d for d, k in w.doors.items() if k not in self.visited}
        if not self.charged:  # navigation: no goal before a charge (`go` charges before a goal leg)
            names |= set(w.goals)
        return frozenset(names)

    def go(self, name: str, dwell: float = 0.0, depth: int = 0) -> bool:
        w = self.world
        if depth > 6:
            return False
        if w.goals and name in w.goals and not self.charged:
            if not self.charge(depth):
                return False
        blocked = self._blocked(name) - {name}
        leg = w.path(self.position, w.point(name), blocked)
        if leg is None and w.doors:
            closed = [d for d, k in w.doors.items() if k not in self.visited]
            for door in sorted(closed, key=lambda d: math.dist(self.position, w.point(w.doors[d]))):
                saved = (list(self.points), set(self.visited))
                if self.go(w.doors[door], dwell=0.3, depth=depth + 1):
                    if self.go(name, dwell, depth + 1):
                        return True
                self.points, self.visited = saved
            return False
        if leg is None:
            return False
        for a, b in zip(leg, leg[1:]):
            self.points.append((b[0], b[1], self.t + max(math.dist(a, b), 1e-3) / self.speed))
        self.arrivals[name] = self.t  # the latest arrival: a key chain may pass a target earlier
        self.visited.add(name)
        if dwell > 0:
            self.dwell(dwell)
        return True

    def charge(self, depth: int = 0) -> bool:
        w = self.world
        options = sorted(w.chargers, key=lambda c: math.dist(self.position, w.point(c)))
        for charger in options:
            saved = (list(self.points), set(self.visited))
            if self.go(charger, dwell=CHARGE_S, depth=depth + 1):
                self.charged = True
                return True
            self.points, self.visited = saved
        return False

    def dwell(self, seconds: float) -> None:
        x, y = self.position
        self.points.append((x, y, self.t + seconds))

    def wait(self, seconds: float) -> None:
        if seconds > 0:
            x, y = self.position
            self.points.append((x + 1e-3, y, self.t + seconds))

    def finish(self, hold: float = 1.0) -> list[list[float]]:
        self.dwell(hold)
        return [[round(x, 4), round(y, 4), round(t, 4)] for x, y, t in self.points]


def _up(value: float, step: float = 0.5) -> float:
    return math.ceil(value / step) * step


def compose(world: World, rng: random.Random):
    """One (template, stl, witness points, difficulty) drawn at random, or None when the witness fails to build."""
    targets = [n for n in world.targets if not world.inside(n, world.start)]
    a, b, c = rng.sample(targets, 3)
    speed = rng.choice([1.2, 1.8, 2.4])
    slack = rng.choice([0.5, 1.5, 4.0])
    d = rng.choice([1, 2, 3])
    template = rng.choice(TEMPLATES)
    return template(world, rng, a, b, c, speed, slack, d)


def t_reach(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    return w.go(a) and ("reach", f"eventually in({a})", w.finish(), "simple")


def t_deadline(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    return w.go(a) and ("deadline", f"eventually[0, {_up(w.arrivals[a] + slack):g}] in({a})", w.finish(), "simple")


def t_dwell(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not w.go(a, dwell=d + 0.6):
        return False
    if rng.random() < 0.5:
        return "dwell", f"eventually always[0, {d}] in({a})", w.finish(), "simple"
    return "dwell-deadline", f"eventually[0, {_up(w.arrivals[a] + slack):g}] always[0, {d}] in({a})", w.finish(), "intermediate"


def t_sequence(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    return w.go(a) and w.go(b) and ("sequence", f"eventually (in({a}) and eventually in({b}))", w.finish(), "intermediate")


def t_nested(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not (w.go(a) and w.go(b)):
        return False
    ta, tb = w.arrivals[a], w.arrivals[b]
    stl = f"eventually[0, {_up(ta + slack):g}] (in({a}) and eventually[0, {_up(tb - ta + slack):g}] in({b}))"
    return "nested-windows", stl, w.finish(), "advanced"


def t_any_order(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    return w.go(a) and w.go(b) and w.go(c) and (
        "any-order", f"eventually in({c}) and eventually in({a}) and eventually in({b})", w.finish(), "intermediate"
    )


def t_avoid(world, rng, a, b, c, speed, slack, d):
    if world.inside(c, world.start) or c in world.doors.values() or c in world.chargers:
        return False
    w = Witness(world, speed, avoid={c})
    return w.go(a) and ("avoidance", f"eventually in({a}) and always not in({c})", w.finish(), "intermediate")


def t_until(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed, avoid={b})
    if not w.go(a):
        return False
    w.avoid.clear()
    return w.go(b) and ("until", f"(not in({b})) until in({a}) and eventually in({b})", w.finish(), "advanced")


def t_late(world, rng, a, b, c, speed, slack, d):
    delay = rng.choice([8, 20, 45, 90, 150])
    w = Witness(world, speed)
    w.wait(delay)
    if not w.go(a, dwell=2 + slack):
        return False
    lo = _up(w.arrivals[a] + 0.3)
    return "late-window", f"eventually[{lo:g}, {lo + 1.5:g}] in({a})", w.finish(), "intermediate"


def t_hold_window(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not w.go(a, dwell=d + 2.0):
        return False
    lo = _up(w.arrivals[a] + 0.5)
    return "always-window", f"always[{lo:g}, {lo + d:g}] in({a})", w.finish(), "intermediate"


def t_conditional(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not (w.go(a) and w.go(b)):
        return False
    bound = _up(w.arrivals[b] + slack + 1)
    stl = f"eventually in({a}) and always (in({a}) implies eventually[0, {bound:g}] in({b}))"
    return "conditional", stl, w.finish(), "advanced"


def t_patrol(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not (w.go(a) and w.go(b)):
        return False
    w.arrivals.pop(a)
    if not w.go(a):
        return False
    return "patrol", f"eventually (in({a}) and eventually (in({b}) and eventually in({a})))", w.finish(), "advanced"


def t_late_dwell_chain(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    if not (w.go(a, dwell=d + 0.6) and w.go(b)):
        return False
    tb = w.arrivals[b]
    stl = f"eventually (always[0, {d}] in({a}) and eventually[0, {_up(tb - w.arrivals[a] + slack):g}] in({b}))"
    return "dwell-then", stl, w.finish(), "advanced"


def t_stay_out_first(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    hold = rng.choice([3, 6, 12])
    probe = Witness(world, speed)
    if not probe.go(a):
        return False
    w.wait(max(0.0, hold + 1.0 - probe.arrivals[a]))
    if not w.go(a):
        return False
    return "stay-out-first", f"always[0, {hold}] not in({a}) and eventually in({a})", w.finish(), "intermediate"


def t_long_horizon(world, rng, a, b, c, speed, slack, d):
    w = Witness(world, speed)
    w.wait(rng.choice([30, 60, 120]))
    if not (w.go(a) and w.go(b)):
        return False
    ta, tb = w.arrivals[a], w.arrivals[b]
    stl = f"eventually[{_up(ta - 1):g}, {_up(ta + slack):g}] (in({a}) and eventually[0, {_up(tb - ta + slack):g}] in({b}))"
    return "long-horizon", stl, w.finish(), "advanced"


TEMPLATES = [
    t_reach, t_deadline, t_dwell, t_sequence, t_nested, t_any_order, t_avoid, t_until, t_late, t_hold_window,
    t_conditional, t_patrol, t_late_dwell_chain, t_stay_out_first, t_long_horizon,
]


def witness_rho(world: World, stl: str, points) -> float:
    signal = Signal.from_timed_waypoints([(t, x, y) for x, y, t in points], period=world.scenario.robot.dt, max_step=WITNESS_STEP)
    return float(robustness(world.scenario.spec(stl), signal))


def generate(world: World, seed: int, count: int) -> tuple[list[dict], int]:
    rng = random.Random(f"{world.name}-{seed}")
    rows: list[dict] = []
    seen: set[str] = set()
    rejected = 0
    while len(rows) < count:
        built = compose(world, rng)
        if not built:
            rejected += 1
            continue
        template, stl, points, difficulty = built
        if stl in seen:
            continue
        rho = witness_rho(world, stl, points)
        if not rho >= 0:
            rejected += 1
            continue
        seen.add(stl)
        rows.append({
            "id": f"{world.name}-s{seed}-{len(rows):03d}", "template": template, "difficulty": difficulty,
            "stl": stl, "witness_rho": round(rho, 4), "witness": points,
        })
    return rows, rejected


def key_chain_rows(world: World, seed: int, count: int) -> list[dict]:
    """Of `count` rows drawn with `seed`, those with a time window whose witness visits at least three keys."""
    rows, _ = generate(world, seed, count)
    keys = [n for n in world.boxes if world.kinds[n] == "key"]
    kept = []
    for row in rows:
        visited = {k for k in keys if any(world.inside(k, (x, y)) for x, y, _ in row["witness"])}
        if row["template"] in WINDOWED and len(visited) >= 3:
            kept.append({**row, "keys_in_witness": len(visited)})
    return kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=60, help="rows per scenario and split")
    parser.add_argument("--key-chains", action="store_true", help="write only the chip key-chain tuning set")
    args = parser.parse_args()
    DATA.mkdir(parents=True, exist_ok=True)
    if args.key_chains:
        world = World("chip")
        rows = [row for seed, count in KEY_CHAIN_SEEDS.items() for row in key_chain_rows(world, seed, count)]
        path = DATA / "solver_keychains_chip.jsonl"
        path.write_text("".join(json.dumps(row) + "\n" for row in rows))
        print(f"{path.relative_to(DATA.parent.parent)}: {len(rows)} rows")
        return
    for name in SCENARIOS:
        world = World(name)
        for split, seed in SPLITS.items():
            rows, rejected = generate(world, seed, args.count)
            path = DATA / f"solver_{split}_{name}.jsonl"
            path.write_text("".join(json.dumps(row) + "\n" for row in rows))
            print(f"{path.relative_to(DATA.parent.parent)}: {len(rows)} rows ({rejected} drafts whose witness failed dropped)")


if __name__ == "__main__":
    main()
