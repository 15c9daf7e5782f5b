"""Safe reading of rl-zoo style hyperparameter files for ``sb3-eil train``.

A file maps env ids to entries (rl-baselines3-zoo's format)::

    sb3_eil/Hallway-v0:
      n_timesteps: 1500
      policy: ActionFeaturePolicy
      env_wrapper:
        - sb3_eil.wrappers.intervention_wrapper:
            expert: sb3_eil.envs.driving:default_expert
            threshold: 0.0
      alpha_l: 15

The rules, unlike rl_zoo3's own reader (which ``eval``s some strings):

- the file is read with ``yaml.safe_load``: no Python tags, and a file that does not parse is
  reported with its line and column; anchors and ``<<`` merge keys work (the safe loader
  resolves them), so entries that repeat another write ``<<: *name`` and their differences;
- objects are named, never evaluated: a string of the form ``package.module:attr`` (``attr`` may
  be dotted, ``DQNExpert.load``) is imported; ``env_wrapper`` and ``callback`` names may also
  use rl-zoo's dotted form ``package.module.attr``;
- every key must be a run key (:data:`RUN_KEYS`) or a keyword argument of the algorithm's
  constructor; unknown keys are rejected with the list of valid ones.
"""

from __future__ import annotations

import difflib
import importlib
import math
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import LinearSchedule

if TYPE_CHECKING:
    from sb3_eil.common.base import InterventionAlgorithm

#: The shipped hyperparameter files, package data (``<algo>.yml`` per algorithm, ``dqn_experts.yml``),
#: so an installed wheel has them; the source tree's ``zoo_configs`` is a symlink to this folder.
#: A path on disk (packages are installed unzipped), since rl_zoo3's ``-conf`` takes a file name.
CONFIG_DIR = Path(str(resources.files("sb3_eil").joinpath("zoo_configs")))
#: Keys of an entry that configure the run, not the algorithm.
RUN_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "env_wrapper", "callback")
#: Constructor arguments set from the command line, not from a file.
RESERVED = {
    "env": "--env",
    "seed": "--seed",
    "verbose": "--verbose",
    "device": "--device",
    "tensorboard_log": "--tensorboard-log",
}
#: ``package.module:attr`` (``attr`` may be dotted).
OBJECT_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
#: rl-zoo's dotted form, ``package.module.attr``: accepted for ``env_wrapper`` and ``callback``.
DOTTED_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)+$")


class ConfigError(ValueError):
    """A hyperparameter file or override that cannot be used, with where and why."""


def load_yaml(path: str | os.PathLike) -> Any:
    """Read a YAML file with the safe loader.

    :param path: the file
    :raises ConfigError: when it cannot be read or parsed (with the 1-based line and column)
    """
    try:
        with open(path, encoding="utf-8") as file:
            return yaml.safe_load(file)
    except OSError as error:
        raise ConfigError(f"cannot read {path}: {error.strerror or error}") from error
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        what = ": ".join(part for part in (error.context, error.problem) if part)
        if isinstance(error, yaml.constructor.ConstructorError):
            what += " (the file is read with YAML's safe loader: Python tags are refused)"
        raise ConfigError(f"{where}: the config file does not parse: {what}") from error
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: the config file does not parse: {error}") from error


def read_entry(path: str | os.PathLike, env_id: str) -> dict[str, Any]:
    """The entry of ``env_id`` in a hyperparameter file (or its ``default`` entry).

    :param path: an rl-zoo style YAML file
    :param env_id: the env id
    :raises ConfigError: when the file is not a mapping of entries or has none for ``env_id``
    """
    content = load_yaml(path)
    if not isinstance(content, dict):
        raise ConfigError(f"{path}: expected a mapping of env ids to hyperparameters, got {type(content).__name__}")
    key = env_id if env_id in content else "default" if "default" in content else None
    if key is None:
        known = ", ".join(map(str, content)) or "none"
        raise ConfigError(f"{path}: no entry for {env_id!r} (and no 'default' entry); entries: {known}")
    entry = content[key]
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise ConfigError(f"{path} [{key}]: expected a mapping of hyperparameters, got {type(entry).__name__}")
    return dict(entry)


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``key:value`` overrides (``-params``); values are read as YAML (``0.01``, ``[1, episode]``, ``{a: 1}``).

    :param items: the ``key:value`` strings
    :raises ConfigError: for an item without ``:`` or a value that does not parse
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, colon, text = item.partition(":")
        if not colon or not key:
            raise ConfigError(f"override {item!r} is not of the form key:value (e.g. learning_rate:0.01)")
        try:
            overrides[key] = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ConfigError(f"override {item!r}: the value does not parse as YAML: {error}") from error
    return overrides


