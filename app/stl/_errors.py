"""Errors of the STL engine.

    StlError
     +-- StlSyntaxError   the formula text is malformed (column and caret)
     +-- StlSignalError   a trace cannot be built or lacks a signal the formula reads
"""

from __future__ import annotations

__all__ = ["StlError", "StlSignalError", "StlSyntaxError"]


class StlError(Exception):
    """Base of every error the STL engine raises on bad input."""


class StlSyntaxError(StlError):
    """A formula does not parse. `.message` names the problem, `.column` (1-based) points at it."""

    def __init__(self, message: str, text: str, column: int) -> None:
        self.message = message
        self.text = text
        self.column = column
        super().__init__(str(self))

    def __str__(self) -> str:
        line = self.text.replace("\n", " ").replace("\t", " ")
        return f"{self.message} (column {self.column})\n  {line}\n  {' ' * (self.column - 1)}^"

    def __reduce__(self) -> tuple[type[StlSyntaxError], tuple[str, str, int]]:
        return (type(self), (self.message, self.text, self.column))


class StlSignalError(StlError, ValueError):
    """A trace is malformed (no samples, times not increasing, ...) or lacks a signal the formula reads."""
