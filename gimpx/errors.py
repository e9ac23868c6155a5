"""Exceptions raised by gimpx. Every message names the problem and the fix."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

import numpy as np


class GimpxError(ValueError):
    """Invalid input or an unusable state, detected before anything is corrupted."""


class ConvergenceError(RuntimeError):
    """A load step did not converge after the allowed number of step cuts.

    Args:
        message: what failed.
        kind: how the attempt failed, for the driver's diagnosis: "singular" (the linear
            solve failed or returned NaN: a singular or indefinite tangent), "stagnated"
            (Newton ran out of iterations without reducing the residual), or None (anything
            else: too few iterations, a NaN in the material update, inverted points).
    """

    #: the failures that mean equilibrium was lost (under load control: collapse)
    LOSS_OF_EQUILIBRIUM = ("singular", "stagnated")

    def __init__(self, message: str = "", kind: str | None = None) -> None:
        super().__init__(message)
        self.kind = kind


def unknown_key_error(where: str, key: str, allowed: Iterable[str]) -> GimpxError:
    """A GimpxError for an unknown key, with a close-match suggestion."""
    allowed = sorted(str(a) for a in allowed)
    key = str(key)
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    return GimpxError(
        f"Unknown key '{key}' in {where}.{hint} Allowed keys: {', '.join(allowed)}."
    )


def as_float(value, what: str) -> float:
    """``value`` as a finite float, or a GimpxError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise GimpxError(f"{what} must be a number (got {value!r}).")
    if not np.isfinite(value):
        raise GimpxError(f"{what} must be finite (got {value!r}).")
    return float(value)


def as_int(value, what: str, minimum: int | None = None) -> int:
    """``value`` as an int (whole numbers only), or a GimpxError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise GimpxError(f"{what} must be a whole number (got {value!r}).")
    if not np.isfinite(value) or int(value) != value:
        raise GimpxError(f"{what} must be a whole number (got {value!r}).")
    if minimum is not None and value < minimum:
        raise GimpxError(f"{what} must be >= {minimum} (got {value!r}).")
    return int(value)


def as_vector(value, what: str, size: int | None = None) -> np.ndarray:
    """``value`` as a 1D array of finite floats (of ``size`` entries), or a GimpxError."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GimpxError(f"{what} must be a list of numbers (got {value!r}).") from None
    array = np.atleast_1d(array)
    if array.ndim != 1:
        raise GimpxError(f"{what} must be a flat list of numbers (got {value!r}).")
    if size is not None and array.size != size:
        raise GimpxError(f"{what} must have {size} entries (got {array.size}: {value!r}).")
    if not np.all(np.isfinite(array)):
        raise GimpxError(f"{what} must be finite (got {value!r}).")
    return array
