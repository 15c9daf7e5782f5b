"""The value rules of a config entry, applied to values as YAML read them.

The rules themselves are the algorithms' own (:data:`sb3_eil.common.checks.RULES`), which the
constructors call too. This module adds what only a file needs. It names the keys only a config
has (``n_timesteps``, ``n_envs``) and the gate's numbers. It reads ``lin_<number>`` learning
rates. And it says how to write a string YAML misread (``1e-3``, ``'64'``, ``'false'``).

Each rule returns the value as the algorithm takes it (``64.0`` becomes ``64``), or raises
``ValueError``. The reader (:mod:`sb3_eil.config.reader`) adds where the value was written.
"""

from __future__ import annotations

import math
from typing import Any

from sb3_eil.common import checks
from sb3_eil.common.checks import Rule, integer, number

__all__ = ["GATE_NUMBERS", "RULES", "find_nan", "learning_rate", "not_a_number", "yaml_rule"]

#: What YAML 1.1 reads as a boolean, and as which (a string of one of these was quoted).
_BOOLEANS = {word: True for word in ("true", "yes", "on", "y")} | {word: False for word in ("false", "no", "off", "n")}


def not_a_number(key: str, value: Any, expected: str) -> ValueError:
    """The error for ``value`` where ``expected`` belongs, with how to write a number-like string.

    PyYAML (YAML 1.1) reads ``1e-3`` as a string: a float needs a dot and a signed exponent
    (``1.0e-3``). Any other such string was quoted.

    :param key: the key, for the message
    :param value: the value as YAML read it
    :param expected: what the key takes
    """
    return ValueError(f"{key} must be {expected}, got {value!r}{_how_to_write(value)}")


def _how_to_write(value: Any) -> str:
    """How to write a string that looks like a number or a boolean."""
    if not isinstance(value, str):
        return ""
    if value.strip().lower() in _BOOLEANS:
        return f", a string: write {str(_BOOLEANS[value.strip().lower()]).lower()} without quotes"
    try:
        parsed = float(value)
    except ValueError:
        return ""
    if not math.isfinite(parsed):
        return ""
    mantissa, _, exponent = value.strip().lower().partition("e")
    if exponent:
        written = (mantissa if "." in mantissa else f"{mantissa}.0") + "e"
        written += exponent if exponent[0] in "+-" else f"+{exponent}"
        return (
            f", a string: YAML reads {value} as a string (a float needs a dot and a signed exponent): write {written}"
        )
    return f", a string: write {value.strip()} without quotes"


def yaml_rule(rule: Rule) -> Rule:
    """``rule`` on a value as YAML read it: a refusal is one ``ValueError``, with how to write it.

    :param rule: a rule of :data:`sb3_eil.common.checks.RULES`
    """

    def check(key: str, value: Any) -> Any:
        try:
            return rule(key, value)
        except (TypeError, ValueError) as error:
            message, hint = str(error), _how_to_write(value)
            if hint:  # the string's hint takes the place of the rule's fix
                message = message.partition(f"got {value!r}")[0] + f"got {value!r}{hint}"
            raise ValueError(message) from None

    return check


def learning_rate(key: str, value: Any) -> Any:
    """A finite number ``> 0``, or ``lin_<number>`` (linear decay from it to 0), returned as written.

    :param key: the key, for the message
    :param value: the value as YAML read it
    """
    expected = "a finite number > 0 or lin_<number> (linear decay to 0)"
    start = value
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            raise ValueError(f"{key} must be {expected}, got {value!r}") from None
    if callable(start) or not checks.is_real(start):
        raise not_a_number(key, value, expected)
    try:
        checks.learning_rate(key, start)
    except ValueError as error:
        fix = str(error).partition(f"got {start!r}")[2]
        raise ValueError(f"{key} must be {expected}, got {value!r}{fix}") from None
    return value


#: The rules by key: the algorithms' hyperparameters, the run's numbers, and the gate's
#: (:data:`GATE_NUMBERS`, where +-inf means never / always).
RULES: dict[str, Rule] = {
    **{key: yaml_rule(rule) for key, rule in checks.RULES.items()},
    "learning_rate": learning_rate,
    "n_timesteps": yaml_rule(integer(1)),
    "n_envs": yaml_rule(integer(1)),
    "threshold": yaml_rule(number(finite=False, optional=True)),
    "release": yaml_rule(number(finite=False, optional=True)),
}


#: The keys of an ``env_wrapper``'s keyword arguments checked by :data:`RULES` (the threshold gate's).
GATE_NUMBERS = ("threshold", "release")


def find_nan(value: Any, path: tuple[Any, ...] = ()) -> tuple[Any, ...] | None:
    """The path of the first NaN in ``value`` (mappings and lists are searched), or ``None``.

    :param value: a value of an entry
    :param path: where ``value`` sits in the entry
    """
    if isinstance(value, float) and math.isnan(value):
        return path
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list | tuple) else ()
    for key, item in items:
        found = find_nan(item, (*path, key))
        if found is not None:
            return found
    return None
