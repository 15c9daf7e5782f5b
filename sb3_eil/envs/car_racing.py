"""CarRacing as in the paper (section 5.3, footnote 3): three steering actions, an 8x8 road mask.

Wrappers over Gymnasium's ``CarRacing-v3``, stacked by ``sb3_eil/CarRacingSteer-v0``:

- :class:`LapSuccess`: a finished lap is a success, not a failure;
- :class:`SkipZoomFrames`: the episode starts after the camera's zoom-in;
- :class:`SteeringActions`: ``Discrete(3)`` steering at a low constant gas and no brake;
- :class:`GrassMaskObservation`: the frame as 64 grass fractions (:func:`grass_mask`).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Rows of CarRacing's 96x96 frame taken by the dashboard (5/40 of the height, at the bottom).
DASHBOARD_ROWS = 12


def grass_mask(
    frame: np.ndarray, crop_bottom: int = DASHBOARD_ROWS, size: int = 8, a_max: int = 108, b_min: int = 148
) -> np.ndarray:
    """The paper's preprocessing: an RGB frame to a flat ``size * size`` grass mask in ``[0, 1]``.

    The dashboard rows are dropped and the rest is converted to LAB (OpenCV's 8-bit scale). A
    pixel is grass when its A channel is below ``a_max`` and its B channel above ``b_min``.
    CarRacing's grass is about A 68-78, B 170-179; the road, the kerbs and the car are not. The
    binary image is averaged down to ``size x size`` blocks and flattened.

    :param frame: an RGB image ``(H, W, 3)``, uint8
    :param crop_bottom: dashboard rows to drop at the bottom
    :param size: side of the downscaled image
    :param a_max: grass has A below this
    :param b_min: grass has B above this
    """
    cropped = frame[: frame.shape[0] - crop_bottom] if crop_bottom else frame
    lab = cv2.cvtColor(np.ascontiguousarray(cropped), cv2.COLOR_RGB2LAB)
    grass = ((lab[..., 1] < a_max) & (lab[..., 2] > b_min)).astype(np.float32)
    return cv2.resize(grass, (size, size), interpolation=cv2.INTER_AREA).reshape(-1)


class GrassMaskObservation(gym.ObservationWrapper):
    """Observations become :func:`grass_mask` of the RGB frame: a ``Box(0, 1, (size * size,))``.

    :param env: an env with RGB frame observations (CarRacing)
    :param crop_bottom: dashboard rows to drop at the bottom
    :param size: side of the downscaled image
    :param a_max: grass has LAB A below this
    :param b_min: grass has LAB B above this
    """

    def __init__(
        self, env: gym.Env, crop_bottom: int = DASHBOARD_ROWS, size: int = 8, a_max: int = 108, b_min: int = 148
    ) -> None:
        super().__init__(env)
        self.crop_bottom, self.size, self.a_max, self.b_min = crop_bottom, size, a_max, b_min
        self.observation_space = spaces.Box(0.0, 1.0, (size * size,), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return grass_mask(observation, self.crop_bottom, self.size, self.a_max, self.b_min)


class SteeringActions(gym.ActionWrapper):
    """``Discrete(len(steering))`` steering at a constant ``gas`` and no brake (paper, footnote 3).

    :param env: an env with CarRacing's continuous ``[steer, gas, brake]`` actions
    :param steering: the steering value of each discrete action
    :param gas: the constant gas (low, so that three steering angles can keep the car on the road)
    """

    def __init__(self, env: gym.Env, steering: tuple[float, ...] = (-1.0, 0.0, 1.0), gas: float = 0.1) -> None:
        super().__init__(env)
        self.steering = tuple(float(s) for s in steering)
        self.gas = float(gas)
        self.action_space = spaces.Discrete(len(self.steering))

    def action(self, action: int) -> np.ndarray:
        return np.array([self.steering[int(action)], self.gas, 0.0], dtype=np.float32)


class LapSuccess(gym.Wrapper):
    """Every step's ``info["is_success"]``: CarRacing's ``info["lap_finished"]`` (false when absent).

    CarRacing terminates both on a finished lap and on leaving the playfield. The loop counts a
    termination without ``is_success`` as a failure, so the lap must say it succeeded.

    :param env: a CarRacing env (or any env that reports ``lap_finished``)
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["is_success"] = bool(info.get("lap_finished", False))
        return obs, reward, terminated, truncated, info


class SkipZoomFrames(gym.Wrapper):
    """On reset, take ``n_frames`` no-op steps, so the episode starts after CarRacing's zoom-in.

    The skipped steps' rewards are dropped; they still count towards the inner env's time limit.

    :param env: the env (CarRacing zooms in over its first second, 50 frames)
    :param n_frames: steps to skip
    :param noop: the action taken meanwhile (default: zeros for a ``Box``, 0 for ``Discrete``)
    """

    def __init__(self, env: gym.Env, n_frames: int = 50, noop: Any = None) -> None:
        super().__init__(env)
        if n_frames < 0:
            raise ValueError(f"n_frames={n_frames} must be >= 0")
        self.n_frames = int(n_frames)
        if noop is None:
            space = env.action_space
            noop = np.zeros(space.shape, dtype=space.dtype) if isinstance(space, spaces.Box) else 0
        self.noop = noop

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        for _ in range(self.n_frames):
            obs, _, terminated, truncated, info = self.env.step(self.noop)
            if terminated or truncated:
                raise RuntimeError(f"the episode ended within the {self.n_frames} skipped frames: skip fewer")
        return obs, info


def make_car_racing_steer(
    gas: float = 0.1, skip_frames: int = 50, render_mode: str | None = None, **car_racing_kwargs: Any
) -> gym.Env:
    """``sb3_eil/CarRacingSteer-v0``: ``CarRacing-v3`` with the paper's actions and observations.

    Three steering actions ``[-1, 0, 1]`` at constant ``gas``, no brake. The observation is the
    64-value grass mask, and the zoom-in frames are skipped. The limit of 1000 steps counts the
    skipped frames. A finished lap is a success; leaving the playfield is a failure.

    :param gas: the constant gas
    :param skip_frames: zoom-in frames skipped on reset
    :param render_mode: passed to ``CarRacing-v3``
    :param car_racing_kwargs: other ``CarRacing-v3`` arguments (``lap_complete_percent``,
        ``domain_randomize``; ``continuous`` is always true underneath)
    """
    env = gym.make("CarRacing-v3", continuous=True, render_mode=render_mode, **car_racing_kwargs)
    return GrassMaskObservation(SteeringActions(SkipZoomFrames(LapSuccess(env), skip_frames), gas=gas))
