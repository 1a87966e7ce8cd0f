"""The wire schemas: what the endpoint constrains decoding with, apart from the models that validate replies.

Each answer type's wire schema is compiled by the real grammar engines vLLM and SGLang use (xgrammar,
llguidance) and checked against OpenAI's strict subset and llama.cpp's property order; the limits stay in
local validation."""

from __future__ import annotations

import json
from typing import Any

import llguidance
import pytest
from pydantic import BaseModel

try:
    import xgrammar
except ImportError:  # it needs torch: the `engines` extra, which .ci/run installs beside torch's CPU build
    xgrammar = None

XGRAMMAR_MISSING = (
    "xgrammar is not installed: it needs torch (pip install torch==2.13.0 for the CPU build, then "
    "pip install -e '.[engines]'); .ci/run installs both"
)

from app.cascade._llm_planners import StlAnswer, TimesAnswer, WaypointsAnswer
from app.llm import parse_structured
from app.llm._structured import response_format, schema_instruction, wire_schema


class Probe(BaseModel):
    """An answer without reasoning, as a connectivity check asks for."""

    ok: bool


REASONED = [StlAnswer, WaypointsAnswer, TimesAnswer]
ON_THE_WIRE = [*REASONED, Probe]

GOOD = {
    StlAnswer: {"reasoning": 'Line one,\nthen "quoted" \\ text.', "stl": "eventually[0,10](in(Kitchen))"},
    WaypointsAnswer: {"reasoning": 'Line one,\nthen "quoted".', "waypoints": [[3.5, 4.5], [0.5, 1.0]]},
    TimesAnswer: {"reasoning": "Leg 1 takes 1.2 s.\n", "times": [3.0, 7.25]},
}

# OpenAI's Structured Outputs guide, "Supported schemas": these keywords are supported in strict mode; others
# (default, minLength, maxLength, patternProperties, unevaluatedProperties, allOf, not, if/then/else, ...)
# are refused. Strings' pattern and format are supported by OpenAI but not by every grammar engine: not sent.
OPENAI_STRICT_KEYWORDS = {
    "type", "properties", "required", "additionalProperties", "items", "description", "enum", "const", "anyOf",
    "$ref", "$defs", "minItems", "maxItems", "minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum",
    "multipleOf",
}
OPENAI_MAX_NESTING = 10
SMALL_MAX_ITEMS = 8  # a grammar unrolls maxItems into that many optional repetitions


def openai_strict_problems(schema: dict[str, Any]) -> list[str]:
    """Why `schema` is outside OpenAI's strict subset (empty when it is inside): the root is an object, every
    object has additionalProperties false and lists all its properties as required, only supported
    keywords, no deeper nesting than OpenAI allows; and no large maxItems (our rule for grammar engines)."""
    problems: list[str] = []
    if schema.get("type") != "object":
        problems.append("the root is not an object")

    def visit(node: dict[str, Any], where: str, depth: int) -> None:
        if depth > OPENAI_MAX_NESTING:
            problems.append(f"{where}: nested deeper than {OPENAI_MAX_NESTING}")
        for keyword in node.keys() - OPENAI_STRICT_KEYWORDS:
            problems.append(f"{where}: unsupported keyword {keyword}")
        if node.get("type") == "object" or "properties" in node:
            if node.get("additionalProperties") is not False:
                problems.append(f"{where}: additionalProperties is not false")
            if node.get("required") != list(node.get("properties", {})):
                problems.append(f"{where}: not every property is required")
        if node.get("maxItems", 0) > SMALL_MAX_ITEMS:
            problems.append(f"{where}: maxItems {node['maxItems']}")
        for name, child in node.get("properties", {}).items():
            visit(child, f"{where}.{name}", depth + 1)
        for name, child in node.get("$defs", {}).items():
            visit(child, f"$defs.{name}", 1)
        for index, child in enumerate(node.get("anyOf", [])):
            visit(child, f"{where}|{index}", depth)
        if isinstance(node.get("items"), dict):
            visit(node["items"], f"{where}[]", depth + 1)

    visit(schema, "root", 1)
    return problems


def llama_cpp_property_order(schema: dict[str, Any]) -> list[str]:
    """The order llama.cpp's json-schema-to-grammar (and Ollama's port of it) forces on an object's keys:
    the required properties first, in schema order, then the optional ones."""
    properties = list(schema["properties"])
    required = set(schema.get("required", []))
    return [name for name in properties if name in required] + [name for name in properties if name not in required]


