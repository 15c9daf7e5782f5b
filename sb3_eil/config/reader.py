"""The safe reader of rl-zoo style hyperparameter files, for ``sb3-eil train``.

A file maps env ids to entries (rl-baselines3-zoo's format)::

    sb3_eil/Hallway-v0:
      n_timesteps: 1500
      policy: ActionFeaturePolicy
      env_wrapper:
        - sb3_eil.wrappers.intervention_wrapper:
            expert: sb3_eil.envs.driving:default_expert
            threshold: 0.0
      alpha_l: 15

Unlike rl_zoo3's own reader, it evaluates nothing:

- YAML is read with PyYAML's safe loader: no Python tags. Anchors and ``<<`` merge keys work.
- The document is composed first and checked before any Python object is built. It is refused
  when its aliases expand it beyond :data:`MAX_NODES` nodes or :data:`MAX_ALIAS_DEPTH` levels
  (a "billion laughs" file), or when a mapping gives a key twice.
- Objects are named, never evaluated (:mod:`sb3_eil.config.names`). Names are read at
  ``env_wrapper``, ``callback`` and ``policy``, and at the keys of
  :data:`~sb3_eil.config.names.NESTED` at any depth. A ``package.module:attr`` string elsewhere
  is refused.
- Every key is a run key (:data:`RUN_KEYS`) or a keyword argument of the algorithm. Numbers
  follow their rules (:mod:`sb3_eil.config.rules`), and NaN is refused anywhere.
- Every refusal names the key and where it was written: the file's line and column, or the
  command-line flag.
"""

from __future__ import annotations

import difflib
import inspect
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import gymnasium as gym
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import LinearSchedule

from sb3_eil.common.checks import check_policy_kwargs, describe_unknown
from sb3_eil.config.names import DOTTED_NAME, OBJECT_NAME, ConfigError, Located, key_path, resolve_nested
from sb3_eil.config.rules import GATE_NUMBERS, RULES, find_nan

if TYPE_CHECKING:
    from sb3_eil.common.intervention_algorithm import InterventionAlgorithm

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
#: The most nodes a document may have once its aliases are expanded (the shipped files: a few
#: hundred), and the deepest chain of aliases within aliases (theirs: 1).
MAX_NODES = 10_000
MAX_ALIAS_DEPTH = 10
#: Where each value of an entry was written: its path of keys and list indices -> ``file:line:column``
#: (or the command-line flag that set it).
Origins = dict[tuple[Any, ...], str]


# -- reading YAML ------------------------------------------------------------------------------------
def _position(name: str, mark: yaml.Mark | None) -> str:
    return f"{name}:{mark.line + 1}:{mark.column + 1}" if mark is not None else name


def check_expansion(root: yaml.Node, name: str) -> None:
    """Refuse a document whose aliases expand it too far, nest too deep, or refer to themselves.

    The limits are :data:`MAX_NODES` and :data:`MAX_ALIAS_DEPTH`. Each node is visited once (an
    alias is its node met again), so the time grows with the file, not with its expansion.

    :param root: the composed document
    :param name: the file (or flag), for messages
    :raises ConfigError: naming the line and column of the node that expands too far
    """
    done: dict[int, tuple[int, int]] = {}  # node -> (nodes once expanded, alias depth)
    open_: set[int] = set()

    def visit(node: yaml.Node) -> tuple[int, int]:
        open_.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [child for pair in node.value for child in pair]
        else:
            children = []
        count, depth = 1, 0
        for child in children:
            if id(child) in open_:
                raise ConfigError(f"{_position(name, child.start_mark)}: an alias refers to itself (a recursive alias)")
            # met before: an alias (anchors come first in document order)
            child_count, child_depth = (
                (done[id(child)][0], done[id(child)][1] + 1) if id(child) in done else visit(child)
            )
            count, depth = count + child_count, max(depth, child_depth)
            if count > MAX_NODES:
                raise ConfigError(
                    f"{_position(name, node.start_mark)}: the aliases expand this value to more than {MAX_NODES:,} "
                    "nodes (a YAML alias bomb?); a config needs far fewer"
                )
            if depth > MAX_ALIAS_DEPTH:
                raise ConfigError(
                    f"{_position(name, node.start_mark)}: aliases nest more than {MAX_ALIAS_DEPTH} deep here "
                    "(a YAML alias bomb?); a config needs far fewer"
                )
        open_.discard(id(node))
        done[id(node)] = count, depth
        return count, depth

    visit(root)


