"""Structured output without a second LLM call: request formats, reasoning split, local JSON parsing.

What goes on the wire (`wire_schema`, `response_format`) is apart from what validates the reply: the
wire schema is the part every engine constrains decoding with (reasoning first and required, no
limits a grammar cannot hold); the caller's pydantic model keeps the limits and checks them locally.
Replies are parsed locally. A reply may reason first; its answer is the JSON it ends with (the last
fenced ```json block or top-level JSON value), validated with the caller's pydantic model. A broken
answer is reported with its JSON error and position, never replaced by a value found inside it.
"""

import ast
import functools
import json
import re
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ValidationError

from app.llm._settings import StructuredOutputMode

# Strongest first; a 400 on a request with a response_format moves one step down.
FALLBACK_ORDER: tuple[StructuredOutputMode, ...] = ("json_schema", "json_object", "text")
_MAX_ERROR_CHARS = 600

_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+-]*)[^\n]*\n(.*?)```", re.DOTALL)
_JSON_FENCES = ("", "json", "json5", "javascript", "python", "py")
_THINK_BLOCK = re.compile(r"<think>(.*?)(?:</think>|\Z)", re.DOTALL)
_TRAILING_COMMA = re.compile(r",\s*([}\]])")


# The wire schema leaves these to local validation. Grammar engines and OpenAI's strict mode choke on them:
# outlines-core builds no index in minutes for maxLength 40000, xgrammar's bounded strings refuse every
# escape (no line break in a reasoning), OpenAI's strict subset refuses default and the string limits.
_LOCAL_ONLY_KEYWORDS = frozenset(
    {"default", "title", "examples", "maxLength", "minLength", "pattern", "format", "uniqueItems"}
)
# A larger maxItems unrolls into that many optional repetitions in a grammar; the limit stays local.
_WIRE_MAX_ITEMS = 8
_SCHEMA_MAPS = ("properties", "$defs", "definitions")
_SCHEMA_LISTS = ("anyOf", "oneOf", "allOf")
_SCHEMA_VALUES = ("items", "additionalProperties", "not")


@functools.cache
def wire_schema(answer_type: type[BaseModel]) -> dict[str, Any]:
    """The JSON Schema sent to the endpoint for `answer_type`, apart from the model that validates the reply.

    Every object lists all its properties as required, `reasoning` first (llama.cpp and Ollama write
    required properties first, in order, so the model reasons before it answers), with
    `additionalProperties: false`; a point (a fixed-length tuple) is `{"type": "array", "items": ...,
    "minItems": n, "maxItems": n}` (no prefixItems); no `default`, no string limits, no large
    `maxItems`: OpenAI's strict subset, and what xgrammar, llguidance and llama.cpp compile quickly.
    Built once per type and shared between requests: read it, never change it.
    """
    return _wire(answer_type.model_json_schema())


def _wire(node: dict[str, Any]) -> dict[str, Any]:
    wire: dict[str, Any] = {}
    for key, value in node.items():
        if key in _LOCAL_ONLY_KEYWORDS:
            continue
        if key in _SCHEMA_MAPS:
            wire[key] = {name: _wire(schema) for name, schema in value.items()}
        elif key in _SCHEMA_LISTS:
            wire[key] = [_wire(schema) for schema in value]
        elif key in _SCHEMA_VALUES and isinstance(value, dict):
            wire[key] = _wire(value)
        else:
            wire[key] = value
    if "prefixItems" in wire:
        wire.update(_fixed_length_items(wire.pop("prefixItems")))
    if wire.get("maxItems", 0) > _WIRE_MAX_ITEMS:
        del wire["maxItems"]
    if "properties" in wire:
        properties = wire["properties"]
        order = sorted(properties, key=lambda name: name != "reasoning")  # stable: the others keep their order
        wire["properties"] = {name: properties[name] for name in order}
        wire["required"] = order
        wire["additionalProperties"] = False
    return wire


def _fixed_length_items(prefix_items: list[dict[str, Any]]) -> dict[str, Any]:
    """A tuple of one item type: one `items` schema and its length (prefixItems is outside OpenAI's subset
    and llama.cpp's converter)."""
    items = [_wire(item) for item in prefix_items]
    if any(item != items[0] for item in items):
        raise TypeError(f"a tuple of mixed item types has no wire schema without prefixItems: {items}")
    return {"items": items[0], "minItems": len(items), "maxItems": len(items)}


def response_format(
    mode: StructuredOutputMode, answer_type: type[BaseModel], strict: bool = True
) -> dict[str, Any] | None:
    """The `response_format` body field for a mode (None for plain text): in json_schema mode the wire
    schema of `answer_type`, `strict` where the endpoint takes it (OpenAI then decodes with the schema)."""
    if mode == "json_schema":
        return {
            "type": "json_schema",
            "json_schema": {
                # OpenAI accepts names matching [A-Za-z0-9_-]{1,64}; generic models are named "Plan[int]".
                "name": re.sub(r"[^A-Za-z0-9_-]", "_", answer_type.__name__)[:64],
                "schema": wire_schema(answer_type),
                "strict": strict,
            },
        }
    if mode == "json_object":
        return {"type": "json_object"}
    return None


@functools.cache
def schema_instruction(output_type: type[BaseModel], mode: StructuredOutputMode = "json_object") -> str:
    """The instruction added to the system message when the endpoint cannot take the schema itself.

    It quotes the wire schema. A schema with a `reasoning` property asks for reasoning first, then the
    answer: as the object's first field in json_object mode, as plain text before a final ```json
    block in text mode. It also satisfies OpenAI's rule that json_object requests mention JSON in the
    messages.
    """
    schema = json.dumps(wire_schema(output_type), separators=(",", ":"))
    if "reasoning" not in output_type.model_fields:
        return f"Answer with one JSON value only, matching this JSON Schema: {schema}"
    if mode == "text":
        return (
            "Reason step by step in plain text first, then end your reply with the answer as one ```json block "
            f"matching this JSON Schema (its reasoning field may then be left out): {schema}"
        )
    return (
        "Answer with one JSON object matching this JSON Schema, its reasoning field first: write your "
        f"reasoning, then the answer fields. {schema}"
    )


def with_schema_instruction(
    messages: list[dict[str, str]], output_type: type[BaseModel], mode: StructuredOutputMode = "json_object"
) -> list[dict[str, str]]:
    """A copy of `messages` whose first system message ends with the schema instruction.

    Appended to the first system message rather than sent as a new one: some chat templates (Qwen's,
    for one) refuse a system message that is not first.
    """
    instruction = schema_instruction(output_type, mode)
    result = [dict(message) for message in messages]
    for message in result:
        if message.get("role") == "system":
            message["content"] = f"{message.get('content', '')}\n\n{instruction}".lstrip()
            return result
    return [{"role": "system", "content": instruction}, *result]


def split_reasoning(message: dict[str, Any]) -> tuple[str, str | None]:
    """(content, reasoning) from a chat-completion message.

    Reasoning comes as `reasoning_content` (DeepSeek, llama.cpp), `reasoning` (vLLM, Ollama) or inline
    `<think>...</think>` (Qwen3), sometimes without the opening tag; inline blocks are removed from the
    content. An unclosed `<think>` (a reply cut off at max_tokens) is all reasoning.
    """
    content = _text_of(message.get("content"))
    parts = [text for key in ("reasoning_content", "reasoning") if (text := _text_of(message.get(key)))]
    if "</think>" in content and "<think>" not in content.split("</think>", 1)[0]:
        head, content = content.split("</think>", 1)
        parts.append(head)
    for match in _THINK_BLOCK.finditer(content):
        parts.append(match.group(1))
    content = _THINK_BLOCK.sub("", content)
    # dict.fromkeys: some vLLM versions send the same text as both `reasoning` and `reasoning_content`.
    reasoning = "\n\n".join(dict.fromkeys(part.strip() for part in parts if part.strip()))
    return content.strip(), reasoning or None


def _text_of(value: Any) -> str:
    """Message content is a string, null, or (some providers) a list of typed parts."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return "".join(part.get("text", "") if isinstance(part, dict) else str(part) for part in value)
    return str(value)


