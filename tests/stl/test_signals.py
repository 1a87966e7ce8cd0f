"""Signals from paths, timed waypoints and trajectories; densification catches thin regions."""

import tracemalloc

import numpy as np
import pytest

from app.stl import MAX_SAMPLES, InRegion, Signal, StlSignalError, parse, robustness

# chip door2 (x 5.9..6.1, y 5..6) and key2 (1.1 m square centred at (3, 3)), built here from
# ../shared/scenarios.md so that this test does not depend on app.scenarios
DOOR2 = parse("x > 5.9 and x < 6.1 and y > 5 and y < 6")
KEY2 = parse("x > 2.45 and x < 3.55 and y > 2.45 and y < 3.55")
DOOR_RULE = parse(
    "((not in(door2)) until in(key2)) or always (not in(door2))", {"door2": DOOR2, "key2": KEY2}
)
# a straight leg at 3 m/s along y = 5.5 whose 0.1 s samples fall at x = 5.87 and 6.17, either side of the door
LEG = [(0.0, 4.97, 5.5), (1.0, 7.97, 5.5)]


def test_door_slips_between_raw_samples_at_a_tenth_of_a_second():
    raw = Signal.from_timed_waypoints(LEG, period=0.1, max_step=None)
    assert np.allclose(np.diff(raw.x), 0.3)
    assert robustness(DOOR_RULE, raw) > 0  # the hazard: the door falls between two samples


def test_door_crossing_is_caught_by_densified_timed_waypoints():
    signal = Signal.from_timed_waypoints(LEG, period=0.1)  # default max_step 0.05 m
    assert np.max(np.hypot(np.diff(signal.x), np.diff(signal.y))) <= 0.05 + 1e-12
    assert robustness(DOOR_RULE, signal) < 0


def test_door_crossing_is_caught_on_a_densified_trajectory_and_path():
    t = np.arange(11) * 0.1
    x = 4.97 + 3.0 * t
    y = np.full_like(t, 5.5)
    assert robustness(DOOR_RULE, Signal.from_samples(t, x, y)) > 0
    assert robustness(DOOR_RULE, Signal.from_samples(t, x, y, max_step=0.05)) < 0
    assert robustness(DOOR_RULE, Signal.from_path([(4.97, 5.5), (7.97, 5.5)])) < 0


def test_door_crossed_after_the_key_is_allowed():
    path = [(4.5, 2.0), (3.0, 3.0), (5.0, 5.5), (7.0, 5.5)]
    assert robustness(DOOR_RULE, Signal.from_path(path)) > 0


def test_from_path_is_index_time_and_keeps_every_waypoint():
    signal = Signal.from_path([(0, 0), (1, 0), (1, 0), (1, 0.5)], max_step=0.25)
    assert signal.period == 1.0 and signal.index_time
    assert signal.x.tolist() == [0, 0.25, 0.5, 0.75, 1, 1, 1]
    assert signal.y.tolist() == [0, 0, 0, 0, 0, 0.25, 0.5]
    assert signal.t.tolist() == list(range(7))


def test_from_timed_waypoints_waits_at_both_ends():
    signal = Signal.from_timed_waypoints([(1.0, 0.0, 0.0), (2.0, 1.0, 0.0)], period=0.5, max_step=None)
    assert signal.t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert signal.x.tolist() == [0.0, 0.0, 0.0, 0.5, 1.0]
    fine = Signal.from_timed_waypoints([(0.0, 0.0, 0.0), (1.0, 1.0, 0.0)], period=0.5, max_step=0.2)
    assert fine.period == 0.5 / 3  # 0.5 m per 0.5 s needs three parts to stay under 0.2 m


