"""The numbers of a config entry, checked before ``sb3-eil train`` creates anything.

Each rule takes a value as YAML read it and returns it as the algorithm takes it (``64.0``
becomes ``64``), or raises ``ValueError`` saying what is wrong and what to write; the config
reader (:mod:`sb3_eil.config`) adds where the value was written. The algorithms' constructors
may check some of the same things: this module covers the YAML path on its own, before a run
folder exists.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from numbers import Integral, Real
from typing import Any

#: One rule: ``(key, value) -> value as the algorithm takes it``, or ``ValueError``.
Rule = Callable[[str, Any], Any]


def _is_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def not_a_number(key: str, value: Any, expected: str) -> ValueError:
    """The error for ``value`` where ``expected`` belongs. A string that reads as a number gets how
    to write it: PyYAML (YAML 1.1) reads ``1e-3`` as a string, a float needs a dot and a signed
    exponent (``1.0e-3``); any other such string was quoted."""
    message = f"{key} must be {expected}, got {value!r}"
    if isinstance(value, str):
        try:
            parsed = float(value)
        except ValueError:
            parsed = math.nan
        if math.isfinite(parsed):
            mantissa, _, exponent = value.strip().lower().partition("e")
            if exponent:
                written = (mantissa if "." in mantissa else f"{mantissa}.0") + "e"
                written += exponent if exponent[0] in "+-" else f"+{exponent}"
                message += f", a string: YAML reads {value} as a string (a float needs a dot and a signed exponent): write {written}"
            else:
                message += f", a string: write {value.strip()} without quotes"
    return ValueError(message)


def integer(minimum: int, *, also: tuple[int, ...] = (), optional: bool = False) -> Rule:
    """A whole number ``>= minimum`` (or one of ``also``; ``None`` too if ``optional``)."""
    expected = f"an integer >= {minimum}" + "".join(f" or {value}" for value in also)
    expected += " or null" if optional else ""

    def check(key: str, value: Any) -> Any:
        if value is None and optional:
            return None
        if not _is_number(value) or not math.isfinite(value) or value != int(value):
            raise not_a_number(key, value, expected)
        if value < minimum and value not in also:
            raise ValueError(f"{key} must be {expected}, got {value!r}")
        return int(value)

    return check


def number(
    minimum: float | None = None, *, finite: bool = True, maximum: float | None = None, optional: bool = False
) -> Rule:
    """A number in ``[minimum, maximum]``, finite unless ``finite=False``, never NaN (``None`` too if ``optional``)."""
    bounds = [f">= {minimum}"] if minimum is not None else []
    bounds += [f"<= {maximum}"] if maximum is not None else []
    expected = ("a finite number" if finite else "a number (.inf and -.inf allowed)") + (
        f" {' and '.join(bounds)}" if bounds else ""
    )
    expected += " or null" if optional else ""

    def check(key: str, value: Any) -> Any:
        if value is None and optional:
            return None
        if not _is_number(value) or math.isnan(value) or (finite and math.isinf(value)):
            raise not_a_number(key, value, expected)
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise ValueError(f"{key} must be {expected}, got {value!r}")
        return value

    return check


def alpha(key: str, value: Any) -> Any:
    """``alpha_l`` / ``alpha_e``: an integer ``>= 0`` counts steps, a float in ``[0, 1]`` is a fraction."""
    expected = "an integer >= 0 (steps) or a float in [0, 1] (a fraction of the segment)"
    if not _is_number(value) or not math.isfinite(value):
        raise not_a_number(key, value, expected)
    if (isinstance(value, Integral) and value < 0) or (not isinstance(value, Integral) and not 0.0 <= value <= 1.0):
        raise ValueError(f"{key} must be {expected}, got {value!r}")
    return value


def train_freq(key: str, value: Any) -> Any:
    """``train_freq``: closed episodes per iteration (``>= 1``), or ``[n, episode]`` / ``[n, step]``."""
    count = integer(1)
    if isinstance(value, list | tuple):
        if len(value) != 2 or value[1] not in ("episode", "step"):
            raise ValueError(f"{key} must be an integer >= 1 or [n, episode] / [n, step], got {value!r}")
        return (count(key, value[0]), value[1])
    return count(key, value)


def learning_rate(key: str, value: Any) -> Any:
    """A finite number ``> 0``, or ``lin_<number>`` (linear decay from it to 0), returned as written."""
    expected = "a finite number > 0 or lin_<number> (linear decay to 0)"
    start = value
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            raise ValueError(f"{key} must be {expected}, got {value!r}") from None
    if not _is_number(start) or not math.isfinite(start):
        raise not_a_number(key, value, expected)
    if start <= 0:
        raise ValueError(f"{key} must be {expected}, got {value!r}")
    return value


#: The rules by key: the algorithms' numbers (an entry's top level) and the gate's
#: (:data:`GATE_NUMBERS`, keyword arguments of a wrapper, where +-inf means never / always).
RULES: dict[str, Rule] = {
    "n_timesteps": integer(1),
    "n_envs": integer(1),
    "batch_size": integer(1),
    "gradient_steps": integer(1, also=(-1,)),
    "n_epochs": integer(1, optional=True),
    "train_freq": train_freq,
    "n_demo_episodes": integer(0),
    "validation_set": integer(0, optional=True),
    "margin": number(0),
    "l2": number(0),
    "lam": number(0),
    "bound": number(),
    "alpha_l": alpha,
    "alpha_e": alpha,
    "p": number(0, maximum=1),
    "learning_rate": learning_rate,
    "threshold": number(finite=False, optional=True),
    "release": number(finite=False, optional=True),
}


#: The keys of an ``env_wrapper``'s keyword arguments checked by :data:`RULES` (the threshold gate's).
GATE_NUMBERS = ("threshold", "release")


def find_nan(value: Any, path: tuple[Any, ...] = ()) -> tuple[Any, ...] | None:
    """The path of the first NaN in ``value`` (mappings and lists are searched), or ``None``."""
    if isinstance(value, float) and math.isnan(value):
        return path
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list | tuple) else ()
    for key, item in items:
        found = find_nan(item, (*path, key))
        if found is not None:
            return found
    return None
