"""Experts with continuous controls (a steering wheel, an analogue stick, a scripted controller).

The learner ranks discrete motion primitives, while such an expert steers with a continuous
angle. In control, the wrapper executes its steering through the env's ``override_steering``.
It labels the steps the expert drove with the nearest primitive (the paper's section 5.1; see
:func:`sb3_eil.envs.projection.project_to_primitive`). :class:`PurePursuitExpert` is a scripted
one.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_eil.envs.projection import nearest_primitive
from sb3_eil.experts.base import Expert


class ContinuousExpert(Expert):
    """An expert that drives with a continuous steering angle, :meth:`act_continuous`.

    Subclasses implement :meth:`act_continuous`. :meth:`act` is its nearest primitive, given the
    library's ``controls``: a validation set's rollouts ask for it.

    :param controls: the primitive library's steering sequences ``(n_primitives, H)``, for :meth:`act`
    :param default_threshold: the cost above which this expert takes over by default
    """

    def __init__(self, controls: np.ndarray | None = None, default_threshold: float | None = None) -> None:
        super().__init__(default_threshold)
        self.controls = None if controls is None else np.asarray(controls, dtype=np.float64)

    def act_continuous(self, obs: Any) -> float:
        """The steering angle (rad) for one (unbatched) observation.

        :param obs: the observation, the expert's view
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement act_continuous(obs)")

    def act(self, obs: Any) -> int:
        if self.controls is None:
            raise ValueError(
                f"{self!r} has no discrete action without the primitive library: pass controls=env.library.controls"
            )
        return nearest_primitive(self.controls, self.act_continuous(obs))


class PurePursuitExpert(ContinuousExpert):
    """Pure pursuit of the reference path: steer toward the path point ``lookahead`` metres ahead.

    Its view is :func:`sb3_eil.envs.driving.driving_view` (``{"features", "pose"}``). It steers by
    the pose: ``phi = atan(2 L sin(alpha) / lookahead)``, clipped to ``max_steering``. ``L`` is
    the wheelbase and ``alpha`` the bearing of the target point in the car's frame. Its cost is
    ``base``'s on the features, so a gate takes over where ``base``'s would. Without a ``base``
    it has no cost. :meth:`for_env` builds it from a driving env.

    :param path: the reference path's points, shape ``(k, 2)``, in driving order
    :param wheelbase: the car's wheelbase (m)
    :param max_steering: the steering limit (rad)
    :param lookahead: distance along the path to the target point (m)
    :param closed: the path is a lap (the target wraps past the end)
    :param controls: the library's steering sequences, for the discrete :meth:`act`
    :param base: the expert whose cost judges the learner (``None``: no cost)
    """

    def __init__(
        self,
        path: np.ndarray,
        wheelbase: float,
        max_steering: float,
        lookahead: float = 0.6,
        closed: bool = False,
        controls: np.ndarray | None = None,
        base: Expert | None = None,
    ) -> None:
        super().__init__(controls, None if base is None else base.default_threshold)
        self.path = np.asarray(path, dtype=np.float64)
        if self.path.ndim != 2 or self.path.shape[0] < 2 or self.path.shape[1] != 2:
            raise ValueError(f"path has shape {self.path.shape}: pass the path's points as (k, 2) with k >= 2")
        if lookahead <= 0:
            raise ValueError(f"lookahead={lookahead} must be > 0 (metres along the path)")
        self.arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.path, axis=0), axis=1))])
        self.wheelbase, self.max_steering, self.lookahead, self.closed = wheelbase, max_steering, lookahead, closed
        self.base = base

    @classmethod
    def for_env(cls, env: gym.Env, lookahead: float = 0.6, base: Expert | None = None) -> PurePursuitExpert:
        """The pure pursuit of a driving env's reference path, with its car and primitive library.

        :param env: a motion-primitive driving env (:class:`~sb3_eil.envs.driving.PrimitiveDrivingEnv`), possibly wrapped
        :param lookahead: distance along the path to the target point (m)
        :param base: the expert whose cost judges the learner, e.g. the task's default expert
        """
        driving = env.unwrapped
        for name in ("map", "library", "config"):
            if not hasattr(driving, name):
                raise TypeError(f"{type(driving).__name__} is not a motion-primitive driving env (it has no {name!r})")
        config = driving.config  # type: ignore[attr-defined]
        return cls(
            driving.map.path_points,  # type: ignore[attr-defined]
            config["wheelbase"],
            config["max_steering"],
            lookahead,
            bool(driving.map.closed),  # type: ignore[attr-defined]
            driving.library.controls,  # type: ignore[attr-defined]
            base,
        )

    @property
    def has_cost(self) -> bool:
        return self.base is not None and self.base.has_cost

    def act_continuous(self, obs: Any) -> float:
        x, y, heading = (float(v) for v in np.asarray(self._part(obs, "pose"), dtype=np.float64))
        nearest = int(np.argmin(np.sum((self.path - (x, y)) ** 2, axis=1)))
        target_arc = self.arc[nearest] + self.lookahead
        if self.closed:
            target_arc %= self.arc[-1]
        target = self.path[min(int(np.searchsorted(self.arc, target_arc)), len(self.path) - 1)]
        dx, dy = target[0] - x, target[1] - y
        alpha = math.atan2(dy, dx) - heading
        steering = math.atan(2.0 * self.wheelbase * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6))
        return min(max(steering, -self.max_steering), self.max_steering)

    def cost(self, obs: Any, action: Any) -> float:
        if self.base is None:
            return super().cost(obs, action)
        return self.base.cost(self._part(obs, "features"), action)

    def costs(self, obs: Any, n_actions: int | None = None) -> np.ndarray:
        if self.base is None:
            return super().costs(obs, n_actions)
        return self.base.costs(self._part(obs, "features"), n_actions)

    def _part(self, obs: Any, key: str) -> Any:
        if not isinstance(obs, dict) or key not in obs:
            raise ValueError(
                f"PurePursuitExpert reads obs[{key!r}], got {type(obs).__name__}: wrap the env with "
                "expert_obs=sb3_eil.envs.driving.driving_view"
            )
        return obs[key]

    def __repr__(self) -> str:
        return f"PurePursuitExpert(lookahead={self.lookahead}, base={self.base!r})"
