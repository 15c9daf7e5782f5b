"""Greedy cost-minimising policies: ``pi(s) = argmin_a Q(s, a)`` over the unmasked actions.

``Q`` is a learned cost, not a Bellman value (the paper's section 4.1). So there is no target
network and no exploration. The learner executes its greedy action, and the expert's takeovers
provide the off-policy states.
"""

from __future__ import annotations

from typing import Any, TypeVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.utils import get_device
from torch import nn

import sb3_eil.safe_load as safe_load  # the module is the pickle_module th.load takes

SelfQPolicy = TypeVar("SelfQPolicy", bound="QPolicy")


def greedy(q_values: th.Tensor, action_masks: th.Tensor | None = None) -> th.Tensor:
    """``argmin_a Q(s, a)`` per row, leaving out masked (unavailable) actions.

    :param q_values: ``Q(s, .)``, shape ``(batch, n_actions)``
    :param action_masks: ``True`` where an action is available, shape ``(batch, n_actions)``
    """
    if action_masks is not None:
        q_values = q_values.masked_fill(~action_masks, float("inf"))
    return q_values.argmin(dim=1)


def check_action_masks(action_masks: Any, n_actions: int, n_rows: int) -> np.ndarray:
    """``predict``'s masks as a ``(n_rows, n_actions)`` bool array, one mask per observation.

    Each mask needs an available action: the argmin of none would be action 0, which the env
    refuses.

    :param action_masks: ``True`` where an action is available: ``(n_actions,)`` for one observation,
        ``(n_rows, n_actions)`` for a batch
    :param n_actions: the actions of the action space
    :param n_rows: the observations given
    :raises ValueError: masks of another shape, or a row with no available action
    """
    masks = np.asarray(action_masks, dtype=bool)
    if masks.shape not in ((n_actions,), (n_rows, n_actions)) or (masks.ndim == 1 and n_rows != 1):
        expected = f"({n_actions},) for one observation" if n_rows == 1 else f"({n_rows}, {n_actions})"
        raise ValueError(
            f"action_masks has shape {masks.shape}, expected {expected}: one mask of {n_actions} actions per "
            "observation, True where the action is available"
        )
    masks = masks.reshape(n_rows, n_actions)
    empty = np.flatnonzero(~masks.any(axis=1))
    if len(empty):
        raise ValueError(
            f"action_masks marks every action unavailable in row {int(empty[0])}: the greedy action would be "
            "one the env refuses; at least one action must be available (True)"
        )
    return masks


