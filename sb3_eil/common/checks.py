"""Checks of what users hand the algorithms: hyperparameters, budgets, saved files, policy names.

Each refuses bad input with an error that names the value, the rule and the fix. The loop in
``base.py`` calls them, so it stays free of input handling.

The hyperparameters' rules (:data:`RULES`) live here alone. The constructors call them through
:func:`check_hyperparameters`, and the YAML reader through :mod:`sb3_eil.config.rules`. A rule
takes ``(name, value)`` and returns the value as the algorithm takes it (``64.0`` becomes
``64``). It raises ``TypeError`` for a value of the wrong kind, ``ValueError`` for one out of
range. The message is one line: ``<name> must be <the rule>, got <value>[: <the fix>]``.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from collections.abc import Callable
from difflib import get_close_matches
from numbers import Integral, Real
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

#: One rule: ``(name, value) -> value as the algorithm takes it``, or ``TypeError`` / ``ValueError``.
Rule = Callable[[str, Any], Any]
#: The largest integer any setting takes (numpy's and torch's int64).
INT64_MAX = 2**63 - 1
#: The largest float32: the learner's weights and the loss's constants are float32, and a larger
#: number becomes inf there (the weights then NaN).
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: The largest seed (numpy's legacy seeding takes ``[0, 2**32)``).
SEED_MAX = 2**32 - 1
#: The most updates of one refit, and the most expert episodes of a demonstration: beyond these
#: a run would not end in days (a refit of 1e6 minibatch steps takes about 15 minutes here).
MAX_UPDATES = 1_000_000
MAX_EPISODES = 1_000_000
#: how a refit minimises eq. (14) (see ``InterventionAlgorithm``'s ``refit``)
Refit = Literal["auto", "lbfgs", "epochs", "minibatch", "exact"]
REFITS: tuple[str, ...] = get_args(Refit)


def is_real(value: Any) -> bool:
    """A real number, not a bool (``True`` would pass ``numbers.Real`` as 1).

    :param value: the value
    """
    return isinstance(value, Real) and not isinstance(value, bool)


def _refuse(name: str, expected: str, value: Any, kind: type[Exception] = ValueError, fix: str = "") -> Exception:
    return kind(f"{name} must be {expected}, got {value!r}" + (f": {fix}" if fix else ""))


def integer(
    minimum: int, *, also: tuple[int, ...] = (), optional: bool = False, maximum: int = INT64_MAX, fix: str = ""
) -> Rule:
    """A whole number in ``[minimum, maximum]`` (or one of ``also``; ``None`` too if ``optional``).

    :param minimum: the least value
    :param also: other values accepted (``-1``: as many as steps collected)
    :param optional: ``None`` is accepted
    :param maximum: the largest value (default :data:`INT64_MAX`)
    :param fix: what to do, added to the error
    """
    expected = f"an integer >= {minimum}" + "".join(f" or {value}" for value in also)
    expected += f" (at most {maximum:,})" if maximum < INT64_MAX else ""
    expected += " or null" if optional else ""

    def check(name: str, value: Any) -> Any:
        if value is None and optional:
            return None
        if not is_real(value) or not math.isfinite(value) or value != int(value):
            raise _refuse(name, expected, value, TypeError if not is_real(value) else ValueError, fix)
        if value > maximum == INT64_MAX:
            raise _refuse(name, expected, value, fix=f"no setting takes an integer above {INT64_MAX:,} (int64)")
        if (value < minimum and value not in also) or value > maximum:
            raise _refuse(name, expected, value, fix=fix)
        return int(value)

    return check


def number(
    minimum: float | None = None,
    *,
    finite: bool = True,
    maximum: float | None = None,
    optional: bool = False,
    above: bool = False,
) -> Rule:
    """A number in ``[minimum, maximum]`` within float32's range, never NaN.

    :param minimum: the least value (``None``: no bound)
    :param finite: refuse ``+-inf``
    :param maximum: the largest value (``None``: no bound)
    :param optional: ``None`` is accepted
    :param above: ``minimum`` itself is refused
    """
    bounds = [f"{'>' if above else '>='} {minimum}"] if minimum is not None else []
    bounds += [f"<= {maximum}"] if maximum is not None else []
    expected = ("a finite number" if finite else "a number (.inf and -.inf allowed)") + (
        f" {' and '.join(bounds)}" if bounds else ""
    )
    expected += " or null" if optional else ""

    def check(name: str, value: Any) -> Any:
        if value is None and optional:
            return None
        if not is_real(value):
            raise _refuse(name, expected, value, TypeError)
        if math.isnan(value) or (finite and math.isinf(value)):
            raise _refuse(name, expected, value)
        if (minimum is not None and (value <= minimum if above else value < minimum)) or (
            maximum is not None and value > maximum
        ):
            raise _refuse(name, expected, value)
        if math.isfinite(value) and abs(value) > FLOAT32_MAX:
            raise _refuse(
                name, expected, value, fix=f"it is beyond float32's range (+-{FLOAT32_MAX:.3g}), where it becomes inf"
            )
        return value

    return check


ALPHA = "an integer >= 0 (steps) or a float in [0, 1] (a fraction of the segment)"


def alpha(name: str, value: Any) -> Any:
    """``alpha_l`` / ``alpha_e``: an integer ``>= 0`` counts steps, a float in ``[0, 1]`` is a fraction.

    :param name: the setting, for the message
    :param value: its value
    """
    if not is_real(value):
        raise _refuse(name, ALPHA, value, TypeError)
    if not math.isfinite(value):
        raise _refuse(name, ALPHA, value)
    if isinstance(value, Integral) and value < 0:
        raise _refuse(name, ALPHA, value, fix=f"pass a number of steps >= 0, e.g. {name}=0")
    if not isinstance(value, Integral) and not 0.0 <= value <= 1.0:
        steps = math.ceil(float(value)) if value > 0 else 0
        raise _refuse(
            name, ALPHA, value, fix=f"a float is a fraction; pass an int to count steps (e.g. {name}={steps})"
        )
    return value


def train_freq(name: str, value: Any) -> Any:
    """``train_freq``: closed episodes per iteration (``>= 1``), or ``(n, "episode")`` / ``(n, "step")``.

    :param name: the setting, for the message
    :param value: its value
    """
    count = integer(1)
    if isinstance(value, list | tuple):
        if len(value) != 2 or value[1] not in ("episode", "step"):
            raise _refuse(name, "an integer >= 1 or [n, episode] / [n, step]", value)
        return (count(name, value[0]), value[1])
    return count(name, value)


def learning_rate(name: str, value: Any) -> Any:
    """A finite number ``> 0`` within float32's range, or a schedule (a callable of the progress).

    :param name: the setting, for the message
    :param value: its value
    """
    if callable(value):
        return value
    return number(0, above=True)(name, value)


def boolean(name: str, value: Any) -> bool:
    """``True`` or ``False`` (a string such as ``'false'`` would count as true).

    :param name: the setting, for the message
    :param value: its value
    """
    if not isinstance(value, bool | np.bool_):
        raise _refuse(name, "true or false", value, TypeError)
    return bool(value)


def folder(name: str, value: Any) -> Any:
    """A folder path (a non-empty string or path), or ``None``.

    :param name: the setting, for the message
    :param value: its value
    """
    if value is None:
        return None
    if not isinstance(value, str | os.PathLike):
        raise _refuse(name, "a folder path (a string) or null", value, TypeError)
    if not os.fspath(value):
        raise _refuse(name, "a folder path", value, fix="'' is the working folder; name one, e.g. 'runs/data'")
    return value


#: The rules of the algorithms' hyperparameters, by name (the constructors' keyword arguments).
RULES: dict[str, Rule] = {
    "batch_size": integer(1),
    "gradient_steps": integer(
        0, also=(-1,), maximum=MAX_UPDATES, fix="0 is no refit, -1 one update per env step collected"
    ),
    "n_epochs": integer(1, optional=True, maximum=MAX_UPDATES),
    "train_freq": train_freq,
    "n_demo_episodes": integer(0, maximum=MAX_EPISODES),
    "validation_set": integer(0, optional=True, maximum=MAX_EPISODES),
    "validation_seed": integer(0, maximum=SEED_MAX),
    "seed": integer(0, optional=True, maximum=SEED_MAX),
    "margin": number(0),
    "l2": number(0),
    "lam": number(0),
    "bound": number(),
    "alpha_l": alpha,
    "alpha_e": alpha,
    "p": number(0, maximum=1),
    "learning_rate": learning_rate,
    **dict.fromkeys(
        ("reinit", "online", "aggregate", "keep_best", "label_failures", "skip_corrupt_data", "label_rejected"),
        boolean,
    ),
    "data_dir": folder,
}


def check_hyperparameters(**values: Any) -> dict[str, Any]:
    """The values by their :data:`RULES`, as the algorithm takes them; names without a rule pass.

    :param values: the settings by name

    :raises TypeError: a value of the wrong kind
    :raises ValueError: a value out of range
    """
    return {name: RULES[name](name, value) if name in RULES else value for name, value in values.items()}


def check_policy_kwargs(policy_kwargs: Any) -> None:
    """``policy_kwargs`` is a mapping whose ``net_arch`` and ``activation_fn`` the policies can build.

    ``net_arch`` lists hidden layer sizes. ``activation_fn`` is an activation class: built with
    no argument, it maps a tensor to one of the same shape.

    :param policy_kwargs: the policy's keyword arguments, or ``None``

    :raises TypeError: or ``ValueError``, naming the key, the value and what it must be
    """
    if policy_kwargs is None:
        return
    if not isinstance(policy_kwargs, dict):
        raise _refuse("policy_kwargs", "a mapping of the policy's keyword arguments", policy_kwargs, TypeError)
    net_arch = policy_kwargs.get("net_arch")
    sizes = list(net_arch) if isinstance(net_arch, list | tuple) else None
    if net_arch is not None and (
        sizes is None or not all(isinstance(n, Integral) and not isinstance(n, bool) and int(n) >= 1 for n in sizes)
    ):
        raise _refuse(
            "policy_kwargs.net_arch",
            "a list of hidden layer sizes (integers >= 1), e.g. [64, 64] ([]: a linear head)",
            net_arch,
            TypeError if sizes is None else ValueError,
        )
    activation = policy_kwargs.get("activation_fn")
    if activation is None:
        return
    import torch as th

    expected = "an activation class, e.g. torch.nn.ReLU or torch.nn.Tanh"
    if not (isinstance(activation, type) and issubclass(activation, th.nn.Module)):
        raise _refuse("policy_kwargs.activation_fn", expected, activation, TypeError)
    try:
        shape = tuple(activation()(th.zeros(2, 3)).shape)
    except Exception as error:  # what a module built without arguments raises: any
        raise _refuse(
            "policy_kwargs.activation_fn", expected, activation, fix=f"it does not act on a tensor alone ({error})"
        ) from None
    if shape != (2, 3):
        raise _refuse("policy_kwargs.activation_fn", expected, activation, fix=f"it maps a (2, 3) tensor to {shape}")


def check_device(device: Any) -> None:
    """A torch device: ``"auto"``, a ``torch.device`` or a name torch reads (``"cpu"``, ``"cuda:0"``).

    :param device: the device

    :raises ValueError: naming the device and the kinds torch knows
    """
    import torch as th

    if device == "auto" or isinstance(device, th.device):
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(
            f"device {device!r} is not a torch device ({str(error).splitlines()[0]}): use auto, cpu, cuda or cuda:N"
        ) from None


def check_finite(array: Any, what: str, fix: str) -> None:
    """Refuse NaN and inf in a float array (observations, weights), naming the first row that holds one.

    :param array: an array, or a dict of arrays
    :param what: what it is, for the message
    :param fix: what to do, for the message
    """
    parts = array.items() if isinstance(array, dict) else [("", array)]
    for key, value in parts:
        values = np.asarray(value)
        if np.issubdtype(values.dtype, np.floating) and not np.isfinite(values).all():
            bad = "NaN" if np.isnan(values).any() else "inf"
            where = np.argwhere(~np.isfinite(values))[0].tolist() if values.ndim else []
            at = f" (key {key!r})" if key else ""
            raise ValueError(f"{what}{at} holds {bad}" + (f" at {tuple(where)}" if where else "") + f": {fix}")


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> None:
    """A string option is one of its choices.

    :param value: the option's value
    :param name: the option, for the message
    :param choices: the values accepted
    """
    if value not in choices:
        raise ValueError(f"{name}={value!r} is unknown: use one of {', '.join(map(repr, choices))}")


def check_refit(refit: Any, gradient_steps: Any, n_epochs: Any, tolerance: Any) -> None:
    """The refit's settings agree: ``-1`` steps and ``n_epochs`` count minibatches of a fixed refit.

    :param refit: the refit's name
    :param gradient_steps: the most updates of a refit (``-1``: one per env step collected)
    :param n_epochs: the passes of ``refit="minibatch"``, or ``None``
    :param tolerance: the refit's stopping tolerance, or ``None``
    """
    check_choice(refit, "refit", REFITS)
    if refit != "minibatch" and n_epochs is not None:
        raise ValueError(
            f"n_epochs={n_epochs} fixes the passes of refit='minibatch', but refit={refit!r} runs until the loss "
            "stops improving: leave n_epochs unset (gradient_steps bounds its updates), or use refit='minibatch'"
        )
    if refit != "minibatch" and gradient_steps < 0:
        raise ValueError(
            f"gradient_steps={gradient_steps}: with refit={refit!r} it is the most updates of a refit (-1, one per "
            "env step collected, is for refit='minibatch'): give a number >= 0 (0: no refit), e.g. 1000"
        )
    if tolerance is not None and not (isinstance(tolerance, int | float) and 0 < tolerance < 1):
        raise ValueError(f"refit_tolerance={tolerance!r} must be a number in (0, 1), e.g. 1e-6 (None: the default)")


def check_refit_head(refit: str, policy: Any, l2: float, classification_loss: str) -> None:
    """``"lbfgs"`` and ``"exact"`` need a head linear in its weights; ``"exact"`` an LP (hinges, no L2).

    :param refit: the refit's name
    :param policy: the policy
    :param l2: the L2 penalty
    :param classification_loss: the loss of the INTERVENTION rows
    """
    if refit in ("lbfgs", "exact") and not policy.linear_head:
        raise ValueError(
            f"refit={refit!r} is for heads linear in their trainable parameters (LinearPolicy, "
            f"ActionFeaturePolicy, net_arch=[] and a features extractor with nothing to train), where the "
            f"loss is convex; this {type(policy).__name__} has net_arch={policy.net_arch} and "
            f"a {type(policy.features_extractor).__name__}: use refit='epochs' (or 'auto')"
        )
    if refit == "exact" and l2:
        raise ValueError(
            f"refit='exact' solves eq. (14) as a linear program, and l2={l2} makes it a quadratic one: "
            "use l2=0 (the exact refit breaks ties by the least L1 norm) or refit='lbfgs'"
        )
    if refit in ("lbfgs", "exact") and classification_loss != "hinge":
        raise ValueError(
            f"refit={refit!r} works on the hinges of eq. (14), and classification_loss={classification_loss!r} "
            "is not one: use classification_loss='hinge', or refit='epochs' (or 'auto')"
        )


def check_env_to_learn_on(env: VecEnv | None, algorithm: str) -> VecEnv:
    """A model loaded without an env predicts; ``learn`` needs one. Returns the env.

    :param env: the model's env, or ``None``
    :param algorithm: the algorithm's name, for the message
    """
    if env is None:
        raise ValueError(
            f"this {algorithm} has no env to learn on (it was loaded without one): "
            f"pass it, {algorithm}.load(path, env=env), or call model.set_env(env)"
        )
    return env


def check_budget(total_timesteps: Any, n_iterations: Any) -> tuple[int | None, int | None]:
    """``learn``'s budgets: at most one of them, each a whole number.

    :param total_timesteps: env steps, at least 1
    :param n_iterations: iterations, at least 0 (0: only the demonstration, or the fit of resumed data)
    :return: the budgets as ints (``1e4`` is read as ``10000``)
    """
    if total_timesteps is not None and n_iterations is not None:
        raise ValueError(
            f"learn() got both total_timesteps={total_timesteps!r} and n_iterations={n_iterations!r}: give one budget"
        )
    return _whole(total_timesteps, "total_timesteps", "env steps", 1), _whole(
        n_iterations, "n_iterations", "iterations", 0
    )


def _whole(value: Any, name: str, unit: str, least: int) -> int | None:
    if value is None:
        return None
    # the real numbers np.isfinite takes (a Fraction or a Decimal raises a TypeError there)
    real = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not real or not np.isfinite(value) or value != int(value):
        raise TypeError(f"{name}={value!r} is not a whole number of {unit}: pass an int, e.g. {name}=20")
    if value < least:
        raise ValueError(f"{name}={value!r}: learn() needs at least {least} {unit}")
    return int(value)


def saved_class(path: str | os.PathLike | io.BufferedIOBase) -> tuple[str | None, str]:
    """Which class saved an SB3 zip: ``(sb3_eil algorithm name or None, a description)``.

    Reads the zip's ``data`` entry only (no weights, nothing unpickled).

    :param path: the zip, or an open file
    """
    try:
        if isinstance(path, io.BufferedIOBase):
            start = path.tell()
            with zipfile.ZipFile(path) as archive:
                text = archive.read("data")
            path.seek(start)
        else:
            name = os.fspath(path)
            if not os.path.exists(name) and os.path.exists(name + ".zip"):
                name += ".zip"
            with zipfile.ZipFile(name) as archive:
                text = archive.read("data")
        data = json.loads(text)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as error:
        raise ValueError(f"{path} is not a model saved by Stable-Baselines3 ({error}): pass a model's .zip") from None
    ours = data.get("algorithm_name")
    if isinstance(ours, str):
        return ours, f"sb3_eil's {ours}"
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    parts = module.split(".")
    library = parts[0] or "an unknown library"
    algorithm = parts[1].upper() if len(parts) > 2 else "an algorithm"
    return None, f"{library}'s {algorithm} (its policy is {module}.{policy.get('__qualname__', '?')})"


def check_saved_class(path: str | os.PathLike | io.BufferedIOBase, cls: type) -> None:
    """Refuse to load a zip saved by another class, naming the class and the ``load`` to use.

    :param path: the zip, or an open file
    :param cls: the class that loads it
    """
    ours, described = saved_class(path)
    if ours == cls.__name__:
        return
    if ours is not None:
        raise ValueError(f"{path} was saved by {described}: load it with sb3_eil.{ours}.load(path)")
    library, _, _ = described.partition("'s ")
    algorithm = described.partition("'s ")[2].split(" ")[0]
    raise ValueError(f"{path} was saved by {described}, not by sb3_eil: load it with {library}.{algorithm}.load(path)")


def describe_unknown(names: Any, valid: list[str]) -> str:
    """Unknown names, each with the valid ones it resembles, then the valid ones (for messages).

    :param names: the unknown names
    :param valid: the names accepted
    """
    hints = []
    for name in names:
        close = get_close_matches(str(name), valid, n=2)
        hints.append(f"{name!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""))
    return f"{', '.join(hints)}; valid: {', '.join(valid)}"


def check_policy_name(name: str, aliases: dict[str, Any], registry: Any) -> None:
    """Refuse a typo: a string close to a policy alias that is neither an alias nor an env id.

    :param name: the string given for the policy or the env
    :param aliases: the policy aliases
    :param registry: the registered env ids
    """
    if name in aliases or name in registry:
        return
    close = get_close_matches(name, list(aliases), n=1, cutoff=0.8)
    if close:
        raise ValueError(
            f"{name!r} is neither a policy alias nor a registered env id: did you mean {close[0]!r}? "
            f"(aliases: {', '.join(aliases)})"
        )
