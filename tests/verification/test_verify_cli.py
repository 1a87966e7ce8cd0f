"""`t3 verify`: in process through click's runner on a CLI holding only this command, and once as a
real `python -m app` subprocess for the installed entry point."""

import json
import subprocess
import sys
from types import SimpleNamespace

import pytest
import typer
from typer.testing import CliRunner

from app.verification.cli import register

KITCHEN = "(x > 0 and x < 1 and y > 0 and y < 2)"


def _verify_only_cli() -> typer.Typer:
    cli = typer.Typer()

    @cli.callback()
    def _root() -> None:
        """Keeps `verify` a subcommand."""

    register(cli)
    return cli


_CLI = _verify_only_cli()


def t3(*args: str):
    result = CliRunner().invoke(_CLI, list(args))
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return SimpleNamespace(returncode=result.exit_code, stdout=result.stdout, stderr=result.stderr)


def t3_process(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=120)


def test_t3_verify_entry_point_exit_codes(leg):
    assert t3_process("verify", "--stl", "eventually (x > 4)", "--trajectory", str(leg)).returncode == 0
    violated = t3_process("verify", "--stl", "always (x > 4)", "--trajectory", str(leg), "--json")
    assert violated.returncode == 1
    assert json.loads(violated.stdout)["rho"] == -3.5
    assert t3_process("verify", "--stl", "always (x >", "--trajectory", str(leg)).returncode == 2


@pytest.fixture
def leg(tmp_path):
    """A straight leg at 1 m/s from (0.5, 1) out of the Kitchen to (4.5, 1), [x, y, t] rows every 0.5 s."""
    path = tmp_path / "leg.json"
    path.write_text(json.dumps([[0.5 + 0.5 * k, 1.0, 0.5 * k] for k in range(9)]))
    return path


def test_verify_satisfied_exits_0(leg):
    result = t3("verify", "--stl", f"eventually[0, 4] (x > 4)", "--trajectory", str(leg))
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("rho = 0.5 (satisfied)")


def test_verify_violated_exits_1_with_explanation(leg):
    result = t3("verify", "--stl", f"always (not {KITCHEN})", "--trajectory", str(leg))
    assert result.returncode == 1, result.stderr
    assert "rho = -0.5 (violated)" in result.stdout
    assert "fails at t = 0 s: robot at (0.50, 1.00) is 0.50 m inside the box" in result.stdout


def test_verify_json_reads_formula_file_and_authors_format(tmp_path):
    formula = tmp_path / "spec.stl"
    formula.write_text(f"always (not {KITCHEN}) and eventually (x > 100)\n")
    timed = tmp_path / "timed.json"
    timed.write_text(json.dumps([[[0.5, 1.0], 0.0], [[2.5, 1.0], 2.0]]))
    result = t3("verify", "--stl", f"@{formula}", "--trajectory", str(timed), "--period", "0.5", "--json")
    assert result.returncode == 1, result.stderr
    payload = json.loads(result.stdout)
    assert payload["satisfied"] is False
    assert payload["rho"] == -97.5
    assert [clause["margin"] for clause in payload["clauses"]] == [-97.5, -0.5]
    assert payload["clauses"][1]["x"] == 0.5 and payload["clauses"][1]["time"] == 0.0


def test_verify_json_writes_infinity_as_a_string(leg):
    result = t3("verify", "--stl", "always[100, 200] (x > 100)", "--trajectory", str(leg), "--finite-trace", "--json")
    assert result.returncode == 0
    assert json.loads(result.stdout)["rho"] == "Infinity"


def test_verify_holds_the_final_state_to_the_horizon_and_says_so(leg):
    # the leg ends at t = 4 s at x = 4.5: the window [10, 15] lies past its end
    spec = f"always[10, 15] {KITCHEN}"
    held = t3("verify", "--stl", spec, "--trajectory", str(leg))
    assert held.returncode == 1, held.stderr
    assert held.stdout.startswith("rho = -3.5 (violated)")
    assert "final state held from t = 4 s to t = 15 s (horizon 15 s); --finite-trace for the value without holding" in held.stdout
    finite = t3("verify", "--stl", spec, "--trajectory", str(leg), "--finite-trace")
    assert finite.returncode == 0, finite.stderr
    assert finite.stdout.startswith("rho = inf (satisfied)")
    assert "finite trace: judged as it ends at t = 4 s, not held (horizon 15 s)" in finite.stdout


