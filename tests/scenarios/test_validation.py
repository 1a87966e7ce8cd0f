import json

import pytest

from app.core.config import Settings
from app.scenarios import ScenarioInvalid, ScenarioLimits, canonical_document, content_hash, read_document, validate_document
from tests.utils.user_maps import OFFICE, REFUSALS, as_yaml, office

LIMITS = ScenarioLimits.from_settings(Settings())
BUILTINS = ("chip", "household", "navigation")


def test_an_invented_polygon_map_is_accepted_and_hashed_on_its_canonical_form():
    scenario = read_document(as_yaml(OFFICE), media="yaml", limits=LIMITS, reserved=BUILTINS)
    assert scenario.region("MeetingRoom").polygon is not None
    document = canonical_document(scenario)
    from_json = read_document(json.dumps(document).encode(), media="json", limits=LIMITS, reserved=BUILTINS)
    assert content_hash(canonical_document(from_json)) == content_hash(document)
    moved = office(robot={**OFFICE["robot"], "start": {"x": 1.5, "y": 1.0, "theta": 0.0}})
    assert content_hash(canonical_document(read_document(as_yaml(moved), media="yaml", limits=LIMITS))) != content_hash(document)


@pytest.mark.parametrize("case", REFUSALS, ids=[case[0] for case in REFUSALS])
def test_each_refusal_names_its_field_path(case):
    _, document, code, path, words, setting = case
    with pytest.raises(ScenarioInvalid) as refused:
        read_document(as_yaml(document), media="yaml", limits=LIMITS, reserved=BUILTINS)
    assert (refused.value.code, refused.value.path, refused.value.setting) == (code, path, setting)
    assert words in refused.value.message
    assert str(refused.value) == f"{path}: {refused.value.message}"


def test_a_rule_syntax_error_carries_its_column():
    document = office()
    document["rules"][0]["stl"] = "always (not in(Pillar)"
    with pytest.raises(ScenarioInvalid) as refused:
        read_document(as_yaml(document), media="yaml", limits=LIMITS)
    assert refused.value.column == len("always (not in(Pillar)") + 1


def test_the_document_size_cap_is_checked_before_parsing():
    limits = ScenarioLimits.from_settings(Settings(max_scenario_bytes=256))
    with pytest.raises(ScenarioInvalid) as refused:
        read_document(as_yaml(OFFICE), media="yaml", limits=limits)
    assert refused.value.setting == "T3_MAX_SCENARIO_BYTES" and refused.value.path is None
    assert "more than this service accepts (256, set by the operator as T3_MAX_SCENARIO_BYTES)" in refused.value.message


def test_yaml_aliases_are_refused_before_they_expand():
    bomb = b"a: &a [1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a]\nc: [*b, *b, *b, *b, *b, *b, *b, *b]\n"
    with pytest.raises(ScenarioInvalid) as refused:
        read_document(bomb, media="yaml", limits=LIMITS)
    assert refused.value.code == "not-a-document"
    assert "aliases (*name) are not accepted in a scenario (line 2, column 8)" in refused.value.message


@pytest.mark.parametrize(
    ("data", "media", "words"),
    [
        (b"regions: [", "yaml", "not valid YAML"),
        (b'{"name": NaN}', "json", "NaN is not a number a scenario may hold"),
        (b"- 1\n- 2\n", "yaml", "a scenario is a mapping (name, title, bounds, robot, regions, rules), got a list"),
        (b"\xff\xfe", "yaml", "the document is not UTF-8 text (byte 0)"),
        (b"a: " + b"[" * 10_000 + b"]" * 10_000, "yaml", "not valid YAML: "),  # libyaml: its own depth cap
        (b'{"a": ' + b"[" * 10_000 + b"]" * 10_000 + b"}", "json", "not valid JSON: nested too deeply for a scenario"),
    ],
)
def test_what_is_not_a_scenario_document_says_so(data, media, words):
    with pytest.raises(ScenarioInvalid) as refused:
        read_document(data, media=media, limits=LIMITS)
    assert words in refused.value.message


def test_the_built_in_scenarios_pass_the_checks_a_user_map_must_pass():
    from app.scenarios import list_scenarios

    for builtin in list_scenarios():
        checked = validate_document(canonical_document(builtin), limits=LIMITS)
        assert content_hash(canonical_document(checked)) == content_hash(canonical_document(builtin))