def test_from_timed_waypoints_reads_objects_with_t_x_y():
    class Timed:
        def __init__(self, x, y, t):
            self.x, self.y, self.t = x, y, t

    signal = Signal.from_timed_waypoints([Timed(0, 0, 0), Timed(2, 0, 2)], period=1.0, max_step=None)
    assert signal.x.tolist() == [0.0, 1.0, 2.0]


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ([(0, 0, 0), (2, 1, 1), (1, 2, 2)], "must not decrease: waypoint 2 at 1 s comes after waypoint 1 at 2 s"),
        ([(0, 0, 0), (1, 1, 1), (1, 2, 2)], "waypoints 1 and 2 share time 1 s but are 1.41 m apart"),
        ([(-1, 0, 0)], "negative time"),
        ([], "non-empty"),
        ([(0, 0)], "(t, x, y) rows"),
    ],
)
def test_from_timed_waypoints_rejects_bad_times(rows, message):
    with pytest.raises(StlSignalError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Signal.from_timed_waypoints(rows, period=0.5)


def test_from_timed_waypoints_drops_a_repeated_waypoint_at_the_same_time():
    signal = Signal.from_timed_waypoints([(0, 0, 0), (1, 1, 0), (1, 1, 0), (2, 2, 0)], period=1.0, max_step=None)
    assert signal.x.tolist() == [0.0, 1.0, 2.0]


def test_region_names_are_kept_but_robustness_is_the_body():
    region = InRegion("door2", DOOR2)
    signal = Signal.from_samples([0, 1], [6.0, 7.0], [5.5, 5.5])
    assert robustness(region, signal) == robustness(DOOR2, signal)


@pytest.mark.parametrize(
    "build, named",
    [
        (lambda: Signal.from_path([(0, 0), (1, 0), (1e12, 5)], max_step=0.1),
         "its longest segment, from point 1 (1, 0) to point 2 (1e+12, 5), is 1e+12 m long) needs 10,000,000,000,001 samples"),
        (lambda: Signal.from_path([(0, 0), (31e68, 5)], max_step=0.1), "needs 3.1e+70 samples"),
        (lambda: Signal.from_path([(1.7e308, 0), (-1.7e308, 0)], max_step=0.1), "is inf m long) needs inf samples"),
        (lambda: Signal.from_timed_waypoints([(0, 0, 0), (1e-300, 1, 0), (7, 2, 0)], period=0.1),
         "at its fastest segment (from waypoint 0 to 1, 1e+300 m/s) needs"),
        (lambda: Signal.from_timed_waypoints([(0, 0, 0), (1e9, 1, 0)], period=0.1, max_step=None),
         "the timed path to t = 1e+09 s on a 0.1 s grid needs 10,000,000,001 samples"),
        (lambda: Signal.from_samples([0, 1, 2], [0, 1, 1e7], [0, 0, 0], max_step=0.05),
         "its widest step, from sample 1 to 2, is 1e+07 m) needs 399,999,961 samples"),
        (lambda: Signal.from_samples([0, 1, 3], [0, 1, 2], [0, 0, 0], period=1e-9),
         "the trajectory resampled every 1e-09 s over its 3 s needs 3,000,000,001 samples"),
    ],
    ids=["path-1e12", "path-31e68", "path-past-float-range", "timed-picoseconds-apart", "timed-a-billion-seconds",
         "trajectory-jump", "trajectory-resampled-finely"],
)
def test_every_constructor_refuses_a_trace_past_the_sample_cap_before_allocating(build, named):
    tracemalloc.start()
    try:
        with pytest.raises(StlSignalError, match="more than the 2,000,000 a trace may have") as refused:
            build()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert named in str(refused.value)
    assert peak < 1_000_000  # counted, never allocated (numpy's buffers are traced too)


def test_a_trace_just_under_the_cap_is_built():
    signal = Signal.from_path([(0, 0), (MAX_SAMPLES - 1, 0)], max_step=1.0)
    assert len(signal) == MAX_SAMPLES
    with pytest.raises(StlSignalError, match="needs 2,000,001 samples"):
        Signal.from_path([(0, 0), (MAX_SAMPLES, 0)], max_step=1.0)