class ByteTokenizer:
    """A vocabulary of the 256 bytes and an end token: enough for a grammar engine to compile and match,
    with nothing downloaded."""

    eos_token_id = 256
    bos_token_id = None
    tokens = [bytes([value]) for value in range(256)] + [b"</s>"]
    special_token_ids = [256]

    def __call__(self, text: bytes) -> list[int]:
        return list(text)


@pytest.fixture(scope="module")
def xgrammar_compiler() -> xgrammar.GrammarCompiler:
    if xgrammar is None:
        pytest.skip(XGRAMMAR_MISSING)
    info = xgrammar.TokenizerInfo(encoded_vocab=ByteTokenizer.tokens, stop_token_ids=[ByteTokenizer.eos_token_id])
    return xgrammar.GrammarCompiler(info)


@pytest.fixture(scope="module")
def llguidance_tokenizer() -> llguidance.LLTokenizer:
    return llguidance.LLTokenizer(llguidance.TokenizerWrapper(ByteTokenizer()))


def xgrammar_accepts(compiler: xgrammar.GrammarCompiler, schema: dict[str, Any], text: str) -> bool:
    matcher = xgrammar.GrammarMatcher(compiler.compile_json_schema(json.dumps(schema)))
    return matcher.accept_string(text) and matcher.is_completed()


def llguidance_accepts(tokenizer: llguidance.LLTokenizer, schema: dict[str, Any], text: str) -> bool:
    matcher = llguidance.LLMatcher(tokenizer, llguidance.LLMatcher.grammar_from_json_schema(json.dumps(schema)))
    return matcher.consume_tokens(tokenizer.tokenize_str(text)) and matcher.is_accepting()


@pytest.mark.parametrize("answer_type", ON_THE_WIRE, ids=lambda t: t.__name__)
def test_every_wire_schema_is_inside_openais_strict_subset(answer_type):
    assert openai_strict_problems(wire_schema(answer_type)) == []


def test_the_validation_schema_is_not_and_the_check_says_why():
    problems = openai_strict_problems(WaypointsAnswer.model_json_schema())
    assert "root.stl: unsupported keyword maxLength" in openai_strict_problems(StlAnswer.model_json_schema())
    for expected in (
        "root: additionalProperties is not false", "root: not every property is required",
        "root.reasoning: unsupported keyword default", "root.waypoints: maxItems 200", "root.waypoints[]: unsupported keyword prefixItems",
    ):
        assert expected in problems


@pytest.mark.parametrize("answer_type", REASONED, ids=lambda t: t.__name__)
def test_reasoning_is_the_first_required_property_even_under_llama_cpps_order(answer_type):
    schema = wire_schema(answer_type)
    assert list(schema["properties"])[0] == "reasoning"
    assert llama_cpp_property_order(schema)[0] == "reasoning"
    # What issue 21 saw: the validation schema makes llama.cpp put the answer first.
    assert llama_cpp_property_order(answer_type.model_json_schema())[0] != "reasoning"


def test_points_are_pairs_of_numbers_without_prefix_items():
    points = wire_schema(WaypointsAnswer)["properties"]["waypoints"]
    assert points == {"type": "array", "minItems": 1, "items": {
        "type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
    }}


@pytest.mark.parametrize("answer_type", ON_THE_WIRE, ids=lambda t: t.__name__)
def test_every_wire_schema_compiles_with_xgrammar_and_llguidance(answer_type, xgrammar_compiler, llguidance_tokenizer):
    text = json.dumps(wire_schema(answer_type))
    assert xgrammar.Grammar.from_json_schema(text) is not None
    assert xgrammar_compiler.compile_json_schema(text) is not None
    grammar = llguidance.LLMatcher.grammar_from_json_schema(text)
    assert llguidance.LLMatcher.validate_grammar(grammar, llguidance_tokenizer) == ""


