"""The allow-list of object names: what a name in a config may resolve to.

Names are ``package.module:attr`` or rl-zoo's ``package.module.attr``. A name resolves only to
the kind its key expects (:data:`KINDS`). That is a subclass of the kind's base class, or a
factory registered for the kind (:data:`FACTORIES`). The check runs before anything is called.
Every refusal is a :class:`ConfigError`.

This module imports only the standard library, so the tasks and the env factory may use it.
The kinds' base classes are named as strings and imported when a name is checked.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

#: ``package.module:attr`` (``attr`` may be dotted).
OBJECT_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
#: rl-zoo's dotted form, ``package.module.attr``.
DOTTED_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)+$")


class ConfigError(ValueError):
    """A hyperparameter file or override that cannot be used, with where and why."""


# -- kinds and their names -------------------------------------------------------------------------
@dataclass(frozen=True)
class Kind:
    """What a key's names may resolve to.

    :param description: the kind, for messages
    :param base: ``package.module:attr`` of the base class: its subclasses are of this kind;
        ``None``: functions defined in ``sb3_eil`` (``expert_obs``)
    """

    description: str
    base: str | None


#: The kind of object each key names: its base class's subclasses, or a factory of :data:`FACTORIES`.
KINDS: dict[str, Kind] = {
    "env_wrapper": Kind("a Gymnasium wrapper", "gymnasium:Wrapper"),
    "callback": Kind("an SB3 callback", "stable_baselines3.common.callbacks:BaseCallback"),
    "policy": Kind("an SB3 policy", "stable_baselines3.common.policies:BasePolicy"),
    "expert": Kind("an sb3_eil expert", "sb3_eil.experts:Expert"),
    "gate": Kind("an sb3_eil gate", "sb3_eil.wrappers.gates:Gate"),
    "expert_obs": Kind("a function defined in sb3_eil", None),
    "activation_fn": Kind("a torch module class", "torch.nn:Module"),
    "optimizer_class": Kind("a torch optimizer class", "torch.optim:Optimizer"),
    "features_extractor_class": Kind(
        "an SB3 features extractor class", "stable_baselines3.common.torch_layers:BaseFeaturesExtractor"
    ),
}
#: The functions registered as building an object of a kind; :func:`register_factory` adds one.
#: Any name of the same object is accepted (``sb3_eil.wrappers.intervention_wrapper``).
FACTORIES: dict[str, list[str]] = {
    "env_wrapper": ["sb3_eil.config.factory:intervention_wrapper"],
    "expert": [
        "sb3_eil.experts:make_expert",
        "sb3_eil.experts:DQNExpert.load",
        "sb3_eil.envs.driving:default_expert",
        "sb3_eil.envs.counter_example:counter_example_expert",
    ],
}
#: Keys whose string value names an object of their kind wherever they appear in an entry (in
#: ``policy_kwargs``, a wrapper's or a callback's keyword arguments, ...).
NESTED = ("expert", "gate", "expert_obs", "activation_fn", "optimizer_class", "features_extractor_class")


def register_factory(kind: str, name: str) -> None:
    """Accept ``name``, a function building an object of ``kind``, where a config names that kind.

    Call it in a module that ``sb3-eil train --gym-packages`` imports.

    :param kind: a key of :data:`KINDS` (``expert``, ``gate``, ``env_wrapper``, ``callback``, ...)
    :param name: the factory as ``package.module:attr``
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}: one of {', '.join(KINDS)}")
    if not OBJECT_NAME.match(name):
        raise ValueError(f"{name!r} is not an object name of the form package.module:attr")
    FACTORIES.setdefault(kind, []).append(name)


