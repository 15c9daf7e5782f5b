"""highway-env presets: ``highway-fast-v0`` with Kinematics features or stacked grayscale pixels.

Both presets use discrete meta-actions (``LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER``) with
:meth:`HighwayActionMasks.action_masks`. highway-env executes an unavailable meta-action as
``IDLE``, so the mask keeps equivalent actions from being ranked against each other.

- ``sb3_eil/HighwayKinematics-v0`` (:func:`highway_kinematics_env`): observation ``(5, 5)``,
  for state-based learners and experts;
- ``sb3_eil/HighwayPixels-v0`` (:func:`highway_pixels_env`): observation ``(4, 128, 64)``
  uint8. Its expert sees the Kinematics observation: ``expert_obs=kinematics_observation``.

Rendering needs ``SDL_VIDEODRIVER=offscreen`` on a machine without a display. With
``SDL_VIDEODRIVER=dummy``, highway-env's frames are all black.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from highway_env.envs.common.abstract import AbstractEnv

#: The Kinematics observation of both presets (the pixel preset's expert view): the ego vehicle
#: and its 4 nearest neighbours, ``[presence, x, y, vx, vy]`` relative to the ego, normalised.
KINEMATICS_OBSERVATION: dict[str, Any] = {
    "type": "Kinematics",
    "vehicles_count": 5,
    "features": ["presence", "x", "y", "vx", "vy"],
    "absolute": False,
    "normalize": True,
}

#: The pixel preset's observation: 4 stacked 128x64 grayscale frames (highway-env's own example).
PIXELS_OBSERVATION: dict[str, Any] = {
    "type": "GrayscaleObservation",
    "observation_shape": (128, 64),
    "stack_size": 4,
    "weights": [0.2989, 0.5870, 0.1140],
    "scaling": 1.75,
}

#: What both presets set on top of ``highway-fast-v0``'s defaults (3 lanes, 20 vehicles, 30 s).
BASE_CONFIG: dict[str, Any] = {"action": {"type": "DiscreteMetaAction"}}


class HighwayActionMasks(gym.Wrapper):
    """Adds ``action_masks()``: which discrete meta-actions are available in the current state.

    :param env: a highway-env env with ``DiscreteMetaAction`` actions
    """

    def action_masks(self) -> np.ndarray:
        """A bool mask over the meta-actions; unavailable ones (executed as ``IDLE``) are false."""
        # what the class needs: DiscreteMetaAction actions (a Discrete space) of a highway-env env
        highway = cast("AbstractEnv", self.env.unwrapped)
        mask = np.zeros(int(cast(spaces.Discrete, self.action_space).n), dtype=bool)
        mask[highway.action_type.get_available_actions()] = True
        return mask


def kinematics_observation(env: gym.Env) -> np.ndarray:
    """The Kinematics observation (:data:`KINEMATICS_OBSERVATION`) of a highway-env env's state.

    Use it as ``expert_obs`` so that a state-based expert drives a pixel learner's env.

    :param env: a highway-env env, possibly wrapped
    """
    from highway_env.envs.common.observation import KinematicObservation

    view = KinematicObservation(env.unwrapped, **KINEMATICS_OBSERVATION)
    return view.observe()


def merge_config(base: dict[str, Any], override: dict[str, Any] | None) -> dict[str, Any]:
    """``base`` updated with ``override``, nested dicts (``observation``, ``action``) merged key by key."""
    merged = copy.deepcopy(base)
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge_config(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _make(observation: dict[str, Any], config: dict[str, Any] | None, render_mode: str | None) -> gym.Env:
    import highway_env  # noqa: F401  (registers highway-fast-v0)

    preset = merge_config({**BASE_CONFIG, "observation": observation}, config)
    return HighwayActionMasks(gym.make("highway-fast-v0", config=preset, render_mode=render_mode))


def highway_kinematics_env(config: dict[str, Any] | None = None, render_mode: str | None = None) -> gym.Env:
    """``highway-fast-v0`` with Kinematics features and meta-actions, masked (``sb3_eil/HighwayKinematics-v0``).

    :param config: highway-env config overrides (nested dicts merged into the preset)
    :param render_mode: ``"rgb_array"`` or ``"human"``
    """
    return _make(KINEMATICS_OBSERVATION, config, render_mode)


def highway_pixels_env(config: dict[str, Any] | None = None, render_mode: str | None = None) -> gym.Env:
    """``highway-fast-v0`` with 4 stacked grayscale frames and meta-actions, masked (``sb3_eil/HighwayPixels-v0``).

    Give its expert :func:`kinematics_observation` as ``expert_obs``.

    :param config: highway-env config overrides (nested dicts merged into the preset)
    :param render_mode: ``"rgb_array"`` or ``"human"``
    """
    return _make(PIXELS_OBSERVATION, config, render_mode)
