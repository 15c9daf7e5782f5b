"""``SB3Adapter``: what the intervention algorithms take from Stable-Baselines3.

It holds SB3's collection loop (``collect_rollouts``) with its hook ``_sample_action``, the
greedy action over the available ones. The algorithm supplies the other hooks,
``_store_transition`` and ``_on_step``. It accepts the same envs in the constructor, ``set_env``
and ``load(env=...)``. It adds ``predict`` with action masks, and saving. A zip is written
atomically, with the optimizer and the first weights; ``load`` checks its class.

It also holds the data, as SB3 holds a replay buffer: the rows, each env's open episode, and
the data folder (``data_dir``). The rows are saved and loaded by ``save_replay_buffer`` and
``load_replay_buffer``. Its :class:`~sb3_eil.common.data_writer.DataWriter` opens the folder,
takes its lock for ``learn`` and releases it.
:class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm` adds Algorithm 1.
"""

from __future__ import annotations

import inspect
import io
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar, TypeVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, RolloutReturn, Schedule, TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import should_collect_more_steps
from stable_baselines3.common.vec_env import VecEnv

from sb3_eil.common.buffers import InterventionBuffer
from sb3_eil.common.checks import check_env_to_learn_on, check_saved_class, describe_unknown
from sb3_eil.common.data_dir import describe_space
from sb3_eil.common.data_writer import DataWriter
from sb3_eil.common.env_util import intervention_env, rebuild_spec
from sb3_eil.common.episodes import OpenEpisodes
from sb3_eil.common.files import atomic_pickle, atomic_write
from sb3_eil.common.labeling import INTERVENTION, LABEL_NAMES
from sb3_eil.common.policies import ActionFeaturePolicy, CnnPolicy, LinearPolicy, MlpPolicy, MultiInputPolicy, QPolicy
from sb3_eil.safe_load import unpickling

SelfSB3Adapter = TypeVar("SelfSB3Adapter", bound="SB3Adapter")
#: a policy's weights: a ``state_dict``, or a flat vector of its trainable parameters
Weights = dict[str, th.Tensor] | np.ndarray | list[float]


