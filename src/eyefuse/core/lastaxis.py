"""Reductions over a short last axis (a 2- or 3-vector, J cameras, a few entries).

numpy reduces a short last axis one row at a time: for a (1000, 2) array `np.all(x,
axis=-1)` or `np.linalg.norm(x, axis=-1)` cost 10-50 µs, ten times the arithmetic. The
functions below fold the last axis column by column instead, in the order numpy's own
reduction uses (left to right), so they give bit-identical results.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["all_last", "any_last", "max_last", "min_last", "norm_last"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def norm_last(x: FloatArray) -> FloatArray:
    """(...,) Euclidean norms of (..., n) vectors, as `np.linalg.norm(x, axis=-1)`."""
    total = x[..., 0] * x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i] * x[..., i]
    return np.sqrt(total)


def all_last(x: BoolArray) -> BoolArray:
    """(...,) `np.all(x, axis=-1)` for a boolean (..., n) array, n >= 1."""
    out = x[..., 0].copy()
    for i in range(1, x.shape[-1]):
        out &= x[..., i]
    return out


def any_last(x: BoolArray) -> BoolArray:
    """(...,) `np.any(x, axis=-1)` for a boolean (..., n) array, n >= 1."""
    out = x[..., 0].copy()
    for i in range(1, x.shape[-1]):
        out |= x[..., i]
    return out


def min_last(x: FloatArray) -> FloatArray:
    """(...,) `np.min(x, axis=-1)` (NaN propagates), n >= 1."""
    out = x[..., 0].copy()
    for i in range(1, x.shape[-1]):
        np.minimum(out, x[..., i], out=out)
    return out


def max_last(x: FloatArray) -> FloatArray:
    """(...,) `np.max(x, axis=-1)` (NaN propagates), n >= 1."""
    out = x[..., 0].copy()
    for i in range(1, x.shape[-1]):
        np.maximum(out, x[..., i], out=out)
    return out