def test_verify_json_reports_horizon_and_holding(leg):
    spec = f"eventually[0, 5] {KITCHEN} and always[20, 25] (not {KITCHEN})"
    payload = json.loads(t3("verify", "--stl", spec, "--trajectory", str(leg), "--json").stdout)
    assert (payload["horizon"], payload["trace_end"], payload["held"], payload["held_until"]) == (25.0, 4.0, True, 25.0)
    assert payload["rho"] == 0.5 and payload["samples"] == 501  # densified to 0.05 s steps, held to 25 s
    finite = json.loads(t3("verify", "--stl", spec, "--trajectory", str(leg), "--json", "--finite-trace").stdout)
    assert (finite["horizon"], finite["held"], finite["held_until"], finite["samples"]) == (25.0, False, None, 81)
    assert finite["rho"] == 0.5


def test_verify_refuses_a_horizon_too_far_to_hold(leg):
    result = t3("verify", "--stl", "eventually[1e300, 1e301] (x > 1)", "--trajectory", str(leg))
    assert result.returncode == 2
    assert "the formula looks too far ahead" in result.stderr


def test_verify_untimed_path_uses_the_relaxation(tmp_path):
    path = tmp_path / "path.json"
    path.write_text(json.dumps([[0.5, 1.0], [0.5, 1.5], [4.0, 4.0]]))
    spec = f"always[0, 3] {KITCHEN} and eventually[0, 20] (x > 3.5)"
    result = t3("verify", "--stl", spec, "--trajectory", str(path), "--untimed", "--json")
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    assert payload["index_time"] is True and payload["checked"] == "relaxed untimed"
    refused = t3("verify", "--stl", spec, "--trajectory", str(path))
    assert refused.returncode == 2
    assert "pass --untimed" in refused.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--stl", "always (x >"], "error: bad formula: expected a signal or a number but found end of formula (column 12)"),
        (["--stl", "@/nonexistent/spec.stl"], "error: cannot read the formula file /nonexistent/spec.stl"),
    ],
)
def test_verify_bad_formula_exits_2(leg, args, message):
    result = t3("verify", *args, "--trajectory", str(leg))
    assert result.returncode == 2
    assert result.stderr.startswith(message)


