"""Local parsing of replies: reasoning split, JSON candidates, point lists."""

import pytest
from pydantic import BaseModel

from app.llm import locate_answer, parse_structured, split_reasoning


class TaskPlan(BaseModel):
    waypoints: list[tuple[float, float]]


class Controller(BaseModel):
    code: str


@pytest.mark.parametrize(
    ("message", "content", "reasoning"),
    [
        ({"content": "answer", "reasoning_content": "why"}, "answer", "why"),
        ({"content": "answer", "reasoning": "why"}, "answer", "why"),
        ({"content": "<think>\nwhy\n</think>\n\nanswer"}, "answer", "why"),
        ({"content": "why</think>answer"}, "answer", "why"),
        ({"content": "<think>a</think>x<think>b</think>y"}, "xy", "a\n\nb"),
        ({"content": "<think>cut off at the token lim"}, "", "cut off at the token lim"),
        ({"content": None, "reasoning_content": "only thoughts"}, "", "only thoughts"),
        ({"content": [{"type": "text", "text": "part 1 "}, {"type": "text", "text": "part 2"}]}, "part 1 part 2", None),
        ({"content": "plain"}, "plain", None),
        ({"content": "answer", "reasoning": "why", "reasoning_content": "why"}, "answer", "why"),
    ],
)
def test_split_reasoning_shapes(message, content, reasoning):
    assert split_reasoning(message) == (content, reasoning)


@pytest.mark.parametrize(
    "text",
    [
        '{"waypoints": [[1, 2], [3, 4]]}',
        'Plan:\n```json\n{"waypoints": [[1, 2], [3, 4]]}\n```\nDone.',
        'First idea {"waypoints": [[9, 9]]} was wrong; final: {"waypoints": [[1, 2], [3, 4]]} as asked.',
        '```\n{"waypoints": [[1, 2], [3, 4],]}\n```',
        "[[1, 2], [3, 4]]",
        "```python\n{'waypoints': [[1, 2], [3, 4]]}\n```",
    ],
    ids=["bare", "fenced", "last-object-in-prose", "trailing-comma", "bare-list-for-one-field-model", "python-dict"],
)
def test_parse_structured_finds_the_answer(text):
    assert parse_structured(text, TaskPlan) == (TaskPlan(waypoints=[(1, 2), (3, 4)]), None)


def test_parse_structured_prefers_the_fenced_block_over_prose_json():
    text = 'The format is {"waypoints": [[0, 0]]}.\n```json\n{"waypoints": [[1, 2]]}\n```'
    assert parse_structured(text, TaskPlan)[0] == TaskPlan(waypoints=[(1, 2)])


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("", "the reply is empty; expected one JSON value matching the TaskPlan schema"),
        (
            "I cannot do that.",
            "the reply contains no JSON object or array; expected one JSON value matching the TaskPlan schema",
        ),
        (
            '```json\n{"waypoints": [[1, 2]\n```',
            "the JSON answer is not valid JSON: Expecting ',' delimiter (line 2, column 22, char 29): "
            '"```json\\n{\\"waypoints\\": [[1, 2]<<HERE>>\\n```"; expected one JSON value matching the TaskPlan schema',
        ),
        (
            '{"path": [[1, 2]]}',
            'the JSON does not match TaskPlan: waypoints: Field required (got {"path": [[1, 2]]})',
        ),
        (
            '{"waypoints": [[1, "north"]]}',
            "the JSON does not match TaskPlan: waypoints.0.1: Input should be a valid number, unable to parse "
            'string as a number (got "north")',
        ),
    ],
)
def test_parse_structured_explains_what_is_wrong(text, error):
    assert parse_structured(text, TaskPlan) == (None, error)


def test_parse_structured_names_the_json_error_of_a_broken_answer_never_a_fragment_inside_it():
    parsed, error = parse_structured('Sure! {"waypoints": [[0.5, 1], [7.5, 1]}', TaskPlan)
    assert parsed is None
    assert error.startswith("the JSON answer is not valid JSON: Expecting ',' delimiter (line 1, column 40, char 39)")
    assert "[7.5, 1]<<HERE>>}" in error
    assert "tuple" not in error and "got 7.5" not in error


@pytest.mark.parametrize(
    "text",
    [
        "Step 1: the Kitchen [0, 2] x [0, 2] comes first.\nStep 2: check each clause.\n"
        '```json\n{"waypoints": [[1, 2], [3, 4]]}\n```',
        'Reasoning: [sic] go there first.\n{"waypoints": [[1, 2], [3, 4]]}\nThat is all [done]',
    ],
    ids=["fenced-after-reasoning", "bare-after-reasoning-with-a-trailing-bracket"],
)
def test_parse_structured_takes_the_json_a_reasoned_reply_ends_with(text):
    assert parse_structured(text, TaskPlan) == (TaskPlan(waypoints=[(1, 2), (3, 4)]), None)


def test_locate_answer_leaves_the_reasoning_as_prose():
    text = 'The Kitchen first, then the Bedroom.\n```json\n{"waypoints": [[1, 2]]}\n```'
    answer = locate_answer(text)
    assert answer.value == {"waypoints": [[1, 2]]}
    assert answer.prose(text) == "The Kitchen first, then the Bedroom."


def test_parse_structured_error_is_short_for_a_huge_reply():
    text = "{" + '"waypoints": [' + ", ".join(['["a", "b"]'] * 500) + "]}"
    parsed, error = parse_structured(text, TaskPlan)
    assert parsed is None and len(error) <= 600 and error.endswith("and 995 more")


def test_parse_structured_code_in_json():
    assert parse_structured('{"code": "def control(state):\\n    return 0, 0"}', Controller)[0].code.startswith("def")