def check_duplicate_keys(root: yaml.Node, name: str) -> None:
    """Refuse a mapping that gives one key twice (YAML keeps the last without a word).

    The mapping's own keys may override a ``<<`` merge key's values, as YAML means them to.

    :param root: the composed document
    :param name: the file (or flag), for messages
    :raises ConfigError: naming the line and column of the second, and the line of the first
    """
    seen: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:  # an alias: checked where its anchor is
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            first: dict[Any, yaml.Node] = {}
            for key_node, value_node in node.value:
                stack.extend((key_node, value_node))
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = (key_node.tag, key_node.value)
                if key in first:
                    raise ConfigError(
                        f"{_position(name, key_node.start_mark)}: {key_node.value!r} is given twice in this mapping "
                        f"(first on line {first[key].start_mark.line + 1}), and YAML would keep the last without a "
                        "word: keep one"
                    )
                first[key] = key_node


def _record_origins(
    loader: yaml.SafeLoader, node: yaml.Node, path: tuple[Any, ...], name: str, origins: Origins
) -> None:
    """Each value's position under ``path`` (after construction: merge keys are flattened by then)."""
    origins[path] = _position(name, node.start_mark)
    if isinstance(node, yaml.SequenceNode):
        for index, child in enumerate(node.value):
            _record_origins(loader, child, (*path, index), name, origins)
    elif isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:  # in order: a repeated key's last value is the one kept
            if isinstance(key_node, yaml.ScalarNode):
                _record_origins(loader, value_node, (*path, loader.construct_object(key_node)), name, origins)


def parse_yaml(stream: str | IO[str], name: str, what: str = "the config file") -> tuple[Any, Origins]:
    """A YAML document read safely, and where each of its values was written.

    :param stream: the text or an open file
    :param name: the file (or flag), for messages and origins
    :param what: what the text is, for messages
    :raises ConfigError: when it does not parse (with the 1-based line and column), uses a
        Python tag, or expands too far through its aliases (:func:`check_expansion`)
    """
    loader = yaml.SafeLoader(stream)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, {}
        check_expansion(node, name)
        check_duplicate_keys(node, name)
        data = loader.construct_document(node)
        origins: Origins = {}
        _record_origins(loader, node, (), name, origins)
        return data, origins
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        problem = ": ".join(part for part in (error.context, error.problem) if part)
        if isinstance(error, yaml.constructor.ConstructorError):
            problem += " (the file is read with YAML's safe loader: Python tags are refused)"
        raise ConfigError(f"{_position(name, mark)}: {what} does not parse: {problem}") from error
    except yaml.YAMLError as error:
        raise ConfigError(f"{name}: {what} does not parse: {error}") from error
    except RecursionError as error:
        raise ConfigError(f"{name}: {what} nests too deeply to be read") from error
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike) -> tuple[Any, Origins]:
    """A YAML file read with :func:`parse_yaml`, and the origins of its values.

    :param path: the file
    :raises ConfigError: when it cannot be read or parsed
    """
    try:
        with open(path, encoding="utf-8") as file:
            return parse_yaml(file, str(path))
    except OSError as error:
        raise ConfigError(f"cannot read {path}: {error.strerror or error}") from error
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{path}: not a text file (byte {error.start} is not UTF-8): pass a YAML hyperparameter file"
        ) from None


def load_yaml(path: str | os.PathLike) -> Any:
    """A YAML file read safely (:func:`parse_yaml`).

    :param path: the file
    :raises ConfigError: when it cannot be read or parsed
    """
    return read_yaml(path)[0]