def import_object(name: str, dotted: bool = False) -> Any:
    """The object named ``package.module:attr`` (imported, never evaluated).

    :param name: the name; ``attr`` may be dotted (``sb3_eil.experts:DQNExpert.load``)
    :param dotted: also accept rl-zoo's ``package.module.attr``
    :raises ConfigError: when the name is malformed or the import fails
    """
    if OBJECT_NAME.match(name):
        module_name, _, attribute = name.partition(":")
    elif dotted and DOTTED_NAME.match(name):
        module_name, _, attribute = name.rpartition(".")
    else:
        form = "package.module:attr or package.module.attr" if dotted else "package.module:attr"
        raise ConfigError(f"{name!r} is not an object name of the form {form}")
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigError(f"{name!r}: cannot import module {module_name!r} ({error})") from error
    for part in attribute.split("."):
        try:
            target = getattr(target, part)
        except AttributeError as error:
            raise ConfigError(f"{name!r}: {module_name!r} has no attribute {attribute!r}") from error
    return target


def resolve_names(value: Any) -> Any:
    """``value`` with every ``package.module:attr`` string, at any depth, replaced by the imported object."""
    if isinstance(value, str):
        return import_object(value) if OBJECT_NAME.match(value) else value
    if isinstance(value, dict):
        return {key: resolve_names(item) for key, item in value.items()}
    if isinstance(value, list):
        return [resolve_names(item) for item in value]
    return value


def named_objects(spec: Any, key: str) -> list[tuple[Any, dict[str, Any]]]:
    """The ``(object, kwargs)`` pairs of an rl-zoo ``env_wrapper`` / ``callback`` value.

    The value is a name, a ``{name: kwargs}`` mapping, or a list of those (rl-zoo's format).

    :param spec: the value
    :param key: its key, for messages
    """
    if spec is None:
        return []
    pairs = []
    for item in spec if isinstance(spec, list) else [spec]:
        if isinstance(item, dict):
            if len(item) != 1:
                raise ConfigError(f"{key}: each item is a name or {{name: kwargs}} with one name, got {item!r}")
            ((name, kwargs),) = item.items()
        else:
            name, kwargs = item, {}
        if not isinstance(name, str):
            raise ConfigError(f"{key}: expected an object name, got {name!r}")
        if not isinstance(kwargs, dict | None):
            raise ConfigError(f"{key}: the arguments of {name} must be a mapping, got {kwargs!r}")
        pairs.append((import_object(name, dotted=True), resolve_names(kwargs or {})))
    return pairs


def wrapper_chain(spec: Any) -> Callable[[gym.Env], gym.Env] | None:
    """One callable applying the ``env_wrapper`` list in order (``None`` without wrappers)."""
    wrappers = named_objects(spec, "env_wrapper")
    if not wrappers:
        return None

    def wrap(env: gym.Env) -> gym.Env:
        for wrapper, kwargs in wrappers:
            env = wrapper(env, **kwargs)
        return env

    return wrap


def make_callbacks(spec: Any) -> list[BaseCallback]:
    """The callbacks of a ``callback`` value, constructed with their arguments."""
    callbacks = []
    for factory, kwargs in named_objects(spec, "callback"):
        callback = factory(**kwargs)
        if not isinstance(callback, BaseCallback):
            raise ConfigError(f"callback: {factory!r} did not build an SB3 BaseCallback")
        callbacks.append(callback)
    return callbacks


