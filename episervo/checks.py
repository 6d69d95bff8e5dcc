"""Boundary validation helpers (``check_*``): raise :class:`InputError` naming what was expected.

Validate once where data enters (a public function, a decoded message); hot loops then take the
returned, already-checked arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InputError


def _describe(x: Any) -> str:
    if isinstance(x, np.ndarray):
        return f"array of shape {x.shape} and dtype {x.dtype}"
    return f"{type(x).__name__} {x!r}"[:120]


def check_array(x: Any, name: str, cols: int, *, allow_nan: bool = False) -> np.ndarray:
    """Return ``x`` as a float64 (N, cols) array; a single row of length ``cols`` becomes (1, cols).

    Raises InputError if the shape is not (N, cols) or (cols,), if it is not numeric, or (unless
    ``allow_nan``) if any value is NaN or infinite.
    """
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(name, f"a numeric (N, {cols}) array", _describe(x)) from None
    if a.ndim == 1 and a.shape[0] == cols:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != cols:
        raise InputError(name, f"shape (N, {cols})", f"shape {a.shape}")
    if not allow_nan and not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(a), axis=1)))
        raise InputError(name, "finite values", f"{bad} row(s) with NaN or inf")
    return a


def check_points3(x: Any, name: str = "points", *, allow_nan: bool = False) -> np.ndarray:
    """(N, 3) float64 points (metres or unit directions, per the caller's docstring)."""
    return check_array(x, name, 3, allow_nan=allow_nan)


def check_pixels(x: Any, name: str = "pixels", *, allow_nan: bool = False) -> np.ndarray:
    """(N, 2) float64 pixel coordinates (u right, v down, pixels)."""
    return check_array(x, name, 2, allow_nan=allow_nan)


def check_same_length(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    if a.shape[0] != b.shape[0]:
        raise InputError(
            f"{name_a}/{name_b}", "the same number of rows", f"{a.shape[0]} and {b.shape[0]}"
        )


def check_positive(x: Any, name: str) -> float:
    """A finite, strictly positive scalar."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(name, "a positive number", _describe(x)) from None
    if not np.isfinite(v) or v <= 0.0:
        raise InputError(name, "a finite number > 0", v)
    return v


def check_matrix(x: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise InputError(name, f"shape {shape}", f"shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(name, "finite values", "NaN or inf")
    return a