@dataclass(frozen=True)
class Answer:
    """The JSON answer located in a reply: its text span, its value (None when it does not decode) and, for
    one that does not decode, the decode error with its line and column in the reply."""

    start: int
    end: int
    value: Any = None
    decode_error: str | None = None

    def prose(self, text: str) -> str:
        """The reply without the answer: the reasoning a text-mode reply writes before its JSON."""
        return (text[: self.start] + text[self.end :]).strip()


def _top_level_spans(text: str) -> list[tuple[int, int, bool]]:
    """Top-level bracketed spans `{...}` / `[...]` of `text`, as (start, end, balanced).

    Strings are skipped, so brackets inside them do not count. An unbalanced span (a missing or wrong
    closing bracket) runs to the mismatch or the end of the text: what is inside it is part of a broken
    answer, never an answer of its own.
    """
    spans: list[tuple[int, int, bool]] = []
    stack: list[str] = []
    start = 0
    in_string: str | None = None
    escaped = False
    for index, char in enumerate(text):
        if in_string is not None:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == in_string:
                in_string = None
            continue
        if char in "{[":
            if not stack:
                start = index
            stack.append("}" if char == "{" else "]")
        elif char in "}]" and stack:
            if char != stack.pop():
                spans.append((start, index + 1, False))
                stack.clear()
            elif not stack:
                spans.append((start, index + 1, True))
        elif char in "\"'" and stack:
            in_string = char
    if stack:
        spans.append((start, len(text), False))
    return spans


