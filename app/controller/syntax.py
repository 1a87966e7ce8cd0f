"""Syntax verification of a generated controller: it compiles and has the contract's shape.

The contract (also stated in prompts/controller.txt): a top-level class `Controller` with
`__init__(self, v_max, w_max, dt)` and `control(self, state, t, waypoints) -> (v, w)`, importing only
`math`. This check is the first filter that gives the LLM precise, line-numbered feedback; the sandbox
(seccomp, rlimits, bubblewrap) is the boundary behind it, but the filter holds on its own against the
known ways out of a controller's objects: the special names and attributes (`__loader__`, `__class__`,
...), the interpreter-internal attributes of frames and generators, and `str.format` templates whose
fields walk to attributes or items starting with `_` (`'{0.__func__.__globals__}'.format(f)`). A
template the filter cannot read (one built at run time) may not be formatted: `.format` and
`.format_map` are allowed on a string literal only.
"""

from __future__ import annotations

import _string  # type: ignore[import-not-found]  # CPython's private module (string.Formatter uses it) has no stub
import ast
import string
from collections.abc import Iterator
from dataclasses import dataclass

ALLOWED_IMPORTS = frozenset({"math"})
MAX_SOURCE_CHARS = 100_000
_FORBIDDEN_CALLS = frozenset(
    {"eval", "exec", "compile", "open", "input", "breakpoint", "globals", "locals", "vars", "getattr",
     "setattr", "delattr", "__import__", "memoryview"}
)
# Attributes of generators, coroutines, async generators, tracebacks, frames and code objects: the way
# from a controller's own objects to the driver's frames and their globals (os, ctypes).
_INTERNAL_ATTRIBUTE_PREFIXES = ("gi_", "cr_", "ag_", "tb_")
_INTERNAL_ATTRIBUTES = frozenset(
    {"f_back", "f_builtins", "f_code", "f_globals", "f_locals", "f_lasti", "f_lineno", "f_trace",
     "f_trace_lines", "f_trace_opcodes", "f_generator", "co_code", "co_consts", "co_names", "co_varnames"}
)
# str methods whose template walks attributes and items of their arguments (`{0.attr[key]}`)
_TEMPLATE_METHODS = frozenset({"format", "format_map"})
_CONTRACT_METHODS = {"__init__": ("v_max", "w_max", "dt"), "control": ("state", "t", "waypoints")}


@dataclass(frozen=True)
class SyntaxIssue:
    """One problem with the code, at a 1-based line (and column when known)."""

    line: int | None
    message: str
    column: int | None = None

    def __str__(self) -> str:
        where = f"line {self.line}" + (f", column {self.column}" if self.column else "") if self.line else "code"
        return f"{where}: {self.message}"


def syntax_verification(code: str, class_name: str = "Controller") -> list[SyntaxIssue]:
    """Every contract violation found in `code` (empty when it may go on to the sandbox)."""
    if len(code) > MAX_SOURCE_CHARS:
        return [SyntaxIssue(None, f"the code is {len(code)} characters long; the limit is {MAX_SOURCE_CHARS}")]
    try:
        tree = ast.parse(code, filename="controller.py")
    except SyntaxError as exc:
        text = f" in `{exc.text.strip()}`" if exc.text and exc.text.strip() else ""
        return [SyntaxIssue(exc.lineno, f"SyntaxError: {exc.msg}{text}", exc.offset)]
    issues = [issue for node in ast.walk(tree) for issue in _node_issues(node)]
    issues += _contract_issues(tree, class_name)
    return sorted(issues, key=lambda issue: (issue.line or 0, issue.column or 0))


def format_issues(issues: list[SyntaxIssue]) -> str:
    return "\n".join(f"- {issue}" for issue in issues)