def read_entry(path: str | os.PathLike, env_id: str) -> tuple[dict[str, Any], Origins]:
    """The entry of ``env_id`` in a hyperparameter file (or its ``default`` entry), and its origins.

    :param path: an rl-zoo style YAML file
    :param env_id: the env id
    :return: the entry and where each of its values was written (paths from the entry's keys)
    :raises ConfigError: when the file is not a mapping of entries or has none for ``env_id``
    """
    content, origins = read_yaml(path)
    if not isinstance(content, dict):
        raise ConfigError(f"{path}: expected a mapping of env ids to hyperparameters, got {type(content).__name__}")
    key = env_id if env_id in content else "default" if "default" in content else None
    if key is None:
        known = ", ".join(map(str, content)) or "none"
        raise ConfigError(f"{path}: no entry for {env_id!r} (and no 'default' entry); entries: {known}")
    entry = content[key]
    if entry is None:
        return {}, {}
    if not isinstance(entry, dict):
        raise ConfigError(
            f"{origins[(key,)]} [{key}]: expected a mapping of hyperparameters, got {type(entry).__name__}"
        )
    return dict(entry), {path[1:]: where for path, where in origins.items() if path[:1] == (key,) and len(path) > 1}


def parse_overrides(items: Iterable[str], flag: str = "-params") -> tuple[dict[str, Any], Origins]:
    """``key:value`` overrides; values are read as YAML (``0.01``, ``[1, episode]``, ``{a: 1}``).

    :param items: the ``key:value`` strings
    :param flag: the command-line flag they came from, for messages
    :return: the overrides and their origins (each value's is ``flag key:value``)
    :raises ConfigError: for an item without ``:`` or a value that does not parse
    """
    overrides: dict[str, Any] = {}
    origins: Origins = {}
    for item in items:
        key, colon, text = item.partition(":")
        if not colon or not key:
            raise ConfigError(f"override {item!r} is not of the form key:value (e.g. learning_rate:0.01)")
        overrides[key], value_origins = parse_yaml(text, f"{flag} {item!r}", "the value")
        origins = {path: where for path, where in origins.items() if path[:1] != (key,)}
        origins.update({(key, *path): f"{flag} {item}" for path in value_origins})
    return overrides, origins


def override(origins: Origins, new: Origins, under: tuple[Any, ...] = ()) -> Origins:
    """``origins`` with the values ``new`` sets (its paths, under ``under``) written where ``new`` says.

    :param origins: the origins so far
    :param new: the origins of overriding values (e.g. of :func:`parse_overrides`)
    :param under: where the overriding mapping sits (``("env_kwargs",)`` for ``--env-kwargs``)
    """
    replaced = {(*under, *path[:1]) for path in new}
    kept = {path: where for path, where in origins.items() if path[: len(under) + 1] not in replaced}
    return {**kept, **{(*under, *path): where for path, where in new.items()}}


# -- named objects ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Named:
    """An object a config names, of its key's kind, with the keyword arguments to build it with.

    :param target: the class or registered factory
    :param kwargs: its keyword arguments (names in them resolved)
    :param name: the name as written
    :param origin: where it was written, for messages
    """

    target: Any
    kwargs: dict[str, Any]
    name: str
    origin: str


def named_objects(spec: Any, key: str, located: Located | None = None) -> list[Named]:
    """The objects of an rl-zoo ``env_wrapper`` / ``callback`` value, each checked to be of the key's kind.

    The value is a name, a ``{name: kwargs}`` mapping, or a list of those (rl-zoo's format).

    :param spec: the value
    :param key: its key (``env_wrapper`` or ``callback``), for the kind and messages
    :param located: where the entry's values were written
    :raises ConfigError: for a value of another form, or a name of another kind
    """
    located = located or Located(key, {})
    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    named = []
    for index, item in enumerate(items):
        path = (key, index) if isinstance(spec, list) else (key,)
        if isinstance(item, dict):
            if len(item) != 1:
                raise located.error(path, f"{key}: each item is a name or {{name: kwargs}} with one name, got {item!r}")
            ((name, kwargs),) = item.items()
        else:
            name, kwargs = item, {}
        if not isinstance(name, str):
            raise located.error(path, f"{key}: expected an object name, got {name!r}")
        if not isinstance(kwargs, dict | None):
            raise located.error(path, f"{key}: the arguments of {name} must be a mapping, got {kwargs!r}")
        target = located.resolve(name, key, path)
        _check_arguments(target, kwargs or {}, key, name, path, located)
        kwargs = resolve_nested(kwargs or {}, (*path, name), located)
        if key == "env_wrapper":
            _numbers(kwargs, (*path, name), located, GATE_NUMBERS)
        named.append(Named(target, kwargs, name, located.origin(path)))
    return named