@pytest.mark.parametrize("answer_type", REASONED, ids=lambda t: t.__name__)
def test_the_engines_let_the_model_reason_first_with_escapes_and_refuse_the_answer_first(
    answer_type, xgrammar_compiler, llguidance_tokenizer
):
    schema = wire_schema(answer_type)
    good = GOOD[answer_type]
    reasoning_first = json.dumps(good)  # line breaks and quotes in the reasoning are escapes
    answer_first = json.dumps({key: good[key] for key in reversed(good)})
    without_reasoning = json.dumps({key: value for key, value in good.items() if key != "reasoning"})
    extra_field = json.dumps({**good, "confidence": 1})
    for accepts in (
        lambda text: xgrammar_accepts(xgrammar_compiler, schema, text),
        lambda text: llguidance_accepts(llguidance_tokenizer, schema, text),
    ):
        assert accepts(reasoning_first)
        assert not accepts(answer_first)
        assert not accepts(without_reasoning)
        assert not accepts(extra_field)
    assert parse_structured(reasoning_first, answer_type)[1] is None  # and it validates locally


def test_a_point_of_three_numbers_is_refused_by_the_grammar(xgrammar_compiler, llguidance_tokenizer):
    schema = wire_schema(WaypointsAnswer)
    text = json.dumps({"reasoning": "r", "waypoints": [[1, 2, 3]]})
    assert not xgrammar_accepts(xgrammar_compiler, schema, text)
    assert not llguidance_accepts(llguidance_tokenizer, schema, text)


def test_limits_stay_in_local_validation():
    too_many = {"reasoning": "", "waypoints": [[1, 1]] * 201}
    assert "List should have at most 200 items" in parse_structured(json.dumps(too_many), WaypointsAnswer)[1]
    too_long = {"reasoning": "", "stl": "x" * 8001}
    assert "String should have at most 8000 characters" in parse_structured(json.dumps(too_long), StlAnswer)[1]
    # Text mode may leave the reasoning out of the JSON (it is the prose before it): still valid locally.
    assert parse_structured('{"times": [1.5]}', TimesAnswer)[0].times == [1.5]


def test_an_over_long_reasoning_is_cut_and_says_so_instead_of_refusing_a_right_answer():
    reply = json.dumps({"reasoning": "because " * 10_000, "waypoints": [[3.5, 4.5]]})
    parsed, error = parse_structured(reply, WaypointsAnswer)
    assert error is None and parsed.waypoints == [(3.5, 4.5)]
    assert parsed.reasoning.startswith("because because")
    assert parsed.reasoning.endswith("[reasoning truncated: 80,000 characters, the first 40,000 kept]")
    assert len(parsed.reasoning) < 40_100


def test_response_format_sends_the_wire_schema_strict_unless_told_otherwise():
    strict = response_format("json_schema", WaypointsAnswer)
    assert strict == {"type": "json_schema", "json_schema": {
        "name": "WaypointsAnswer", "schema": wire_schema(WaypointsAnswer), "strict": True,
    }}
    assert response_format("json_schema", WaypointsAnswer, strict=False)["json_schema"]["strict"] is False
    assert response_format("json_object", WaypointsAnswer) == {"type": "json_object"}
    assert response_format("text", WaypointsAnswer) is None


def test_the_wire_schema_is_built_once_per_type():
    assert wire_schema(WaypointsAnswer) is wire_schema(WaypointsAnswer)
    assert response_format("json_schema", WaypointsAnswer)["json_schema"]["schema"] is wire_schema(WaypointsAnswer)


@pytest.mark.parametrize("mode, asks", [
    ("json_object", "its reasoning field first: write your reasoning, then the answer fields."),
    ("text", "Reason step by step in plain text first, then end your reply with the answer as one ```json block"),
])
def test_instructions_without_a_schema_on_the_wire_ask_for_reasoning_first_and_quote_the_wire_schema(mode, asks):
    instruction = schema_instruction(WaypointsAnswer, mode)
    assert asks in instruction
    assert instruction.endswith(json.dumps(wire_schema(WaypointsAnswer), separators=(",", ":")))
    assert "maxLength" not in instruction and '"default"' not in instruction


class Article(BaseModel):
    """Fields named like the keywords the wire schema leaves out are still fields."""

    title: str
    default: int = 0
    pattern: list[tuple[int, int]] = []


def test_properties_named_like_dropped_keywords_are_kept():
    schema = wire_schema(Article)
    assert schema["required"] == ["title", "default", "pattern"]
    assert schema["properties"]["pattern"]["items"] == {
        "type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2,
    }
    assert openai_strict_problems(schema) == []


class Mixed(BaseModel):
    pair: tuple[int, str]


def test_a_tuple_of_mixed_types_is_refused_rather_than_sent_wrong():
    with pytest.raises(TypeError, match="mixed item types"):
        wire_schema(Mixed)
