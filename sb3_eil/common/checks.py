"""Checks of what users hand the algorithms: budgets, saved files, policy names.

Each refuses bad input with an error that names the problem and the fix; the loop in
``base.py`` calls them, so it stays free of input handling.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from difflib import get_close_matches
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> None:
    """A string option is one of its choices."""
    if value not in choices:
        raise ValueError(f"{name}={value!r} is unknown: use one of {', '.join(map(repr, choices))}")


def check_refit(refit: Any, gradient_steps: Any, n_epochs: Any, tolerance: Any) -> None:
    """The refit's settings agree: ``-1`` steps and ``n_epochs`` count minibatches of a fixed refit."""
    check_choice(refit, "refit", ("auto", "lbfgs", "epochs", "minibatch", "exact"))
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
    """``"lbfgs"`` and ``"exact"`` need a head linear in its weights; ``"exact"`` an LP (hinges, no L2)."""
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
    """A model loaded without an env predicts; ``learn`` needs one. Returns the env."""
    if env is None:
        raise ValueError(
            f"this {algorithm} has no env to learn on (it was loaded without one): "
            f"pass it, {algorithm}.load(path, env=env), or call model.set_env(env)"
        )
    return env


def check_budget(total_timesteps: Any, n_iterations: Any) -> tuple[int | None, int | None]:
    """``learn``'s budgets: at most one of them, whole numbers; ``total_timesteps >= 1``,
    ``n_iterations >= 0`` (0: only the demonstration, or the fit of resumed data).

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
    # the real numbers np.isfinite takes (it refused a Fraction or Decimal with a TypeError too)
    real = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not real or not np.isfinite(value) or value != int(value):
        raise TypeError(f"{name}={value!r} is not a whole number of {unit}: pass an int, e.g. {name}=20")
    if value < least:
        raise ValueError(f"{name}={value!r}: learn() needs at least {least} {unit}")
    return int(value)


def saved_class(path: str | os.PathLike | io.BufferedIOBase) -> tuple[str | None, str]:
    """Which class saved an SB3 zip: ``(sb3_eil algorithm name or None, a description)``.

    Reads the zip's ``data`` entry only (no weights, nothing unpickled).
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
    """Refuse to load a zip saved by another class, naming the class and the ``load`` to use."""
    ours, described = saved_class(path)
    if ours == cls.__name__:
        return
    if ours is not None:
        raise ValueError(f"{path} was saved by {described}: load it with sb3_eil.{ours}.load(path)")
    library, _, _ = described.partition("'s ")
    algorithm = described.partition("'s ")[2].split(" ")[0]
    raise ValueError(f"{path} was saved by {described}, not by sb3_eil: load it with {library}.{algorithm}.load(path)")


def check_policy_name(name: str, aliases: dict[str, Any], registry: Any) -> None:
    """A string that is neither a policy alias nor a registered env id, but looks like an alias, is a typo."""
    if name in aliases or name in registry:
        return
    close = get_close_matches(name, list(aliases), n=1, cutoff=0.8)
    if close:
        raise ValueError(
            f"{name!r} is neither a policy alias nor a registered env id: did you mean {close[0]!r}? "
            f"(aliases: {', '.join(aliases)})"
        )