def _numbers(
    values: dict[str, Any], path: tuple[Any, ...], located: Located, keys: Iterable[str] = tuple(RULES)
) -> None:
    """Check the values under ``keys`` by their :data:`~sb3_eil.config.rules.RULES`, converted in place."""
    for key in [key for key in values if key in keys]:
        try:
            values[key] = RULES[key](key, values[key])
        except ValueError as error:
            raise located.error((*path, key), str(error)) from None


#: Callback arguments that take Python objects (a function, a callback, an env), which a config
#: cannot give: a name there would stay a string, and fail once training runs.
OBJECT_ARGUMENTS = ("callback", "callbacks", "callback_on_new_best", "callback_after_eval", "eval_env")


def _check_arguments(
    target: Any, kwargs: dict[str, Any], key: str, name: str, path: tuple[Any, ...], located: Located
) -> None:
    """The keyword arguments a named object is given are its own (listed when one is not)."""
    try:
        parameters = inspect.signature(target).parameters
    except (TypeError, ValueError):  # no signature to check against
        return
    if any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
        return
    skipped = 1 if key == "env_wrapper" else 0  # a wrapper's first argument is the env
    valid = [n for n, p in list(parameters.items())[skipped:] if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]
    unknown = [argument for argument in kwargs if argument not in valid]
    if unknown:
        raise located.error(
            (*path, name, unknown[0]), f"{key} {name}: unknown argument(s) {describe_unknown(unknown, valid)}"
        )
    if key == "callback":
        given = [argument for argument in kwargs if argument in OBJECT_ARGUMENTS]
        if given:
            raise located.error(
                (*path, name, given[0]),
                f"callback {name}: {given[0]!r} takes a Python object (a function, a callback or an env), which a "
                "config cannot give (names are not called there): build this callback in Python, or use another",
            )


def wrapper_chain(wrappers: list[Named]) -> Callable[[gym.Env], gym.Env] | None:
    """One callable applying the ``env_wrapper`` objects in order (``None`` without wrappers).

    :param wrappers: the objects of :func:`named_objects`
    """
    if not wrappers:
        return None

    def wrap(env: gym.Env) -> gym.Env:
        for wrapper in wrappers:
            env = wrapper.target(env, **wrapper.kwargs)
        return env

    return wrap


def make_callbacks(callbacks: list[Named]) -> list[BaseCallback]:
    """The ``callback`` objects, constructed with their arguments (checked to be callbacks).

    :param callbacks: the objects of :func:`named_objects`
    :raises ConfigError: when one refuses its arguments, naming where it was written
    """
    built = []
    for callback in callbacks:
        try:
            instance = callback.target(**callback.kwargs)
        except (TypeError, ValueError) as error:
            raise ConfigError(f"{callback.origin}: callback {callback.name}: {error}") from error
        if not isinstance(instance, BaseCallback):  # a registered factory that built something else
            raise ConfigError(f"{callback.origin}: callback {callback.name} did not build an SB3 BaseCallback")
        built.append(instance)
    return built


# -- entries -------------------------------------------------------------------------------------------
@dataclass
class RunConfig:
    """An entry, split and checked.

    :param hyperparameters: the algorithm's keyword arguments, names resolved
    :param n_timesteps: the env-step budget (``None``: the algorithm's default iterations)
    :param n_envs: parallel envs
    :param env_kwargs: keyword arguments of ``gym.make``
    :param env_wrapper: the ``env_wrapper`` objects, in order
    :param callback: the ``callback`` objects
    :param record: the entry as written, with the overrides (plain YAML data)
    """

    hyperparameters: dict[str, Any]
    n_timesteps: int | None = None
    n_envs: int = 1
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    env_wrapper: list[Named] = field(default_factory=list)
    callback: list[Named] = field(default_factory=list)
    record: dict[str, Any] = field(default_factory=dict)


