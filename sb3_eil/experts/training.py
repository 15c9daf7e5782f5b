"""A DQN expert's side of ``sb3-eil train-expert``: its compact zip, its threshold, its record.

- :func:`save_compact` writes a trained DQN holding each weight once;
- :func:`gate_threshold` calibrates the default gate threshold on the expert's own states;
- :func:`env_config`, :func:`library_versions` and :func:`return_summary` are entries of the
  metadata (``sb3_eil/experts/zoo/<name>.json``).

The command itself is :mod:`sb3_eil.cli.train_expert`. ``python -m sb3_eil.experts.training
ARGS`` runs it too: the shipped experts' metadata record that command.
"""

from __future__ import annotations

import inspect
import json
import platform
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import DQN

from sb3_eil.experts.dqn import DQNExpert

#: The libraries whose versions go into the metadata.
LIBRARIES = ("sb3_eil", "stable_baselines3", "rl_zoo3", "torch", "gymnasium", "highway_env", "numpy")


def save_compact(model: DQN, path: Path) -> None:
    """Save ``model`` holding each weight once: no Adam moments, no separate target network.

    The optimizer is replaced by a fresh one. The target network shares the online network's
    tensors, so ``torch.save`` stores them once. The expert reads only the online network, and
    fine-tuning starts as after a target update. The zip is about a third of what SB3 writes.

    :param model: the trained DQN (changed in place as described)
    :param path: the zip to write
    """
    policy = model.policy
    for target, online in zip(policy.q_net_target.parameters(), policy.q_net.parameters(), strict=True):
        target.data = online.data
    # as DQNPolicy builds it, over the online network only (and with its ignore: SB3 types
    # optimizer_class as type[Optimizer], which takes no lr)
    policy.optimizer = policy.optimizer_class(  # type: ignore[call-arg]
        policy.q_net.parameters(), lr=model.lr_schedule(1), **policy.optimizer_kwargs
    )
    model.save(path)


def random_policy(action_space: gym.spaces.Discrete, seed: int) -> Callable[[Any, np.ndarray | None], int]:
    """Uniformly random actions, masks ignored: the baseline of the expert's evaluation.

    It returns ``(obs, action_mask) -> action``, from a generator seeded with ``seed``.

    :param action_space: the env's actions
    :param seed: the generator's seed
    """
    rng = np.random.default_rng(seed)
    return lambda obs, mask: int(rng.integers(action_space.n))


def gate_threshold(
    expert: DQNExpert,
    observations: Sequence[np.ndarray],
    quantile: float,
    random_observations: Sequence[np.ndarray],
    random_actions: Sequence[int],
) -> dict[str, Any]:
    """The default gate threshold: a quantile of the expert's cost of its own action on its own states.

    The gate takes over iff ``cost(s, a) > threshold``. So it fires on the expert's own action in
    ``1 - quantile`` of the expert's states. The result also says how often it would fire on
    other actions, and along a random policy's episodes.

    :param expert: the expert (``cost = -Q(s, a)``)
    :param observations: states the expert visited
    :param quantile: in ``(0, 1)``
    :param random_observations: states a random policy visited
    :param random_actions: the random policy's actions in them
    """
    costs = np.stack([expert.costs(obs) for obs in observations])
    rows = np.arange(len(costs))
    greedy = costs.argmin(axis=1)
    own = costs[rows, greedy]
    threshold = float(np.quantile(own, quantile))
    others = np.ones_like(costs, dtype=bool)
    others[rows, greedy] = False
    random_costs = np.array([expert.cost(obs, a) for obs, a in zip(random_observations, random_actions, strict=True)])
    return {
        "value": threshold,
        "quantile": quantile,
        "cost": expert.cost_kind,
        "n_states": len(costs),
        "rule": (
            f"the {quantile:.0%} quantile of the expert's cost -Q(s, a_E) of its own greedy action a_E over the "
            f"{len(costs)} states of its evaluation episodes (cost = -Q, higher is worse): the gate takes over iff cost(s, a) > threshold, so "
            f"it fires on the expert's own action in {1 - quantile:.0%} of the expert's own states"
        ),
        "fires_on_expert_action": float(np.mean(own > threshold)),
        "fires_on_other_actions": float(np.mean(costs[others] > threshold)),
        "fires_on_random_policy": float(np.mean(random_costs > threshold)),
        "cost_quantiles": {f"{q:.2f}": float(np.quantile(own, q)) for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
    }


def env_config(env: gym.Env) -> dict[str, Any]:
    """What defines the env: its spec, the entry point's defaults, and highway-env's ``config``.

    :param env: an env made with ``gym.make(env_id)``
    """
    spec = env.spec
    if spec is None:
        raise ValueError("the env has no spec to record: make it with gym.make(env_id)")
    config: dict[str, Any] = {"id": spec.id, "max_episode_steps": spec.max_episode_steps, "kwargs": dict(spec.kwargs)}
    entry_point = spec.entry_point
    if isinstance(entry_point, str):
        module, _, attr = entry_point.partition(":")
        config["entry_point"] = entry_point
        factory = getattr(__import__(module, fromlist=[attr]), attr)
        if inspect.isfunction(factory):
            config["entry_point_defaults"] = {
                name: p.default
                for name, p in inspect.signature(factory).parameters.items()
                if p.default is not inspect.Parameter.empty
            }
    config["wrappers"] = str(env)
    highway_config = getattr(env.unwrapped, "config", None)
    if isinstance(highway_config, dict):
        config["highway_env_config"] = highway_config
    return json.loads(json.dumps(config, default=_jsonable))


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    return repr(value)


def library_versions() -> dict[str, str]:
    """Versions of the libraries that produced an expert, and Python's."""
    versions = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = version(name.replace("_", "-"))
        except PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def return_summary(returns: list[float], seeds: list[int]) -> dict[str, Any]:
    """An evaluation as the metadata records it: mean, std and each return, with the episodes' seeds.

    :param returns: the episodes' undiscounted returns
    :param seeds: their reset seeds
    """
    return {"mean": float(np.mean(returns)), "std": float(np.std(returns)), "returns": returns, "seeds": seeds}


if __name__ == "__main__":
    # ``python -m sb3_eil.experts.training``: the command_without_cli of the shipped experts' metadata
    from sb3_eil.cli.train_expert import main

    main()
