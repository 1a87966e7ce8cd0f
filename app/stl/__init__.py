"""The STL engine: syntax (AST), parser, robustness semantics, untimed variants, signals, explanations.

Depends on nothing else of ours. Parse once, evaluate on any signal:

    >>> f = parse("always[0, 2] (x > 1) and eventually (y < 0)")
    >>> robustness(f, Signal.from_samples([0, 1, 2], [2, 3, 4], [1, 0, -1]))
    1.0

Robustness is positive only when the signal satisfies the formula; rho = 0 counts as satisfied.
A verdict on a plan judges the robot that stays at its final pose: `hold_to_horizon(formula, signal)`
first (the trace marked held and extended as far as the formula looks), then `robustness`.
Semantics and every decision that differs from rtamt are in docs/stl.md.
"""

from ._explain import Clause, Explanation, explain
from ._errors import StlError, StlSignalError, StlSyntaxError
from ._hold import MAX_HOLD_SAMPLES, held_end, hold, hold_to_horizon, horizon
from ._parser import parse
from ._robustness import robustness, robustness_signal
from ._signal import DEFAULT_MAX_STEP, MAX_SAMPLES, Signal
from ._syntax import (
    Always,
    And,
    BoolConst,
    DistancePredicate,
    Eventually,
    Formula,
    Iff,
    Implies,
    InRegion,
    Interval,
    LinearPredicate,
    Next,
    Not,
    Or,
    Until,
    Xor,
    map_children,
)
from ._syntax import to_text
from ._untimed import relax_untimed, to_nnf, untimed

__all__ = [
    "DEFAULT_MAX_STEP",
    "MAX_HOLD_SAMPLES",
    "MAX_SAMPLES",
    "Always",
    "And",
    "BoolConst",
    "Clause",
    "DistancePredicate",
    "Eventually",
    "Explanation",
    "Formula",
    "Iff",
    "Implies",
    "InRegion",
    "Interval",
    "LinearPredicate",
    "Next",
    "Not",
    "Or",
    "Signal",
    "StlError",
    "StlSignalError",
    "StlSyntaxError",
    "Until",
    "Xor",
    "explain",
    "held_end",
    "hold",
    "hold_to_horizon",
    "horizon",
    "map_children",
    "parse",
    "relax_untimed",
    "robustness",
    "robustness_signal",
    "to_nnf",
    "to_text",
    "untimed",
]
