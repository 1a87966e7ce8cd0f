"""Explanations: the failing clauses, worst first, with the deciding time, place and margin."""

import numpy as np

from app.stl import Signal, explain, parse

REGIONS = {
    "Kitchen": parse("x > 0 and x < 1 and y > 0 and y < 2"),
    "LivingRoom": parse("x > 2 and x < 5 and y > 3 and y < 6"),
}


def walk(points, period=0.5):
    points = np.asarray(points, dtype=float)
    return Signal.from_samples(np.arange(len(points)) * period, points[:, 0], points[:, 1])


def test_explain_always_not_region_names_time_place_and_depth():
    signal = walk([(2.0, 1.0), (1.4, 1.2), (0.6, 1.2), (0.9, 1.1), (2.0, 1.0)])
    report = explain(parse("always not in(Kitchen)", REGIONS), signal)
    assert report.rho == -0.4
    (clause,) = report.clauses
    assert (clause.time, clause.x, clause.y, clause.margin) == (1.0, 0.6, 1.2, -0.4)
    assert clause.message == "always (not in(Kitchen)) fails at t = 1 s: robot at (0.60, 1.20) is 0.40 m inside Kitchen"
    assert clause.message in report.text


def test_explain_ranks_failing_clauses_worst_first_and_skips_passing_ones():
    signal = walk([(0.8, 1.0), (1.5, 2.0), (2.5, 2.5)])
    spec = parse("always not in(Kitchen) and always (x < 10) and eventually in(LivingRoom)", REGIONS)
    report = explain(spec, signal)
    assert [c.text for c in report.clauses] == ["eventually (in(LivingRoom))", "always (not in(Kitchen))"]
    assert [round(c.margin, 9) for c in report.clauses] == [-0.5, -0.2]
    first = report.clauses[0]
    assert first.reason.startswith("everywhere in its window; closest at t = 1 s: robot at (2.50, 2.50)")
    assert "2 of 3 clauses fail" in report.text


def test_explain_implies_reports_the_failing_consequent():
    signal = walk([(3.0, 4.0), (3.0, 4.0), (6.0, 4.0), (7.0, 4.0)])
    spec = parse("always (in(LivingRoom) implies eventually[0, 1] (x > 8))", REGIONS)
    (clause,) = explain(spec, signal).clauses
    # at t = 0 the clause scores max(-1 (in the room), -2 (best x - 8 within 1 s)) = -1
    assert clause.margin == -1.0
    assert clause.reason == (
        "because in(LivingRoom) holds at t = 0 s, so eventually[0, 1] (x > 8) is required, but it never holds; "
        "closest at t = 1 s: robot at (6.00, 4.00), x > 8 misses by 2.00 (x = 6.00)"
    )
    assert clause.time == 1.0


def test_explain_until_blames_the_left_side_when_it_breaks_first():
    signal = walk([(3.0, 1.0), (0.5, 1.0), (3.0, 4.0)])
    spec = parse("not in(Kitchen) until in(LivingRoom)", REGIONS)
    (clause,) = explain(spec, signal).clauses
    assert clause.time == 0.5 and "inside Kitchen" in clause.reason


def test_explain_satisfied_has_no_clauses_and_limit_caps_the_list():
    signal = walk([(3.0, 4.0), (3.5, 4.5)])
    assert explain(parse("eventually in(LivingRoom)", REGIONS), signal).clauses == ()
    spec = parse(" and ".join(f"always (x > {k})" for k in range(5, 10)))
    report = explain(spec, signal, limit=2)
    assert [c.margin for c in report.clauses] == [-6.0, -5.0]
    assert "- also failing: always (x > 7) (clause rho -4.00); always (x > 6) (clause rho -3.00); " in report.text
    assert "always (x > 5)" in report.text  # every failing clause is named, none left as "and n more"


def test_explain_on_a_path_speaks_of_path_points():
    report = explain(parse("always not in(Kitchen)", REGIONS), Signal.from_path([(2.0, 1.0), (0.5, 1.0)], max_step=0.5))
    assert "at path point 3 of 4" in report.clauses[0].reason


BEDROOM_REGIONS = {**REGIONS, "Bedroom": parse("x > 5 and x < 10 and y > 0 and y < 2")}


def test_explain_sequence_names_the_part_that_held_and_the_one_never_reached_after_it():
    # start (3, 4) in the LivingRoom, waypoint 1 in the Bedroom, waypoint 2 in the Kitchen: wrong order
    signal = walk([(3.0, 4.0), (7.5, 1.0), (0.5, 1.0)], period=1.0)
    spec = parse("eventually (in(Kitchen) and eventually in(Bedroom))", BEDROOM_REGIONS)
    (clause,) = explain(spec, signal, waypoint_times=[0.0, 1.0, 2.0]).clauses
    assert clause.reason == (
        "because in(Kitchen) holds at waypoint 2 (t = 2 s), but in(Bedroom) never holds after it; closest "
        "afterwards at waypoint 2 (t = 2 s): robot at (0.50, 1.00) is 4.50 m outside Bedroom"
    )


def test_explain_until_says_the_right_side_came_but_the_left_side_broke_before_it():
    signal = walk([(3.0, 4.0), (7.5, 1.0), (0.5, 1.0)], period=1.0)
    spec = parse("not in(Bedroom) until in(Kitchen)", BEDROOM_REGIONS)
    (clause,) = explain(spec, signal, waypoint_times=[0.0, 1.0, 2.0]).clauses
    assert clause.reason == (
        "because in(Kitchen) holds first at waypoint 2 (t = 2 s), but not in(Bedroom) must hold until then and "
        "fails before it: at waypoint 1 (t = 1 s): robot at (7.50, 1.00) is 1.00 m inside Bedroom"
    )


def test_explain_or_names_every_alternative_and_waypoints_between_samples():
    signal = walk([(3.0, 4.0), (3.0, 4.5), (3.0, 5.0)], period=1.0)
    spec = parse("eventually in(Kitchen) or eventually in(Bedroom)", BEDROOM_REGIONS)
    (clause,) = explain(spec, signal, waypoint_times=[0.0, 2.0]).clauses
    assert clause.reason.startswith("because no alternative holds: eventually (in(Kitchen)) fails: it never holds; ")
    assert "eventually (in(Bedroom)) fails: it never holds; closest at the start (t = 0 s)" in clause.reason
    report = explain(parse("always not in(LivingRoom)", BEDROOM_REGIONS), signal, waypoint_times=[0.0, 2.0])
    assert "at the start (t = 0 s)" in report.text
    report = explain(parse("always (y < 4.2)"), signal, waypoint_times=[0.0, 2.0])
    assert "at waypoint 1 (t = 2 s)" in report.text
    report = explain(parse("always not (y > 4.4 and y < 4.6)"), signal, waypoint_times=[0.0, 2.0])
    assert "between the start and waypoint 1 (t = 1 s)" in report.text