class QPolicy(BasePolicy):
    """A cost network ``Q(s, .)`` with one output per discrete action, and its greedy policy.

    :param observation_space: observation space
    :param action_space: a ``Discrete`` action space
    :param lr_schedule: learning-rate schedule
    :param net_arch: hidden layer sizes between the features and the costs (``[]``: linear head)
    :param activation_fn: activation between hidden layers
    :param features_extractor_class: features extractor (``FlattenExtractor``, ``NatureCNN``, ...)
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: divide image observations by 255
    :param optimizer_class: optimizer of the refit
    :param optimizer_kwargs: its keyword arguments (besides the learning rate); for Adam the
        default is ``{"fused": True}``
    """

    action_space: spaces.Discrete

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if optimizer_kwargs is None and optimizer_class in (th.optim.Adam, th.optim.AdamW):
            # the fused kernel: a refit is many small steps, where the per-step overhead dominates
            optimizer_kwargs = {"fused": True}
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
        )
        self.net_arch = [64, 64] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.features_extractor = self.make_features_extractor()
        self.q_net = self.make_q_net()
        self.optimizer = self.make_optimizer(lr_schedule(1))

    def make_optimizer(self, learning_rate: float) -> th.optim.Optimizer:
        """A fresh optimizer over the policy's parameters (built again by ``reinit`` refits).

        :param learning_rate: the initial learning rate
        """
        # SB3 types optimizer_class as type[Optimizer] (no lr argument) and ignores it as here
        return self.optimizer_class(self.parameters(), lr=learning_rate, **self.optimizer_kwargs)  # type: ignore[call-arg]

    @property
    def linear_head(self) -> bool:
        """Whether ``Q`` is linear in the trainable parameters, which makes the refit's loss convex.

        That holds with no hidden layers and a features extractor with nothing to train (none, or
        frozen).
        """
        return not self.net_arch and not any(p.requires_grad for p in self.features_extractor.parameters())

    def make_q_net(self) -> nn.Module:
        """The head from features to one cost per action."""
        layers = create_mlp(
            self.features_extractor.features_dim, int(self.action_space.n), self.net_arch, self.activation_fn
        )
        return nn.Sequential(*layers)

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """``Q(s, .)``, shape ``(batch, n_actions)``.

        :param obs: the observations
        """
        return self.q_net(self.extract_features(obs, self.features_extractor))

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return greedy(self(observation))

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``, plus ``action_masks`` (sb3-contrib's convention: True = available).

        :param observation: the observation, or a batch of them
        :param state: returned as given (the policy has no recurrent state)
        :param episode_start: unused
        :param deterministic: unused: the policy is always greedy
        :param action_masks: ``True`` where an action is available, one mask per observation
            (:func:`check_action_masks`)
        :return: the greedy actions, and ``state``
        """
        if action_masks is None:
            return super().predict(observation, state, episode_start, deterministic)
        self.set_training_mode(False)
        obs_tensor, vectorized = self.obs_to_tensor(observation)
        first = next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor
        masks = th.as_tensor(check_action_masks(action_masks, int(self.action_space.n), len(first)), device=self.device)
        with th.no_grad():
            actions = greedy(self(obs_tensor), masks).cpu().numpy()
        return (actions if vectorized else actions.squeeze(axis=0)), state

    @property
    def q_net_target(self) -> nn.Module:
        # SB3's DQN.load reads this: say what the file is instead of a missing attribute
        raise TypeError(
            "this is an sb3_eil policy (a learned cost, no target network), not a DQN's: load the model with "
            "the sb3_eil class that saved it, e.g. `from sb3_eil import EIL; EIL.load(path)` "
            "(or HGDAgger, DAgger, BC)"
        )

    @classmethod
    def load(cls: type[SelfQPolicy], path: str, device: th.device | str = "auto", trust: bool = False) -> SelfQPolicy:
        """SB3's ``BasePolicy.load``: a policy saved by ``policy.save(path)``.

        The saved constructor arguments are a pickle, read through the allow-list of
        :mod:`sb3_eil.safe_load` unless ``trust``.

        :param path: the file ``policy.save`` wrote
        :param device: torch device
        :param trust: unpickle with plain pickle (only for files you made or trust)
        """
        device = get_device(device)
        with safe_load.unpickling(path, trust):
            module = None if safe_load.trusted() else safe_load
            saved = th.load(path, map_location=device, weights_only=False, pickle_module=module)
            model = cls(**saved["data"])
        model.load_state_dict(saved["state_dict"])
        model.to(device)
        return model

    def _get_constructor_parameters(self) -> dict[str, Any]:
        # everything the constructor was given, so that ``Policy.load(path)`` rebuilds the same
        # network for every alias (a custom features extractor included) before loading its weights
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            lr_schedule=self._dummy_schedule,
            features_extractor_class=self.features_extractor_class,
            features_extractor_kwargs=self.features_extractor_kwargs,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data


class MlpPolicy(QPolicy):
    """``Q`` as an MLP over the flattened observation (default ``net_arch=[64, 64]``)."""


class CnnPolicy(QPolicy):
    """``Q`` on image observations: SB3's ``NatureCNN`` then a linear head (``net_arch=[]``)."""

    def __init__(
        self, observation_space: spaces.Space, action_space: spaces.Discrete, lr_schedule: Schedule, **kwargs: Any
    ):
        kwargs.setdefault("features_extractor_class", NatureCNN)
        kwargs.setdefault("net_arch", [])
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


class MultiInputPolicy(QPolicy):
    """``Q`` on ``Dict`` observations: SB3's ``CombinedExtractor`` then an MLP."""

    def __init__(
        self, observation_space: spaces.Space, action_space: spaces.Discrete, lr_schedule: Schedule, **kwargs: Any
    ):
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


class LinearPolicy(QPolicy):
    """A linear head on the features: ``Q(s, a) = w_a . phi(s) + b_a``.

    With ``ExpertFeaturesExtractor`` (the DQN expert's hidden layer) this is the paper's
    CarRacing learner (8 x 3 weights + 3 biases).
    """

    def __init__(
        self, observation_space: spaces.Space, action_space: spaces.Discrete, lr_schedule: Schedule, **kwargs: Any
    ):
        if kwargs.get("net_arch"):
            raise ValueError(f"LinearPolicy has no hidden layers, got net_arch={kwargs['net_arch']}; use MlpPolicy")
        kwargs["net_arch"] = []
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


class ActionFeaturesExtractor(BaseFeaturesExtractor):
    """Passes the per-action feature matrix ``(batch, n_actions, d)`` through, or some of its columns.

    :param observation_space: the ``(n_actions, d)`` feature matrices
    :param columns: the feature columns the learner sees (default: all); e.g. leave out the
        driving tasks' constant bias (column 4), so the level of ``Q`` must come from the features
    """

    def __init__(self, observation_space: spaces.Box, columns: list[int] | None = None) -> None:
        d = int(observation_space.shape[-1])
        self.columns = list(range(d)) if columns is None else [int(c) for c in columns]
        if not self.columns or any(not 0 <= c < d for c in self.columns):
            raise ValueError(f"columns={columns} must be a non-empty list of feature columns in [0, {d})")
        self._all = self.columns == list(range(d))
        super().__init__(observation_space, features_dim=len(self.columns))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations if self._all else observations[..., self.columns]


def check_action_features(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise unless observations are ``(n_actions, d)`` per-action feature matrices.

    :param observation_space: the env's observation space
    :param action_space: the env's action space
    """
    n = getattr(action_space, "n", None)
    shape = getattr(observation_space, "shape", None)
    if not isinstance(observation_space, spaces.Box) or shape is None or len(shape) != 2 or shape[0] != n:
        raise ValueError(
            f"ActionFeaturePolicy needs observations of shape (n_actions, d) = ({n}, d), row a holding "
            f"the features f(s, a); got {observation_space}. Use MlpPolicy for a plain observation vector"
        )


class ActionFeaturePolicy(QPolicy):
    """The paper's function class: ``Q(s, a) = theta . f(s, a)`` on per-action features.

    The observation is the matrix ``f`` of shape ``(n_actions, d)``. As in the paper, there is no
    separate bias: a bias is a constant feature. With ``net_arch`` non-empty, a small MLP without
    biases maps each ``f(s, a)`` to its cost. With one-hot features it is tabular.

    :param net_arch: hidden layers of the MLP over ``f(s, a)`` (default ``[]``: linear)
    :param features_extractor_kwargs: ``{"columns": [...]}`` to learn on some feature columns only
    """

    def __init__(
        self, observation_space: spaces.Space, action_space: spaces.Discrete, lr_schedule: Schedule, **kwargs: Any
    ):
        check_action_features(observation_space, action_space)
        kwargs.setdefault("net_arch", [])
        kwargs["features_extractor_class"] = ActionFeaturesExtractor
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def make_q_net(self) -> nn.Module:
        layers = create_mlp(self.features_extractor.features_dim, 1, self.net_arch, self.activation_fn, with_bias=False)
        return nn.Sequential(*layers, nn.Flatten(start_dim=-2))

    def extract_features(self, obs: PyTorchObs, features_extractor: BaseFeaturesExtractor) -> th.Tensor:
        # SB3's signature takes dict observations too; these are a Box's (check_action_features)
        return features_extractor(cast(th.Tensor, obs).float())
