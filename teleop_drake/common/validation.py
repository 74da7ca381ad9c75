"""Checks of configuration values, one place for all: each raises UserError naming the field and
the value (``haptics.max_force_N must be positive, got -1``)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from teleop_drake.common.errors import UserError


def is_number(value) -> bool:
    """Whether value is a finite real number (an int or a float, not a bool, not NaN or inf)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def require_positive(value, field: str) -> None:
    """Raises UserError unless value is a finite number > 0."""
    if not (is_number(value) and value > 0):
        raise UserError(f"{field} must be positive, got {value!r}")


def require_non_negative(value, field: str) -> None:
    """Raises UserError unless value is a finite number >= 0."""
    if not (is_number(value) and value >= 0):
        raise UserError(f"{field} must be a finite number >= 0, got {value!r}")


def require_positive_vector(values: Sequence, size: int, field: str) -> None:
    """Raises UserError unless values are `size` finite numbers > 0 (a positive definite diagonal)."""
    if len(values) != size or not all(is_number(v) and v > 0 for v in values):
        raise UserError(
            f"{field} must be {size} positive numbers (a positive definite diagonal gain), got {values!r}"
        )


def all_finite(values) -> bool:
    """Whether every entry of a small array (or sequence) of floats is finite: a sum of floats is
    finite when every term is, so one sum decides the usual case; only a sum that is not (an
    entry that is not, or finite entries that overflow together) is checked entry by entry."""
    items = values.ravel().tolist() if hasattr(values, "ravel") else list(values)
    if math.isfinite(sum(items)):
        return True
    return all(math.isfinite(x) for x in items)
