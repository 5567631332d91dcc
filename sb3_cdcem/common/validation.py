"""Checks of constructor settings: each raises a ``ValueError`` that names the setting, the value and the fix.

Every algorithm checks every setting when it is built, with these helpers, so that a wrong value fails at
once with a message about the setting, not later inside torch.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None, fix: str = "") -> int:
    """Check an integer setting.

    :param name: the parameter's name
    :param value: its value
    :param minimum: smallest allowed value (None: no bound)
    :param maximum: largest allowed value (None: no bound)
    :param fix: how to fix a wrong value (appended to the message)
    :return: the value as an ``int``
    """
    bounds = _bounds_text(minimum, maximum, True, True)
    if not _is_int(value):
        raise ValueError(f"{name} must be an integer{bounds}, got {value!r} ({type(value).__name__}).{_fix(fix)}")
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ValueError(f"{name} must be an integer{bounds}, got {value}.{_fix(fix)}")
    return int(value)


def check_float(
    name: str,
    value: Any,
    minimum: float | None = None,
    maximum: float | None = None,
    min_inclusive: bool = True,
    max_inclusive: bool = True,
    fix: str = "",
) -> float:
    """Check a finite real setting (NaN and inf are refused).

    :param name: the parameter's name
    :param value: its value
    :param minimum: lower bound (None: none)
    :param maximum: upper bound (None: none)
    :param min_inclusive: whether the lower bound is allowed
    :param max_inclusive: whether the upper bound is allowed
    :param fix: how to fix a wrong value
    :return: the value as a ``float``
    """
    bounds = _bounds_text(minimum, maximum, min_inclusive, max_inclusive)
    if not _is_number(value):
        raise ValueError(f"{name} must be a finite number{bounds}, got {value!r} ({type(value).__name__}).{_fix(fix)}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number{bounds}, got {v}.{_fix(fix)}")
    low_bad = minimum is not None and (v < minimum if min_inclusive else v <= minimum)
    high_bad = maximum is not None and (v > maximum if max_inclusive else v >= maximum)
    if low_bad or high_bad:
        raise ValueError(f"{name} must be a finite number{bounds}, got {v}.{_fix(fix)}")
    return v


def check_positive(name: str, value: Any, fix: str = "") -> float:
    """Check a finite setting ``> 0`` (learning rates, gradient-norm bounds, temperatures).

    :param name: the parameter's name
    :param value: its value
    :param fix: how to fix a wrong value
    :return: the value as a ``float``
    """
    return check_float(name, value, 0.0, None, min_inclusive=False, fix=fix)


def check_choice(name: str, value: Any, choices: Iterable[Any], fix: str = "") -> Any:
    """Check an enum-like setting.

    :param name: the parameter's name
    :param value: its value
    :param choices: the allowed values
    :param fix: how to fix a wrong value
    :return: the value
    """
    allowed = tuple(choices)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}.{_fix(fix)}")
    return value


def check_bool(name: str, value: Any) -> bool:
    """Check a boolean setting.

    :param name: the parameter's name
    :param value: its value
    :return: the value
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r} ({type(value).__name__}).")
    return bool(value)


def _bounds_text(minimum: float | None, maximum: float | None, min_inclusive: bool, max_inclusive: bool) -> str:
    if minimum is not None and maximum is not None:
        return f" in {'[' if min_inclusive else '('}{minimum}, {maximum}{']' if max_inclusive else ')'}"
    if minimum is not None:
        return f" {'>=' if min_inclusive else '>'} {minimum}"
    if maximum is not None:
        return f" {'<=' if max_inclusive else '<'} {maximum}"
    return ""


def _fix(fix: str) -> str:
    return f" {fix}" if fix else ""