def import_object(name: str, dotted: bool = False) -> Any:
    """The object named ``package.module:attr``, imported (never called, never evaluated).

    Importing runs the module's top-level code. For a name from a file, use
    :func:`resolve_name`, which also checks the object's kind.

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
        raise ConfigError(
            f"{name!r}: cannot import module {module_name!r} ({error}){_off_path(module_name)}"
        ) from error
    for part in attribute.split("."):
        try:
            target = getattr(target, part)
        except AttributeError as error:
            raise ConfigError(f"{name!r}: {module_name!r} has no attribute {attribute!r}") from error
    return target


def _off_path(module: str) -> str:
    """A hint when the module lies in the working folder, which ``sb3-eil`` leaves off ``sys.path``."""
    top = module.partition(".")[0]
    here = os.path.realpath(os.getcwd())
    on_path = any(os.path.realpath(entry or os.curdir) == here for entry in sys.path)
    if on_path or not (os.path.isfile(f"{top}.py") or os.path.isdir(top)):
        return ""
    return f"; {top!r} is in the working folder, which sb3-eil leaves off sys.path: PYTHONPATH=. imports from it"


def _same(a: Any, b: Any) -> bool:
    # a classmethod is a new bound method at each access: compare what it binds
    if inspect.ismethod(a) and inspect.ismethod(b):
        return a.__func__ is b.__func__ and a.__self__ is b.__self__
    return a is b


def _in_sb3_eil(module: str) -> bool:
    return module == "sb3_eil" or module.startswith("sb3_eil.")


def _describe(target: Any) -> str:
    if inspect.ismodule(target):
        return f"the module {target.__name__}"
    if isinstance(target, type) or inspect.isroutine(target):
        what = "the class" if isinstance(target, type) else "the function"
        return f"{what} {getattr(target, '__module__', None) or '?'}.{getattr(target, '__qualname__', '?')}"
    return f"an object of type {type(target).__module__}.{type(target).__qualname__}"


def expected(kind: str) -> str:
    """What a name at a key of ``kind`` may resolve to, for messages."""
    spec = KINDS[kind]
    if spec.base is None:
        return f"{spec.description} (e.g. sb3_eil.envs.highway:kinematics_observation)"
    factories = FACTORIES.get(kind, [])
    alternatives = f" or a factory registered for it ({', '.join(factories)})" if factories else ""
    return f"a subclass of {spec.base.replace(':', '.')}{alternatives}"


def resolve_name(name: str, kind: str) -> Any:
    """The object ``name`` names, checked to be of ``kind`` (:data:`KINDS`) before it is ever called.

    :param name: ``package.module:attr`` or ``package.module.attr``
    :param kind: a key of :data:`KINDS`
    :raises ConfigError: when the name does not import or names something else
    """
    spec = KINDS[kind]
    if spec.base is None and not _in_sb3_eil(name.partition(":")[0]):  # not even imported
        raise ConfigError(f"{kind} {name!r} is not in sb3_eil: {kind} takes {expected(kind)}")
    target = import_object(name, dotted=True)
    if spec.base is None:
        accepted = inspect.isfunction(target) and _in_sb3_eil(target.__module__ or "")
    else:
        base = import_object(spec.base)
        accepted = (isinstance(target, type) and issubclass(target, base)) or any(
            _same(target, import_object(factory)) for factory in FACTORIES.get(kind, [])
        )
    if not accepted:
        raise ConfigError(
            f"{kind} {name!r} is {_describe(target)}, not {spec.description}: {kind} takes {expected(kind)}"
        )
    return target


# -- names inside an entry ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Located:
    """Where an entry's values were written, for messages.

    A path's origin is that of its longest prefix in ``origins``, else ``where``.

    :param where: the entry as a whole (``file [env id]``)
    :param origins: paths of values -> ``file:line:column`` or a command-line flag
    """

    where: str
    origins: Mapping[tuple[Any, ...], str]

    def origin(self, path: tuple[Any, ...]) -> str:
        """Where the value at ``path`` was written."""
        for end in range(len(path), 0, -1):
            if path[:end] in self.origins:
                return self.origins[path[:end]]
        return self.where

    def error(self, path: tuple[Any, ...], message: str) -> ConfigError:
        """A :class:`ConfigError` about the value at ``path``, prefixed with where it was written."""
        return ConfigError(f"{self.origin(path)}: {message}")

    def resolve(self, name: str, kind: str, path: tuple[Any, ...]) -> Any:
        """:func:`resolve_name`, its refusal prefixed with where ``path`` was written."""
        try:
            return resolve_name(name, kind)
        except ConfigError as error:
            raise self.error(path, str(error)) from error


def key_path(path: tuple[Any, ...]) -> str:
    """A path of an entry as a dotted key for messages (list indices and object names left out).

    :param path: keys and list indices, from the entry's top level
    """
    return ".".join(p for p in path if isinstance(p, str) and not (OBJECT_NAME.match(p) or DOTTED_NAME.match(p)))


def resolve_nested(value: Any, path: tuple[Any, ...], located: Located) -> Any:
    """``value`` with the names at the keys of :data:`NESTED` resolved, at any depth.

    A ``package.module:attr`` string at any other key is refused.

    :param value: a mapping, list or scalar of an entry (e.g. ``policy_kwargs``, a wrapper's arguments)
    :param path: where ``value`` sits in the entry (keys and list indices), for messages
    :param located: where the entry's values were written
    :raises ConfigError: for a name of the wrong kind or form, or a name at another key
    """
    if isinstance(value, dict):
        resolved = {}
        for key, item in value.items():
            if key in NESTED and isinstance(item, str):
                resolved[key] = _nested_name(item, key, (*path, key), located)
            else:
                resolved[key] = resolve_nested(item, (*path, key), located)
        return resolved
    if isinstance(value, list):
        return [resolve_nested(item, (*path, index), located) for index, item in enumerate(value)]
    if isinstance(value, str) and OBJECT_NAME.match(value):
        raise located.error(
            path,
            f"{key_path(path) or 'value'}: {value!r} looks like an object name, but names are read only for "
            f"env_wrapper, callback, policy and at the keys {', '.join(NESTED)}; nothing is imported for any other key",
        )
    return value


def _nested_name(name: str, key: str, path: tuple[Any, ...], located: Located) -> Any:
    if key == "expert" and name.endswith(".zip"):
        return name  # a DQN zip: DQNExpert.load, a registered expert factory, loads it
    if not (OBJECT_NAME.match(name) or DOTTED_NAME.match(name)):
        dqn = " or a DQN .zip path" if key == "expert" else ""
        what = f"{KINDS[key].description} ({expected(key)})"
        raise located.error(path, f"{key_path(path)} must name {what} as package.module:attr{dqn}, got {name!r}")
    return located.resolve(name, key, path)