def valid_keys(algorithm: type[InterventionAlgorithm]) -> list[str]:
    """The keys an entry may have for ``algorithm``: its constructor's and :data:`RUN_KEYS`.

    :param algorithm: the algorithm class
    """
    names = set(algorithm.hyperparameters()) - set(RESERVED)
    return sorted(names | set(RUN_KEYS))


def prepare(
    entry: dict[str, Any],
    algorithm: type[InterventionAlgorithm],
    where: str,
    origins: Mapping[tuple[Any, ...], str] | None = None,
) -> RunConfig:
    """Check an entry against ``algorithm`` and resolve its values; nothing is called or created.

    :param entry: the entry with the overrides applied
    :param algorithm: the algorithm class
    :param where: the file and entry, for messages about the entry as a whole
    :param origins: where each value was written (:func:`read_entry`, :func:`parse_overrides`),
        for messages about one value (default: ``where``)
    :raises ConfigError: for a reserved or unknown key, a value of the wrong form or kind, a
        number out of range, or NaN
    """
    located = Located(where, origins or {})
    for key, flag in RESERVED.items():
        if key in entry:
            raise located.error((key,), f"{key!r} is set on the command line ({flag}), not in the config")
    valid = valid_keys(algorithm)
    unknown = [key for key in entry if key not in valid]
    if unknown:  # named where the first was written (a file's line, or the -params flag)
        raise located.error(
            (unknown[0],), f"unknown hyperparameter(s) for {algorithm.__name__}: {describe_unknown(unknown, valid)}"
        )
    nan = find_nan(entry)
    if nan is not None:
        raise located.error(
            nan,
            f"{key_path(nan)} is NaN: no setting takes NaN (a threshold may be .inf or -.inf: never or always take over)",
        )
    values = dict(entry)
    _numbers(values, (), located)
    run = RunConfig(hyperparameters={}, record=dict(entry))
    run.n_timesteps = values.pop("n_timesteps", None)
    run.n_envs = values.pop("n_envs", 1)
    env_kwargs = values.pop("env_kwargs", None) or {}
    if not isinstance(env_kwargs, dict):
        raise located.error(("env_kwargs",), f"env_kwargs must be a mapping, got {env_kwargs!r}")
    run.env_kwargs = resolve_nested(env_kwargs, ("env_kwargs",), located)
    run.env_wrapper = named_objects(values.pop("env_wrapper", None), "env_wrapper", located)
    run.callback = named_objects(values.pop("callback", None), "callback", located)
    if "policy" in values:
        values["policy"] = _policy(values["policy"], algorithm, located)
    if isinstance(values.get("policy_kwargs"), str):
        raise located.error(
            ("policy_kwargs",),
            f"policy_kwargs is a string ({values['policy_kwargs']!r}); sb3-eil train never evaluates "
            "code: write a mapping, with objects as package.module:attr (e.g. activation_fn: torch.nn:Tanh)",
        )
    if isinstance(values.get("learning_rate"), str):  # lin_<number>, checked by the rules above
        values["learning_rate"] = LinearSchedule(float(values["learning_rate"][4:]), 0.0, 1.0)
    run.hyperparameters = {
        key: value if key in ("policy", "learning_rate") else resolve_nested(value, (key,), located)
        for key, value in values.items()
    }
    try:
        check_policy_kwargs(run.hyperparameters.get("policy_kwargs"))
    except (TypeError, ValueError) as error:
        field = str(error).partition(" must be")[0].split(".")
        raise located.error(tuple(field), str(error)) from None
    return run


def _policy(value: Any, algorithm: type[InterventionAlgorithm], located: Located) -> Any:
    if isinstance(value, str) and value in algorithm.policy_aliases:
        return value
    if isinstance(value, str) and (OBJECT_NAME.match(value) or DOTTED_NAME.match(value)):
        return located.resolve(value, "policy", ("policy",))
    close = difflib.get_close_matches(str(value), list(algorithm.policy_aliases), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise located.error(
        ("policy",),
        f"policy {value!r} is neither one of {', '.join(algorithm.policy_aliases)}{hint} "
        "nor a policy class named package.module:attr",
    )
