"""``SB3Base``: what the intervention algorithms need from Stable-Baselines3 beyond the loop.

The envs they accept (the constructor, ``set_env`` and ``load(env=...)`` alike), ``predict``
with action masks, and saving: atomic zips holding the optimizer and the first weights, a class
check on ``load``, and the aggregated data through SB3's ``save_replay_buffer`` /
``load_replay_buffer``. :class:`~sb3_eil.common.base.InterventionAlgorithm` adds Algorithm 1.
"""

from __future__ import annotations

import inspect
import io
import os
from collections.abc import Iterable
from difflib import get_close_matches
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv

from sb3_eil.common.buffers import InterventionBuffer
from sb3_eil.common.checks import check_saved_class
from sb3_eil.common.data_dir import describe_space
from sb3_eil.common.env_util import intervention_env
from sb3_eil.common.files import atomic_pickle, atomic_write
from sb3_eil.common.policies import ActionFeaturePolicy, CnnPolicy, LinearPolicy, MlpPolicy, MultiInputPolicy, QPolicy

SelfSB3Base = TypeVar("SelfSB3Base", bound="SB3Base")


class SB3Base(OffPolicyAlgorithm):
    """SB3's off-policy algorithm, for a greedy cost-minimising policy on an intervention env."""

    policy_aliases: ClassVar[dict[str, type[QPolicy]]] = {  # type: ignore[assignment]
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
        "LinearPolicy": LinearPolicy,
        "ActionFeaturePolicy": ActionFeaturePolicy,
    }
    policy: QPolicy
    replay_buffer: InterventionBuffer
    #: the InterventionWrapper mode this algorithm learns in
    wrapper_mode: ClassVar[str] = "gated"

    @classmethod
    def hyperparameters(cls) -> list[str]:
        """The keyword arguments the constructor accepts (along its ``__init__`` chain, down to here)."""
        names: set[str] = set()
        for klass in cls.__mro__[: cls.__mro__.index(SB3Base)]:
            if "__init__" in vars(klass):
                parameters = inspect.signature(klass.__init__).parameters.values()
                names |= {p.name for p in parameters if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        return sorted(name for name in names - {"self"} if not name.startswith("_"))

    @classmethod
    def reject_unknown(cls, unknown: dict[str, Any]) -> None:
        """Refuse unknown keyword arguments, suggesting the hyperparameters they resemble."""
        valid = cls.hyperparameters()
        hints = []
        for name in unknown:
            close = get_close_matches(name, valid, n=2)
            hints.append(f"{name!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""))
        raise TypeError(f"unknown hyperparameter(s) for {cls.__name__}: {', '.join(hints)}; valid: {', '.join(valid)}")

    # -- the env -------------------------------------------------------------------------------------
    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # what the constructor accepts, set_env and load(env=...) accept: an env id or a bare env
        # with a default expert is wrapped the same way, anything else is refused
        return OffPolicyAlgorithm._wrap_env(intervention_env(env), verbose, monitor_wrapper)

    def set_env(self, env: GymEnv | str, force_reset: bool = True) -> None:  # type: ignore[override]
        """Set the env to learn on: an intervention env (or VecEnv of them), or an env id / bare env
        with a default expert, as the constructor accepts.

        :param env: the env
        :param force_reset: reset the env before the next ``learn`` (SB3's default)
        """
        super().set_env(env, force_reset)  # type: ignore[arg-type]
        self._check_mode(self.env)  # type: ignore[arg-type]

    def _check_mode(self, env: VecEnv) -> None:
        """The env's wrappers can run in this algorithm's mode (e.g. gated mode needs a gate)."""
        env.env_method("check_mode", self.wrapper_mode)

    def _set_mode(self, mode: str, indices: list[int] | None = None) -> None:
        self.env.env_method("set_mode", mode, indices=indices)  # type: ignore[union-attr]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action ``argmin_a Q(s, a)`` over the available actions.

        :param observation: one observation or a batch
        :param state: unused (no recurrent state)
        :param episode_start: unused
        :param deterministic: unused (the policy is greedy)
        :param action_masks: ``True`` where an action is available (sb3-contrib's convention)
        """
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    # -- saving --------------------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        # experts, validation data and env handles stay out of the zip
        return [
            *super()._excluded_save_params(),
            "initial_parameters",
            "_validation",
            "_best",
            "_stats",
            "closed_episodes",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # the optimizer's state and the first weights too: a loaded model refits as the saved one
        return ["policy", "policy.optimizer"], ["_first_weights"]

    def save(
        self,
        path: str | os.PathLike | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """SB3's ``save``, atomically: a crash (even SIGKILL) leaves the old zip or the new one.

        Model zips hold pickled objects: load them only from sources you trust.

        :param path: the file (``.zip`` added when it has no suffix, as SB3 does) or a binary file object
        :param exclude: attributes to leave out besides the default ones
        :param include: attributes to save although excluded by default
        """
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude, include)
            return
        target = Path(path)
        if not target.suffix:
            target = target.with_suffix(".zip")
        atomic_write(target, lambda f: super(SB3Base, self).save(f, exclude, include))  # type: ignore[arg-type]

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfSB3Base],
        path: str | os.PathLike | io.BufferedIOBase,
        env: GymEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfSB3Base:
        """SB3's ``load``, refusing a zip saved by another class (naming it and the ``load`` to use).

        :param path: the model's zip (a pickle: load only from sources you trust)
        :param env: the env to learn on, as the constructor accepts it (None: predict only)
        :param device: torch device
        :param custom_objects: objects to use instead of the saved ones (SB3's)
        :param print_system_info: print the saving and the current system's info
        :param force_reset: reset the env before the next ``learn``
        :param kwargs: attributes to change after loading
        """
        check_saved_class(path, cls)
        return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)  # type: ignore[arg-type]

    def save_replay_buffer(self, path: str | os.PathLike) -> None:  # type: ignore[override]
        """Save the aggregated, labelled data (only the filled rows), atomically."""
        atomic_pickle(self.replay_buffer, path)

    def load_replay_buffer(self, path: str | os.PathLike, truncate_last_traj: bool = True) -> None:  # type: ignore[override]
        """Load aggregated data saved by ``save_replay_buffer``. It never writes into the saving
        model's ``data_dir``; with a ``data_dir`` of this model's, new episodes go there.

        :param path: the ``.pkl`` file
        :param truncate_last_traj: unused (episodes are stored closed)
        """
        data = self.replay_buffer.data
        super().load_replay_buffer(path, truncate_last_traj)
        loaded = self.replay_buffer
        for name, space, ours in (
            ("observation", loaded.observation_space, self.observation_space),
            ("action", loaded.action_space, self.action_space),
        ):
            if describe_space(space) != describe_space(ours):
                raise ValueError(
                    f"{path} holds rows of another env: its {name} space is {space}, this model's is {ours}"
                )
        loaded.data = data

    def close(self) -> None:
        """Release the ``data_dir`` writer lock (``learn()`` does when it returns or raises)."""
        if self.replay_buffer is not None and self.replay_buffer.data is not None:
            self.replay_buffer.data.unlock()
