"""Vectorised O(n) building blocks: sliding-window min/max and the until recurrence.

No Python loop runs per sample: narrow windows use doubling (at most 7 passes: O(n)), wide ones
the van Herk / Gil-Werman block trick (two accumulations over blocks of the window's length), and `until` is a work-efficient parallel scan
whose passes halve in length (total work O(n), about log2(n) numpy passes).
"""

from __future__ import annotations

import numpy as np

__all__ = ["shift", "sliding", "suffix", "until_bounded", "until_unbounded"]

_INF = np.inf


# Up to this width a window is reduced by doubling (log2(width) <= 7 whole-array passes of the binary,
# SIMD ufunc), which beats the two element-by-element accumulations of van Herk's method.
_DOUBLING_MAX_WIDTH = 128


def _doubling(values: np.ndarray, width: int, ufunc: np.ufunc, pad: float) -> np.ndarray:
    """out[i] = reduction of values[i .. i+width-1], cut at the end (sparse-table doubling)."""
    n = len(values)
    padded = np.full(n + width, pad)
    padded[:n] = values
    span = 1
    while span * 2 <= width:
        padded[:-span] = ufunc(padded[:-span], padded[span:])  # now covers [i, i + 2*span - 1]
        span *= 2
    # two overlapping spans cover [i, i + width - 1]
    covered: np.ndarray = ufunc(padded[:n], padded[width - span : width - span + n])
    return covered


def _pad_for(ufunc: np.ufunc) -> float:
    return _INF if ufunc is np.minimum else -_INF


def shift(values: np.ndarray, lag: int, fill: float) -> np.ndarray:
    """out[i] = values[i + lag], `fill` past the end."""
    n = len(values)
    out = np.full(n, fill)
    if lag < n:
        out[: n - lag] = values[lag:]
    return out


def suffix(values: np.ndarray, ufunc: np.ufunc) -> np.ndarray:
    """out[i] = ufunc-reduction of values[i:], e.g. min over the rest of the trace."""
    reduced: np.ndarray = ufunc.accumulate(values[::-1])[::-1]
    return reduced


def sliding(values: np.ndarray, lo: int, hi: int | None, ufunc: np.ufunc, held: bool = False) -> np.ndarray:
    """out[i] = reduction of values[i+lo .. i+hi] cut at the end of the trace.

    `hi=None` means to the end. An empty window (i + lo past the end) gives the reduction's identity:
    +inf for min (an `always` with nothing left to check), -inf for max. `held`: the values go on as
    their last one past the end instead, so no window is cut or empty.
    """
    n = len(values)
    pad = values[-1] if held else _pad_for(ufunc)
    if hi is None or hi >= n - 1:
        return shift(suffix(values, ufunc), lo, pad)
    width = hi - lo + 1
    if width == 1:
        return shift(values, lo, pad)
    if width <= _DOUBLING_MAX_WIDTH:
        return shift(_doubling(values, width, ufunc, pad), lo, pad)
    blocks = -(-(n + width - 1) // width)
    padded = np.full(blocks * width, pad)
    padded[:n] = values
    grid = padded.reshape(blocks, width)
    forward = ufunc.accumulate(grid, axis=1).ravel()
    backward = ufunc.accumulate(grid[:, ::-1], axis=1)[:, ::-1].ravel()
    window = ufunc(backward[:n], forward[width - 1 : width - 1 + n])
    return shift(window, lo, pad)


def _compose_suffixes(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Suffix compositions of f_i(u) = max(low_i, min(high_i, u)).

    The family is closed under composition: f1(f2(u)) = max(l1 | (h1 & l2), min(h1 & h2, u)) in the
    (max |, min &) lattice. Returns (L, H) with f_i o f_{i+1} o ... o f_{n-1} = max(L_i, min(H_i, u)).
    Pairs are combined, the half-length problem is solved, and odd positions are filled from it.
    """
    n = len(low)
    if n == 1:
        return low, high
    if n % 2:
        low = np.append(low, -_INF)  # the identity map, which changes no composition
        high = np.append(high, _INF)
    low_even, low_odd = low[0::2], low[1::2]
    high_even, high_odd = high[0::2], high[1::2]
    pair_low = np.maximum(low_even, np.minimum(high_even, low_odd))
    pair_high = np.minimum(high_even, high_odd)
    half_low, half_high = _compose_suffixes(pair_low, pair_high)
    next_low = np.append(half_low[1:], -_INF)
    next_high = np.append(half_high[1:], _INF)
    out_low = np.empty(len(low))
    out_high = np.empty(len(low))
    out_low[0::2] = half_low
    out_high[0::2] = half_high
    out_low[1::2] = np.maximum(low_odd, np.minimum(high_odd, next_low))
    out_high[1::2] = np.minimum(high_odd, next_high)
    return out_low[:n], out_high[:n]


def until_unbounded(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """out[i] = max over j >= i of min(right[j], min(left[i..j-1])).

    That is the backward recurrence out[i] = max(right[i], min(left[i], out[i+1])), out[n] = -inf,
    computed as a scan (applied to u = -inf, the composed map gives its L part).
    """
    return _compose_suffixes(right, left)[0]


def until_bounded(left: np.ndarray, right: np.ndarray, lo: int, hi: int | None, held: bool = False) -> np.ndarray:
    """out[i] = max over j in [i+lo, i+hi] of min(right[j], min(left[i..j-1])), -inf past the end.

    Split the left part at i+lo: min(left[i..i+lo-1]) does not depend on j; what remains is a
    window [0, hi-lo] until at i+lo, which equals min(unbounded until, max of right over the window)
    (a lattice identity: both sides agree on every threshold). `held`: left and right go on as their
    last values past the end (the unbounded until is the same either way: a later j adds nothing).
    """
    unbounded = until_unbounded(left, right)
    if hi is None:
        tail = unbounded
    else:
        tail = np.minimum(unbounded, sliding(right, 0, hi - lo, np.maximum, held))
    tail = shift(tail, lo, tail[-1] if held else -_INF)
    if lo == 0:
        return tail
    return np.minimum(sliding(left, 0, lo - 1, np.minimum, held), tail)