def test_verify_bad_trajectory_exits_2(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("[[0, 1, 2], [3,")
    result = t3("verify", "--stl", "x > 0", "--trajectory", str(broken))
    assert result.returncode == 2
    assert "is not JSON" in result.stderr
    backwards = tmp_path / "backwards.json"
    backwards.write_text(json.dumps([[0, 0, 0], [1, 1, 2], [2, 2, 1]]))
    result = t3("verify", "--stl", "x > 0", "--trajectory", str(backwards))
    assert result.returncode == 2
    assert "waypoint times must not decrease" in result.stderr


def test_verify_scenario_regions_and_unknown_names(tmp_path):
    leg = tmp_path / "door.json"
    leg.write_text(json.dumps([[4.97, 5.5, 0.0], [7.97, 5.5, 1.0]]))
    rule = "((not in(door2)) until in(key2)) or always (not in(door2))"
    result = t3("verify", "--stl", rule, "--trajectory", str(leg), "--scenario", "chip", "--no-rules")
    assert result.returncode == 1, result.stderr
    assert "inside door2" in result.stdout
    typo = t3("verify", "--stl", "eventually in(Kichen)", "--trajectory", str(leg), "--scenario", "household")
    assert typo.returncode == 2
    assert "unknown region 'Kichen'. Did you mean 'Kitchen'?" in typo.stderr
    missing = t3("verify", "--stl", "x > 0", "--trajectory", str(leg), "--scenario", "kitchenette")
    assert missing.returncode == 2
    assert "kitchenette" in missing.stderr


def test_verify_against_a_scenario_file_of_ones_own(tmp_path):
    """--scenario-file: the file's regions and standing rules (office: a pillar the robot must avoid), the
    checks and words of `t3 scenarios validate` for a bad file, and not with --scenario too."""
    from tests.utils.user_maps import as_yaml, office

    scenario = tmp_path / "office.yaml"
    scenario.write_bytes(as_yaml(office()))
    to_kitchenette = tmp_path / "kitchenette.json"  # along y = 1.5, below the Pillar, to (11, 1.5) in the Kitchenette
    to_kitchenette.write_text(json.dumps([[1.0 + 0.5 * k, 1.5, 0.5 * k] for k in range(21)]))
    through_pillar = tmp_path / "pillar.json"  # along y = 2.4, through the Pillar, to (11, 2.4) in the Kitchenette
    through_pillar.write_text(json.dumps([[1.0 + 0.5 * k, 2.4, 0.5 * k] for k in range(21)]))
    goal = "eventually (in(Kitchenette))"
    assert t3("verify", "--stl", goal, "--trajectory", str(to_kitchenette), "--scenario-file", str(scenario)).returncode == 0
    ruled = t3("verify", "--stl", goal, "--trajectory", str(through_pillar), "--scenario-file", str(scenario))
    assert ruled.returncode == 1 and "Pillar" in ruled.stdout
    unruled = t3("verify", "--stl", goal, "--trajectory", str(through_pillar), "--scenario-file", str(scenario),
                 "--no-rules")
    assert unruled.returncode == 0
    elsewhere = t3("verify", "--stl", "eventually (in(Kitchen))", "--trajectory", str(to_kitchenette),
                   "--scenario-file", str(scenario))
    assert elsewhere.returncode == 2 and "unknown region 'Kitchen'" in elsewhere.stderr

    broken = office()
    broken["regions"][3]["polygon"] = [[5, 2], [7, 3], [7, 2], [5, 3]]
    scenario.write_bytes(as_yaml(broken))
    refused = t3("verify", "--stl", goal, "--trajectory", str(to_kitchenette), "--scenario-file", str(scenario))
    assert refused.returncode == 2
    assert refused.stderr.startswith(f"error: {scenario}: regions[3].polygon: the polygon is not simple")
    both = t3("verify", "--stl", goal, "--trajectory", str(to_kitchenette), "--scenario-file", str(scenario),
              "--scenario", "household")
    assert both.returncode == 2 and "give --scenario NAME or --scenario-file FILE, not both" in both.stderr


def test_a_region_without_a_scenario_says_pass_scenario(tmp_path):
    trajectory = tmp_path / "t.json"
    trajectory.write_text("[[0, 0, 0], [1, 1, 1]]")
    result = t3("verify", "--stl", "eventually(in(Kitchen))", "--trajectory", str(trajectory))
    assert result.returncode == 2
    assert "pass --scenario NAME" in result.stderr and "--scenario-file FILE" in result.stderr


def test_a_waypoint_path_is_explained_by_its_waypoint_numbers(tmp_path):
    """An untimed path is densified to hundreds of samples: the violation names the model's waypoint 2,
    not "path point 161 of 181"."""
    path = tmp_path / "path.json"
    path.write_text(json.dumps({"waypoints": [[0.5, 1.0], [4.5, 1.0], [4.5, 6.0]]}))
    result = t3("verify", "--stl", "always (y < 5)", "--trajectory", str(path), "--untimed")
    assert result.returncode == 1
    assert "always (y < 5) fails at waypoint 2: robot at (4.50, 6.00)" in result.stdout
    assert "path point" not in result.stdout


@pytest.mark.parametrize(
    "content",
    [
        [[0.5, 1.0, 0.0], [4.5, 1.0, 4.0], [4.5, 6.0, 9.5]],  # uneven steps: waypoints, not a trajectory
        {"timed_waypoints": [[0.5, 1.0, 0.0], [4.5, 1.0, 4.0], [4.5, 6.0, 9.0]]},
    ],
)
def test_timed_waypoints_are_explained_by_their_waypoint_numbers(tmp_path, content):
    path = tmp_path / "timed.json"
    path.write_text(json.dumps(content))
    result = t3("verify", "--stl", "always (y < 5)", "--trajectory", str(path), "--json")
    assert result.returncode == 1
    assert json.loads(result.stdout)["clauses"][0]["reason"].startswith("at waypoint 2 (t = 9")


def test_a_dense_trajectory_is_explained_by_time(leg):
    result = t3("verify", "--stl", "always (x < 4)", "--trajectory", str(leg), "--json")
    assert json.loads(result.stdout)["clauses"][0]["reason"].startswith("at t = 4 s")