@dataclass
class RunConfig:
    """An entry, split and checked.

    :param hyperparameters: the algorithm's keyword arguments, names imported
    :param n_timesteps: the env-step budget (``None``: the algorithm's default iterations)
    :param n_envs: parallel envs
    :param env_kwargs: keyword arguments of ``gym.make``
    :param env_wrapper: the ``env_wrapper`` value as written
    :param callback: the ``callback`` value as written
    :param record: the entry as written, with the overrides (plain YAML data)
    """

    hyperparameters: dict[str, Any]
    n_timesteps: int | None = None
    n_envs: int = 1
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    env_wrapper: Any = None
    callback: Any = None
    record: dict[str, Any] = field(default_factory=dict)


def valid_keys(algorithm: type[InterventionAlgorithm]) -> list[str]:
    """The keys an entry may have for ``algorithm``: its constructor's and :data:`RUN_KEYS`."""
    # imported here: sb3_eil.wrappers (which the base imports) imports this module for import_object
    from sb3_eil.common.base import _init_parameters

    names = {name for name in _init_parameters(algorithm) if not name.startswith("_")} - set(RESERVED)
    return sorted(names | set(RUN_KEYS))


def prepare(entry: dict[str, Any], algorithm: type[InterventionAlgorithm], where: str) -> RunConfig:
    """Check an entry against ``algorithm`` and resolve its values.

    :param entry: the entry with the overrides applied
    :param algorithm: the algorithm class
    :param where: the file and entry, for messages
    :raises ConfigError: for a reserved or unknown key, or a value of the wrong form
    """
    for key, flag in RESERVED.items():
        if key in entry:
            raise ConfigError(f"{where}: {key!r} is set on the command line ({flag}), not in the config")
    valid = valid_keys(algorithm)
    unknown = [key for key in entry if key not in valid]
    if unknown:
        hints = []
        for key in unknown:
            close = difflib.get_close_matches(str(key), valid, n=2)
            hints.append(f"{key!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""))
        raise ConfigError(
            f"{where}: unknown hyperparameter(s) for {algorithm.__name__}: {', '.join(hints)}; valid: {', '.join(valid)}"
        )
    run = RunConfig(hyperparameters={}, record=dict(entry))
    values = dict(entry)
    n_timesteps = values.pop("n_timesteps", None)
    if n_timesteps is not None:
        run.n_timesteps = _positive_int(n_timesteps, "n_timesteps", where)
    run.n_envs = _positive_int(values.pop("n_envs", 1), "n_envs", where)
    env_kwargs = values.pop("env_kwargs", None) or {}
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"{where}: env_kwargs must be a mapping, got {env_kwargs!r}")
    run.env_kwargs = resolve_names(env_kwargs)
    run.env_wrapper = values.pop("env_wrapper", None)
    run.callback = values.pop("callback", None)
    if "policy" in values:
        values["policy"] = _policy(values["policy"], algorithm, where)
    if isinstance(values.get("policy_kwargs"), str):
        raise ConfigError(
            f"{where}: policy_kwargs is a string ({values['policy_kwargs']!r}); sb3-eil train never evaluates "
            "code: write a mapping, with objects as package.module:attr (e.g. activation_fn: torch.nn:Tanh)"
        )
    if "learning_rate" in values:
        values["learning_rate"] = _learning_rate(values["learning_rate"], where)
    if isinstance(values.get("train_freq"), list):
        values["train_freq"] = tuple(values["train_freq"])
    run.hyperparameters = {key: value if key == "policy" else resolve_names(value) for key, value in values.items()}
    return run


def _positive_int(value: Any, key: str, where: str) -> int:
    number = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not number or value != int(value) or value < 1:
        raise ConfigError(f"{where}: {key} must be a positive integer, got {value!r}")
    return int(value)


def _policy(value: Any, algorithm: type[InterventionAlgorithm], where: str) -> Any:
    if not isinstance(value, str) or value in algorithm.policy_aliases:
        return value
    if OBJECT_NAME.match(value) or DOTTED_NAME.match(value):
        return import_object(value, dotted=True)
    raise ConfigError(
        f"{where}: policy {value!r} is neither one of {', '.join(algorithm.policy_aliases)} "
        "nor a class named package.module:attr"
    )


def _learning_rate(value: Any, where: str) -> float | LinearSchedule:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            return LinearSchedule(float(value[4:]), 0.0, 1.0)
        except ValueError:
            pass
    raise ConfigError(f"{where}: learning_rate must be a number or lin_<number> (linear decay to 0), got {value!r}")