class SB3Adapter(OffPolicyAlgorithm):
    """SB3's off-policy algorithm, for a greedy cost-minimising policy on an intervention env.

    :param policy: the policy class or alias
    :param env: the env to learn on (``None`` only when loading)
    :param learning_rate: the refit's learning rate (constant or schedule)
    :param batch_size: minibatch size
    :param train_freq: SB3's collection frequency: ``(n, "episode")`` or ``(n, "step")``
    :param gradient_steps: the most parameter updates of a refit
    :param initial_parameters: the policy's starting weights (``None``: as built)
    :param data_dir: a folder where every aggregated part is written; its rows are read first
    :param skip_corrupt_data: skip corrupt chunks of ``data_dir`` (warned) instead of refusing them
    :param policy_kwargs: keyword arguments of the policy
    :param tensorboard_log: TensorBoard log folder
    :param verbose: 0 silent, 1 info, 2 debug
    :param device: torch device
    :param seed: random seed
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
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
    #: the label bits this class trains on; rows read back (a data_dir, a loaded buffer) keep only these
    kept_labels: ClassVar[int] = int(INTERVENTION)
    #: SB3's off-policy settings that are fixed here: a buffer that grows on demand and never
    #: overwrites, no random warm-up, several envs, discrete actions
    sb3_settings: ClassVar[dict[str, Any]] = {
        "buffer_size": 0,
        "learning_starts": 0,
        "replay_buffer_class": InterventionBuffer,
        "support_multi_env": True,
        "sde_support": False,
        "supported_action_spaces": (spaces.Discrete,),
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | None,
        learning_rate: float | Schedule,
        batch_size: int = 256,
        train_freq: tuple[int, str] = (1, "episode"),
        gradient_steps: int = 1000,
        initial_parameters: Weights | None = None,
        data_dir: str | None = None,
        skip_corrupt_data: bool = False,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        device: th.device | str = "auto",
        seed: int | None = None,
    ) -> None:
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]  # None when loading: SB3's load passes env=None too
            learning_rate,
            batch_size=batch_size,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            **self.sb3_settings,
        )
        #: the weights ``_setup_model`` starts from (kept out of the zip)
        self.initial_parameters = initial_parameters
        self.data_dir = data_dir
        self.skip_corrupt_data = skip_corrupt_data

    @classmethod
    def hyperparameters(cls) -> list[str]:
        """The keyword arguments the constructor accepts (along its ``__init__`` chain, down to here)."""
        names: set[str] = set()
        for klass in cls.__mro__[: cls.__mro__.index(SB3Adapter)]:
            if "__init__" in vars(klass):
                parameters = inspect.signature(vars(klass)["__init__"]).parameters.values()
                names |= {p.name for p in parameters if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        return sorted(name for name in names - {"self"} if not name.startswith("_"))

    @classmethod
    def reject_unknown(cls, unknown: dict[str, Any]) -> None:
        """Refuse unknown keyword arguments, suggesting the hyperparameters they resemble."""
        raise TypeError(
            f"unknown hyperparameter(s) for {cls.__name__}: {describe_unknown(unknown, cls.hyperparameters())}"
        )

    # -- weights and data --------------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()
        #: the data folder's writer; the rows it reads back go to the buffer
        self.data_writer = DataWriter(lambda chunks: self.replay_buffer.add_chunks(chunks))
        #: each env's episode in progress
        self.episodes = OpenEpisodes(
            self.observation_space, self.replay_buffer.n_actions, self.data_writer.new_episode_id
        )
        if self.data_dir is not None:
            self._open_data_dir(self.data_dir)
        if self.initial_parameters is not None:
            self._set_weights(self.initial_parameters)
        #: the first weights, which ``reinit`` returns to (a flat tensor: SB3 saves and restores it)
        self._first_weights = th.nn.utils.parameters_to_vector(self.policy.parameters()).detach().clone()

    def _open_data_dir(self, path: str) -> None:
        """Read a data folder's rows into the buffer, and write every new part there."""
        self.replay_buffer.kept_labels = self.kept_labels
        resumed = self.data_writer.open(
            path, self.observation_space, self.action_space, type(self).__name__, self.skip_corrupt_data, self._spec()
        )
        self._warn_relabelled(self.replay_buffer.relabelled, str(path))
        if resumed and self.verbose:
            print(f"resumed {resumed} labelled rows from {path}")
        skipped = self.data_writer.data.skipped if self.data_writer.data is not None else []
        if skipped:
            print(f"skipped {len(skipped)} corrupt chunk(s) in {path}")

    def _spec(self) -> EnvSpec | None:
        """The training env's spec before the wrapper (an export names it), or ``None``."""
        try:
            return rebuild_spec(self.env) if self.env is not None else None
        except ValueError:  # not made by gym.make: a dataset names no env
            return None

    def _warn_relabelled(self, n_rows: int, source: str) -> None:
        """Warn that rows read back lost the labels this class does not train on."""
        if n_rows:
            kept = "/".join(name for name, bit in LABEL_NAMES.items() if bit & self.kept_labels)
            warnings.warn(
                f"{source}: {n_rows} rows hold labels {type(self).__name__} does not train on (it keeps {kept}): "
                "those labels are left out here (the files keep them); EIL trains on all of them",
                stacklevel=3,
            )

    def close(self) -> None:
        """Release the ``data_dir`` writer lock (``learn()`` does when it returns or raises)."""
        self.data_writer.release()

    @property
    def _training_env(self) -> VecEnv:
        """The env to learn on; a model loaded without one says how to give it one."""
        return check_env_to_learn_on(self.env, type(self).__name__)

    @property
    def _train_frequency(self) -> TrainFreq:
        # SB3's _setup_model converts train_freq (an int or a tuple) to a TrainFreq
        return cast(TrainFreq, self.train_freq)

    @property
    def _current_obs(self) -> np.ndarray | dict[str, np.ndarray]:
        # SB3's _last_obs: None only until _setup_learn resets the env, before any step
        return cast("np.ndarray | dict[str, np.ndarray]", self._last_obs)

    def _set_weights(self, weights: Weights) -> None:
        """Load a ``state_dict``, or a flat vector of the trainable parameters."""
        if isinstance(weights, dict):
            self.policy.load_state_dict(weights)
            return
        # a copy: the parameters become views of this vector, and the user's array must not change
        vector = th.tensor(np.asarray(weights, dtype=np.float32).ravel(), device=self.device)
        n = sum(p.numel() for p in self.trainable_parameters())
        if vector.numel() != n:
            raise ValueError(f"initial_parameters has {vector.numel()} values, the policy has {n} trainable parameters")
        th.nn.utils.vector_to_parameters(vector, self.trainable_parameters())

    def trainable_parameters(self) -> list[th.nn.Parameter]:
        """The policy's parameters the refit changes (a frozen features extractor's are left out)."""
        return [p for p in self.policy.parameters() if p.requires_grad]

    def _estimated_steps(self, env: VecEnv, n_iterations: int, demo_episodes: int = 0) -> int:
        """A step budget for SB3's progress bar and schedules when the budget is in iterations.

        :param env: the env to learn on (its spec's ``max_episode_steps``; 1000 without one)
        :param n_iterations: the iterations to run
        :param demo_episodes: the expert episodes demonstrated first
        """
        spec = env.get_attr("spec", indices=[0])[0]
        episode = (spec.max_episode_steps if spec is not None else None) or 1000
        frequency = self._train_frequency
        per_iteration = frequency.frequency * (episode if frequency.unit == TrainFrequencyUnit.EPISODE else self.n_envs)
        return max(1, demo_episodes * episode + n_iterations * per_iteration)

    # -- SB3's collection loop -----------------------------------------------------------------------
    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: InterventionBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        """SB3's collection loop: execute the greedy learner (the expert may take over).

        Each step goes to ``_store_transition``, the algorithm's hook, which labels and
        aggregates the episodes that close.

        :param env: the VecEnv of ``InterventionWrapper`` envs
        :param callback: called at every step
        :param train_freq: how many episodes (counted across envs) or steps to collect
        :param replay_buffer: where the labelled rows go
        :param action_noise: unused (the learner is greedy: the expert's takeovers explore)
        :param learning_starts: unused (no random warm-up)
        :param log_interval: unused (logs are dumped per iteration)
        """
        self.policy.set_training_mode(False)
        num_collected_steps, num_collected_episodes = 0, 0
        callback.on_rollout_start()
        while self._collect_more(train_freq, num_collected_steps, num_collected_episodes):
            actions, buffer_actions = self._sample_action(learning_starts, action_noise, env.num_envs)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += env.num_envs
            num_collected_steps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(
                    num_collected_steps * env.num_envs, num_collected_episodes, continue_training=False
                )
            self._update_info_buffer(infos, dones)
            self._store_transition(replay_buffer, buffer_actions, new_obs, rewards, dones, infos)  # type: ignore[arg-type]
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._on_step()
            num_collected_episodes += int(np.sum(dones))
        callback.on_rollout_end()
        return RolloutReturn(num_collected_steps * env.num_envs, num_collected_episodes, continue_training=True)

    def _collect_more(self, train_freq: TrainFreq, steps: int, episodes: int) -> bool:
        """Whether to collect another step (SB3's rule; the algorithm adds its budgets)."""
        return should_collect_more_steps(train_freq, steps, episodes)

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """The greedy action over the available actions (no exploration: the expert provides it)."""
        env = self._training_env
        masks = get_action_masks(env) if is_masking_supported(env) else None  # sb3-contrib's convention
        actions, _ = self.predict(self._current_obs, deterministic=True, action_masks=masks)
        return actions, actions

    # -- the env -------------------------------------------------------------------------------------
    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # what the constructor accepts, set_env and load(env=...) accept: an env id or a bare env
        # with a default expert is wrapped the same way, anything else is refused
        return OffPolicyAlgorithm._wrap_env(intervention_env(env), verbose, monitor_wrapper)

    def set_env(self, env: GymEnv | str, force_reset: bool = True) -> None:
        """Set the env to learn on, as the constructor accepts it.

        It is an intervention env or a VecEnv of them. An env id or bare env gets its default expert.

        :param env: the env
        :param force_reset: reset the env before the next ``learn`` (SB3's default)
        """
        super().set_env(env, force_reset)  # type: ignore[arg-type]  # an env id: our _wrap_env takes it
        self._check_mode(self._training_env)

    def _check_mode(self, env: VecEnv) -> None:
        """The env's wrappers can run in this algorithm's mode (e.g. gated mode needs a gate)."""
        env.env_method("check_mode", self.wrapper_mode)

    def _set_mode(self, mode: str, indices: list[int] | None = None) -> None:
        self._training_env.env_method("set_mode", mode, indices=indices)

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
        # the starting weights are the caller's data (the first weights are saved as a tensor); the
        # open episodes are run-time state, and the data folder's writer holds its lock
        return [*super()._excluded_save_params(), "initial_parameters", "episodes", "data_writer"]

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

        The zip holds pickled objects; ``load`` reads them through an allow-list (:mod:`sb3_eil.safe_load`).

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
        atomic_write(target, lambda f: super(SB3Adapter, self).save(f, exclude, include))

    @classmethod
    def load(
        cls: type[SelfSB3Adapter],
        path: str | Path | io.BufferedIOBase,
        env: GymEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        trust: bool = False,
        **kwargs: Any,
    ) -> SelfSB3Adapter:
        """SB3's ``load``, refusing a zip saved by another class (naming it and the ``load`` to use).

        The zip's pickled objects are read through an allow-list of what Stable-Baselines3 and
        sb3_eil save (:mod:`sb3_eil.safe_load`). A zip holding anything else could run code: it
        is refused with :class:`~sb3_eil.safe_load.UnsafePickleError` unless ``trust``.

        :param path: the model's zip
        :param env: the env to learn on, as the constructor accepts it (None: predict only)
        :param device: torch device
        :param custom_objects: objects to use instead of the saved ones (SB3's)
        :param print_system_info: print the saving and the current system's info
        :param force_reset: reset the env before the next ``learn``
        :param trust: unpickle as SB3 does, with plain pickle (only for files you made or trust)
        :param kwargs: attributes to change after loading
        """
        check_saved_class(path, cls)
        with unpickling(path, trust):
            # SB3's load is typed without env ids: it hands env to our _wrap_env, which makes one of it
            return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)  # type: ignore[arg-type]

    def save_replay_buffer(self, path: str | os.PathLike) -> None:  # type: ignore[override]
        """Save the aggregated, labelled data (only the filled rows), atomically."""
        atomic_pickle(self.replay_buffer, path)

    def load_replay_buffer(  # type: ignore[override]
        self, path: str | Path, truncate_last_traj: bool = True, trust: bool = False
    ) -> None:
        """Load rows saved by ``save_replay_buffer``; new parts still go to this model's ``data_dir``.

        Rows of another env are refused. The rows keep only the labels this class trains on
        (:attr:`kept_labels`), with a warning: HG-DAgger drops an EIL buffer's GOOD and BAD labels.
        The pickle is read through the allow-list of :mod:`sb3_eil.safe_load` unless ``trust``.

        :param path: the ``.pkl`` file
        :param truncate_last_traj: unused (episodes are stored closed)
        :param trust: unpickle with plain pickle (only for files you made or trust)
        """
        with unpickling(path, trust):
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
        self._warn_relabelled(loaded.keep_labels(self.kept_labels), str(path))
        self.episodes.clear()  # the loaded rows replace the open episodes' too: the next learn opens new ones