def _decode(text: str, offset: int, whole: str) -> tuple[Any, str | None]:
    """(value, None) for JSON text (trailing commas and Python literals repaired), else (None, the decode
    error with its line and column in `whole`, the reply `text` was taken from at `offset`)."""
    try:
        return json.loads(text), None
    except json.JSONDecodeError as exc:
        error = exc
    except ValueError as exc:  # Python refuses integers of more than 4,300 digits
        return None, f"a number in it is far too long ({exc.args[0].split(':')[0]}); write plain decimal numbers"
    repaired = _TRAILING_COMMA.sub(r"\1", text)
    if repaired != text:
        try:
            return json.loads(repaired), None
        except ValueError:
            pass
    try:
        value = ast.literal_eval(text)  # a Python literal ({'waypoints': [(1, 2)]}): the meaning is clear
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        pass
    else:
        if isinstance(value, (dict, list, tuple)):
            return value, None
    position = offset + error.pos
    line = whole.count("\n", 0, position) + 1
    column = position - (whole.rfind("\n", 0, position) + 1) + 1
    return None, f"{error.msg} (line {line}, column {column}, char {position}): {_excerpt(whole, position)}"


def _excerpt(text: str, position: int, width: int = 40) -> str:
    """The reply around `position`, the error's place marked with <<HERE>>."""
    before = text[max(0, position - width) : position]
    after = text[position : position + width // 2]
    lead = "..." if position > width else ""
    tail = "..." if position + width // 2 < len(text) else ""
    return json.dumps(f"{lead}{before}<<HERE>>{after}{tail}")


def locate_answer(text: str) -> Answer | None:
    """The reply's answer: the JSON it ends with (a fenced ```json block or a bare value), else None.

    A reply reasons first and answers last, so the last fenced block or top-level JSON value is the
    answer and earlier ones are part of the reasoning. Nothing nested inside a broken value is taken
    for the answer.
    """
    fences = [
        (match.start(), match.end(), match.start(2), match.group(2))
        for match in _FENCE.finditer(text)
        if match.group(1).lower() in _JSON_FENCES
    ]
    candidates: list[tuple[int, int, int, str]] = list(fences)
    whole = text.strip()
    for start, end, _ in _top_level_spans(text):
        # Inside prose only an object is an answer: a bare [..] there is part of the reasoning ("[0, 10] s").
        if text[start] == "[" and text[start:end] != whole:
            continue
        if not any(f_start <= start < f_end for f_start, f_end, _, _ in fences):
            candidates.append((start, end, start, text[start:end]))
    if not candidates:
        return None
    start, end, body_start, body = max(candidates, key=lambda item: item[1])
    stripped = body.strip()
    if not stripped:
        return Answer(start, end, None, "the ```json block is empty")
    value, error = _decode(stripped, body_start + body.index(stripped[0]), text)
    return Answer(start, end, value, error)


def _validate(value: Any, output_type: type[BaseModel]) -> BaseModel:
    try:
        return output_type.model_validate(value)
    except ValidationError:
        # A bare list for a model with one required field ({"waypoints": [...]} answered as [...]).
        required = [name for name, field in output_type.model_fields.items() if field.is_required()]
        if isinstance(value, (list, tuple)) and len(required) == 1:
            return output_type.model_validate({required[0]: value})
        raise


def _describe(error: ValidationError) -> str:
    lines = []
    for item in error.errors(include_url=False)[:5]:
        where = ".".join(str(part) for part in item["loc"]) or "the value"
        got = json.dumps(item.get("input"), default=str)
        got = got if len(got) <= 60 else got[:57] + "..."
        lines.append(f"{where}: {item['msg']} (got {got})")
    more = error.error_count() - len(lines)
    return "; ".join(lines) + (f"; and {more} more" if more > 0 else "")


def parse_structured(text: str, output_type: type[BaseModel]) -> tuple[BaseModel | None, str | None]:
    """(instance, None) if the reply's answer (`locate_answer`) validates as `output_type`, else (None, a
    short message written for the model: what was wrong, where, and what is expected)."""
    expected = f"one JSON value matching the {output_type.__name__} schema"
    answer = locate_answer(text)
    if answer is None:
        if not text.strip():
            return None, f"the reply is empty; expected {expected}"
        return None, f"the reply contains no JSON object or array; expected {expected}"
    if answer.decode_error is not None:
        return None, f"the JSON answer is not valid JSON: {answer.decode_error}; expected {expected}"[:_MAX_ERROR_CHARS]
    try:
        return _validate(answer.value, output_type), None
    except ValidationError as exc:
        return None, f"the JSON does not match {output_type.__name__}: {_describe(exc)}"[:_MAX_ERROR_CHARS]
