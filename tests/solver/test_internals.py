"""The solver's building blocks: region fusion, the path planner, the objective."""

import math

import numpy as np
import pytest

from app.solver._analysis import Step, visit_sequences
from app.solver._geometry import PathPlanner, segments_hit, shortest_paths
from app.solver._ir import Box, to_ir
from app.solver._score import Objective
from app.stl import Signal, parse, robustness


def test_written_out_rooms_become_one_box_with_the_same_robustness():
    formula = parse("eventually (x > 2 and x < 5 and y > 3 and y < 6) and always not (x > 7 and y < 2)")
    node = to_ir(formula)
    boxes = {n.box for n in [node.args[0].args[0], node.args[1].args[0].args[0]]}
    assert boxes == {Box(2, 5, 3, 6), Box(x_lo=7, y_hi=2)}
    rng = np.random.default_rng(1)
    xy = np.cumsum(rng.normal(0, 0.4, size=(200, 2)), axis=0) + [1, 3]
    signal = Signal.from_samples(np.arange(200) * 0.1, xy[:, 0], xy[:, 1])
    objective = Objective(formula)
    assert objective.rho(signal) == robustness(formula, signal)
    assert objective.shortfall(signal, 0.0) <= 0.0


def test_shortest_paths_finds_the_shortest_route_and_its_predecessors():
    inf = math.inf
    lengths = np.array([  # 0 -> 1 -> 3 (3) beats 0 -> 3 (5) and 0 -> 2 -> 3 (4); node 4 is cut off
        [inf, 1.0, 2.0, 5.0, inf],
        [1.0, inf, inf, 2.0, inf],
        [2.0, inf, inf, 2.0, inf],
        [5.0, 2.0, 2.0, inf, inf],
        [inf, inf, inf, inf, inf],
    ])
    distance, predecessor = shortest_paths(lengths)
    assert distance.tolist() == [0.0, 1.0, 2.0, 3.0, inf]
    assert predecessor.tolist() == [-1, 0, 0, 1, -1]
    lengths[0, 2] = lengths[2, 0] = 1.0  # now 0 -> 2 -> 3 ties with 0 -> 1 -> 3: the first found is kept
    distance, predecessor = shortest_paths(lengths, target=3)
    assert distance[3] == 3.0 and predecessor[3] == 1
    assert distance[4] == inf and predecessor[4] == -1


def test_paths_keep_their_clearance_and_report_enclosed_goals():
    bounds = Box(0, 10, 0, 10)
    wall = Box(4, 6, 0, 8)
    planner = PathPlanner(bounds, [wall.inflate(0.3)], 0.3)
    path = planner.path((2.0, 2.0), (8.0, 2.0))
    assert path is not None and path[0] == (2.0, 2.0) and path[-1] == (8.0, 2.0)
    p, q = np.array(path[:-1]), np.array(path[1:])
    core = wall.inflate(0.3 - 1e-6)
    assert not segments_hit(p, q, np.array([[core.x_lo, core.x_hi, core.y_lo, core.y_hi]])).any()
    assert all(0.3 - 1e-6 <= y <= 9.7 + 1e-6 for _, y in path)
    length = sum(math.dist(a, b) for a, b in zip(path, path[1:]))
    assert length == pytest.approx(2 * math.hypot(1.7, 6.3) + 2.6, rel=1e-3)
    sealed = PathPlanner(bounds, [Box(4, 6, -1, 11).inflate(0.3)], 0.3)
    assert sealed.path((2.0, 2.0), (8.0, 2.0)) is None


def test_the_shortfall_rewards_each_requirement_met():
    formula = parse("eventually (x > 4 and x < 5) and eventually (y > 4 and y < 5)")
    objective = Objective(formula)
    far = Signal.from_samples([0, 1], [0, 0], [0, 0])
    one = Signal.from_samples([0, 1], [0, 4.5], [0, 0])
    both = Signal.from_samples([0, 1], [0, 4.5], [0, 4.5])
    assert objective.shortfall(far, 0.1) < objective.shortfall(one, 0.1) < objective.shortfall(both, 0.1) == 0.0
    assert objective.rho(far) == objective.rho(one)  # plain robustness cannot tell these two apart


def test_visit_sequences_follow_the_nesting_with_windows_relative_to_the_anchor(chip):
    # chip's standing rules (walls, door gates) ask for no visit
    spec = chip.spec("eventually[80, 90] (in(goal1) and eventually[0, 9] in(key2)) and always[5, 8] in(key1)")
    (steps,) = visit_sequences(to_ir(spec))
    goal1, key2, key1 = Box(0.5, 1.5, 6.5, 7.5), Box(2.45, 3.55, 2.45, 3.55), Box(4.45, 5.55, 0.45, 1.55)
    assert steps == (
        Step(goal1, 80, 90, None),
        Step(key2, 0, 9, anchor=0),
        Step(key1, 5, 5, None, dwell=3, early=True),
    )