def _node_issues(node: ast.AST) -> list[SyntaxIssue]:
    line, column = getattr(node, "lineno", None), getattr(node, "col_offset", None)
    if isinstance(node, ast.Import):
        return [
            SyntaxIssue(line, f"import of {alias.name!r} is not allowed (allowed: {', '.join(sorted(ALLOWED_IMPORTS))})")
            for alias in node.names
            if alias.name.split(".")[0] not in ALLOWED_IMPORTS
        ]
    if isinstance(node, ast.ImportFrom):
        module = node.module or ""
        if node.level or module.split(".")[0] not in ALLOWED_IMPORTS:
            return [SyntaxIssue(line, f"import from {'.' * node.level + module!r} is not allowed (allowed: math)")]
        return []
    if isinstance(node, ast.Attribute) and _is_special(node.attr):
        return [SyntaxIssue(line, f"access to the special attribute {node.attr!r} is not allowed", column)]
    if isinstance(node, ast.Attribute) and _is_internal(node.attr):
        return [SyntaxIssue(line, f"access to the interpreter-internal attribute {node.attr!r} is not allowed", column)]
    if isinstance(node, ast.MatchClass):  # `case C(gi_frame=f)` reads an attribute without a dot
        return [
            SyntaxIssue(line, f"matching on the attribute {name!r} is not allowed", column)
            for name in node.kwd_attrs
            if _is_internal(name) or _is_special(name)
        ]
    if isinstance(node, ast.Name) and (node.id in _FORBIDDEN_CALLS or _is_special(node.id)):
        # special names: `__loader__` and `__spec__` load any module (`__loader__.load_module('posix')`)
        return [SyntaxIssue(line, f"use of {node.id!r} is not allowed in a controller", column)]
    if isinstance(node, ast.Attribute) and node.attr in _TEMPLATE_METHODS and not _is_str_literal(node.value):
        return [SyntaxIssue(
            line, f"`.{node.attr}` is allowed on a string literal only (a template built at run time cannot be "
            "checked); use an f-string", column,
        )]
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [
            SyntaxIssue(line, f"the format field {{{field}}} walks to a name starting with '_', which is not allowed", column)
            for field in _private_format_fields(node.value)
        ]
    if isinstance(node, (ast.Global, ast.Nonlocal)):
        return [SyntaxIssue(line, "global/nonlocal state is not allowed; keep state on the controller instance")]
    return []


def _is_internal(attribute: str) -> bool:
    return attribute.startswith(_INTERNAL_ATTRIBUTE_PREFIXES) or attribute in _INTERNAL_ATTRIBUTES


def _is_special(name: str) -> bool:
    return name.startswith("__") and name.endswith("__")


def _is_str_literal(node: ast.expr) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, str)


def _private_format_fields(text: str) -> list[str]:
    """The fields of `text`, read as a `str.format` template, that reach an attribute or an item whose name
    starts with `_` (`{0.__class__}`, `{x[_secret]}`), nested fields of format specs included."""
    return [field for field in _format_fields(text) if _walks_private(field)]


def _format_fields(text: str) -> Iterator[str]:
    """Every field name `str.format` would look up in `text`, as far as `text` parses as a template (it
    formats the fields before a malformed part as well)."""
    if "{" not in text:
        return
    try:
        for _literal, field, spec, _conversion in string.Formatter().parse(text):
            if field is not None:
                yield field
            if spec:
                yield from _format_fields(spec)
    except ValueError:
        return


def _walks_private(field: str) -> bool:
    try:
        _first, rest = _string.formatter_field_name_split(field)
        keys = [key for _is_attribute, key in rest]
    except ValueError:  # not a valid field name: str.format refuses it before looking anything up
        return "._" in field or "[_" in field
    return any(isinstance(key, str) and key.startswith("_") for key in keys)


def _contract_issues(tree: ast.Module, class_name: str) -> list[SyntaxIssue]:
    classes = [node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == class_name]
    if not classes:
        return [SyntaxIssue(None, f"no top-level class named {class_name!r}; define `class {class_name}:`")]
    methods = {node.name: node for node in classes[-1].body if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))}
    issues = []
    for name, parameters in _CONTRACT_METHODS.items():
        method = methods.get(name)
        signature = f"def {name}(self, {', '.join(parameters)})"
        if method is None:
            issues.append(SyntaxIssue(classes[-1].lineno, f"class {class_name} has no method `{signature}`"))
            continue
        positional = [arg.arg for arg in method.args.posonlyargs + method.args.args]
        required = len(positional) - len(method.args.defaults)
        if method.args.vararg is None and len(positional) < 1 + len(parameters) or required > 1 + len(parameters):
            issues.append(
                SyntaxIssue(method.lineno, f"`{name}` takes ({', '.join(positional)}); the contract is `{signature}`")
            )
        if isinstance(method, ast.AsyncFunctionDef):
            issues.append(SyntaxIssue(method.lineno, f"`{name}` must not be async"))
    return issues
