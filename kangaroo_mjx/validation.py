"""Checks of static configuration values, with errors that name the argument and its range.

Values known at trace time are checked; traced values (unknown until run time) cannot be
inspected under ``jit`` and are passed over, so the functions that take them clip them instead.
"""

from __future__ import annotations

import jax
import numpy as np


def concrete(x):
    """``x`` as a float numpy array, or None when it is traced (unknown until run time)."""
    try:
        return np.asarray(x, dtype=float)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def check_range(name: str, value, lo: float, hi: float, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "") -> None:
    """Raise ``ValueError`` naming ``name`` if a static ``value`` lies outside its range.

    Args:
      name: the argument's name, as the caller knows it.
      value: a scalar or array; None and traced values are not checked.
      lo, hi: the range's ends.
      lo_open, hi_open: exclude the end.
      unit: shown after the range in the message.

    Raises:
      ValueError: for a non-finite value or one outside the range.
    """
    arr = None if value is None else concrete(value)
    if arr is None:
        return
    bad = ~np.isfinite(arr)
    bad |= (arr <= lo) if lo_open else (arr < lo)
    bad |= (arr >= hi) if hi_open else (arr > hi)
    if np.any(bad):
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        shown = arr if arr.ndim == 0 else arr[bad]
        raise ValueError(f"{name} must lie in {lb}{lo}, {hi}{rb}{(' ' + unit) if unit else ''}, "
                         f"got {shown}")


def check_int(name: str, value, lo: int, hi: int) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a Python int in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {value!r}")


def check_choice(name: str, value, choices) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")


def check_bool(name: str, value) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a Python bool."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be a bool, got {value!r}")
