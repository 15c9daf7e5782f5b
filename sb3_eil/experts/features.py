"""The expert's hidden layer as the learner's features (the paper's CarRacing learner, footnote 3).

``LinearPolicy`` with ``ExpertFeaturesExtractor`` is the paper's function class on CarRacing. It
reads the DQN expert's 8 tanh hidden outputs, with a linear head of 8 x 3 + 3 = 27 weights::

    EIL("LinearPolicy", env, policy_kwargs={
        "features_extractor_class": ExpertFeaturesExtractor,
        "features_extractor_kwargs": {"expert": "sb3_eil/CarRacingSteer-v0"},
    })
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_eil.experts.dqn import load_dqn
from sb3_eil.experts.shipped import SHIPPED, shipped_path


def _load_dqn(expert: str | os.PathLike | DQN) -> DQN:
    if isinstance(expert, DQN):
        return expert
    path = shipped_path(expert) if isinstance(expert, str) and expert in SHIPPED else Path(expert)
    if not path.is_file() and not path.with_suffix(".zip").is_file():
        raise FileNotFoundError(
            f"expert={expert!r} is neither a shipped expert ({', '.join(sorted(SHIPPED))}) nor an SB3 DQN zip"
        )
    return load_dqn(path)  # a model loaded with trust=True trusts the expert it names too


class ExpertFeaturesExtractor(BaseFeaturesExtractor):
    """A frozen copy of a DQN expert's Q-network up to and including its last hidden activation.

    The output is the expert's last hidden layer: 8 tanh units for the shipped CarRacing expert.
    Its parameters need no gradients, so a refit only trains the head on top. The policy's saved
    weights include this copy: a loaded learner keeps its features if the expert file changes.

    :param observation_space: the learner's observation space (must match the expert's)
    :param expert: a shipped expert's env id (``"sb3_eil/CarRacingSteer-v0"``), the path of an SB3
        DQN zip, or a ``DQN``; ids and paths survive the policy's ``save``/``load`` (its
        constructor arguments are pickled), a live model is pickled with it
    """

    def __init__(self, observation_space: spaces.Space, expert: str | os.PathLike | DQN) -> None:
        model = _load_dqn(expert)
        expert_space = model.observation_space
        if expert_space.shape != observation_space.shape:
            raise ValueError(
                f"the expert {expert!r} reads observations of shape {expert_space.shape}, the learner's are "
                f"{observation_space.shape}: give the learner the expert's observation"
            )
        q_net = model.q_net
        head = q_net.q_net
        if not isinstance(head, nn.Sequential) or len(head) < 2 or not isinstance(head[-1], nn.Linear):
            raise ValueError(f"the expert {expert!r} has no hidden layer: its Q-network is {head}")
        super().__init__(observation_space, features_dim=head[-1].in_features)
        self.hidden = copy.deepcopy(nn.Sequential(q_net.features_extractor, *list(head)[:-1]))
        self.hidden.requires_grad_(False)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.hidden(observations)
