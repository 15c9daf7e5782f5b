"""Motion-primitive driving (the paper's MuSHR setup, section 5.1): Hallway, HallwayHard, RightTurn, Track.

``gymnasium.make("sb3_eil/RightTurn-v0", config={...})`` builds a task. Its default expert,
``make_expert(env_id)``, is a linear cost over the same features as the learner's.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_eil.envs import DRIVING_ENVS  # noqa: F401  (the ids, registered by the package; read by the benchmarks)
from sb3_eil.envs.primitives import bicycle_step, build_library
from sb3_eil.envs.projection import hold_distances, nearest_primitive
from sb3_eil.envs.scenarios import HALLWAY, HALLWAY_HARD, RIGHT_TURN, TRACK, DrivingMap
from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.experts.registry import driving_expert as default_expert  # noqa: F401  (made lazily below)

#: Column names of the feature matrix, in order.
FEATURE_NAMES = ("boundary", "curvature", "proximity", "path_distance", "bias")

#: The simulated expert's weights ``theta_E`` over :data:`FEATURE_NAMES` (hand-tuned, see docs/tasks.md).
EXPERT_THETA = (10.0, 0.2, 2.0, 1.0, -2.0)

#: The simulated expert's takeover threshold ``B_E`` on ``theta_E . f(s, a_learner)``.
EXPERT_THRESHOLD = 0.0

#: The paper's "very bad initial parameters, the same for every algorithm" (section 5.1):
#: ``-theta_E / |theta_E|``, which drives into a wall within 4-8 steps. Unit norm, so that the
#: first refits learn from the data instead of undoing the start (docs/tasks.md).
BAD_THETA: tuple[float, ...] = tuple(-w / math.hypot(*EXPERT_THETA) for w in EXPERT_THETA)


class PrimitiveDrivingEnv(gym.Env):
    """A 1/10-scale car choosing one of 64 motion primitives each step, on a map with a reference path.

    **Action**: ``Discrete(n_primitives)``, an index into the primitive library
    (:func:`~sb3_eil.envs.primitives.build_library`). Index 0 is the hardest right turn, the last
    the hardest left. The step executes the first steering control of the chosen primitive for
    one ``dt`` at constant ``speed`` (receding horizon).

    **Observation** (``config["observation"] == "features"``, the default): the matrix
    ``f(s, a)`` of shape ``(n_primitives, 5)``, float32, row ``a`` for primitive ``a``. Each
    column is a mean over the primitive's ``H`` predicted states, and higher is worse
    (docs/tasks.md defines them):

    - ``boundary``: the fraction of states whose disc overlaps a wall or obstacle;
    - ``curvature``: the absolute curvature, 1 at full lock;
    - ``proximity``: 1 at contact with an obstacle, 0 beyond ``proximity_range``;
    - ``path_distance``: the distance to the reference path, saturating at ``path_range``;
    - ``bias``: 1.

    ``metadata["action_features"]`` is true, so ``ActionFeaturePolicy`` reads it directly.
    With ``config["observation"] == "pose"``, the observation is ``[x, y, cos(heading),
    sin(heading), speed, steering]`` for MLP learners. The expert then reads the features
    through ``expert_obs=sb3_eil.envs.driving.action_features``.

    **Episode**: it starts at the path's start, offset by up to ``start_lateral_noise`` and
    turned by up to ``start_heading_noise``. A collision terminates it as a failure; reaching the
    end of the path, as a success (``info["is_success"]``). It is truncated after ``max_steps``.

    **Reward**: the fraction of the path gained this step, minus ``collision_penalty`` on a
    collision. It serves SB3's and the zoo's evaluation tools; the algorithms never read it.

    **Continuous steering** (the paper's section 5.1): :meth:`override_steering` makes the next
    step execute a steering angle instead of the primitive's first control. The projection of a
    continuous expert's controls reads :meth:`nearest_primitive`, :meth:`hold_distances` and
    :meth:`primitive_paths`.

    **Info**: ``pose`` (x, y, heading), ``steering`` (executed, rad), ``steering_override``,
    ``collision``, ``obstacle_distance`` (m, from the car's centre), ``path_distance`` (m),
    ``progress`` (fraction of the path done) and ``is_success``.

    :param config: overrides of :meth:`default_config` (a plain dict; unknown keys are errors)
    :param render_mode: ``"rgb_array"`` or ``"human"`` (a pygame window)
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 5, "action_features": True}
    action_space: spaces.Discrete
    observation_space: spaces.Box

    def __init__(self, config: dict[str, Any] | None = None, render_mode: str | None = None) -> None:
        self.config = self.default_config()
        unknown = set(config or {}) - set(self.config)
        if unknown:
            raise KeyError(f"unknown config keys {sorted(unknown)}; known: {sorted(self.config)}")
        self.config.update(config or {})
        if self.config["observation"] not in ("features", "pose"):
            raise ValueError(f"config['observation']={self.config['observation']!r}: use 'features' or 'pose'")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: use one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        cfg = self.config
        self.metadata = {
            **self.metadata,
            "render_fps": 1.0 / cfg["dt"],  # real time
            "action_features": cfg["observation"] == "features",
        }

        self.library = build_library(
            n_primitives=cfg["n_primitives"],
            horizon=cfg["horizon"],
            switch_step=cfg["switch_step"],
            max_steering=cfg["max_steering"],
            speed=cfg["speed"],
            wheelbase=cfg["wheelbase"],
            dt=cfg["dt"],
        )
        shift = np.asarray(cfg["obstacle_shift"], dtype=np.float64)
        if shift.shape != (2,) or not np.all(np.isfinite(shift)) or np.any(shift < 0):
            raise ValueError(f"config['obstacle_shift']={cfg['obstacle_shift']!r}: give [dx, dy] >= 0 in metres")
        self._obstacle_shift = shift
        self._build_map(cfg["obstacles"])
        self._constant = np.zeros((self.library.n_primitives, len(FEATURE_NAMES)), dtype=np.float32)
        self._constant[:, 1] = np.minimum(self.library.curvature(), 1.0)
        self._constant[:, 4] = 1.0
        self._local = np.ascontiguousarray(self.library.states[..., :2].reshape(-1, 2).T)
        self._starts = np.arange(0, self._local.shape[1], self.library.horizon)

        self.action_space = spaces.Discrete(self.library.n_primitives)
        if cfg["observation"] == "features":
            self.observation_space = spaces.Box(0.0, 1.0, (self.library.n_primitives, len(FEATURE_NAMES)), np.float32)
        else:
            x0, x1, y0, y1 = self.map.extent
            low = np.array([x0, y0, -1.0, -1.0, 0.0, -cfg["max_steering"]])
            high = np.array([x1, y1, 1.0, 1.0, cfg["speed"], cfg["max_steering"]])
            self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

        self.pose = np.zeros(3)
        self.steering = 0.0
        self.steps = 0
        self._path_index = 0
        self._last_choice: tuple[np.ndarray, int] | None = None
        self._override: float | None = None
        self._window: Any = None
        self._clock: Any = None
        self._background: Any = None

    def _build_map(self, obstacles: Any) -> None:
        """Rasterise the map with ``obstacles`` and read the features' distance fields off it."""
        cfg = self.config
        self.map = DrivingMap(
            {**cfg, "obstacles": obstacles},
            resolution=cfg["resolution"],
            path_extension=cfg["horizon"] * cfg["speed"] * cfg["dt"] + 0.5,
        )
        clearance = self.map.clearance.ravel() - cfg["car_radius"]
        self._clearance = self.map.clearance.ravel()
        self._path_distance = self.map.path_distance.ravel()
        fields = np.zeros((clearance.size, len(FEATURE_NAMES)), dtype=np.float32)
        fields[:, 0] = clearance < 0
        fields[:, 2] = np.clip(1.0 - clearance / cfg["proximity_range"], 0.0, 1.0)
        fields[:, 3] = np.minimum(self._path_distance / cfg["path_range"], 1.0)
        self._fields = fields
        self._background = None  # drawn again from the new map

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The configuration keys and their defaults (scenario subclasses set the geometry).

        - ``observation``: ``"features"`` (the ``(64, 5)`` matrix) or ``"pose"``
        - ``max_steps``: episode length limit (truncation), 70
        - ``speed`` (1.0 m/s), ``dt`` (0.2 s): 0.2 m per step
        - ``wheelbase`` (0.33 m), ``max_steering`` (0.34 rad): MuSHR's car
        - ``n_primitives`` (64), ``horizon`` (15), ``switch_step`` (5): the library
        - ``car_radius``: the car as a disc for collisions and the boundary feature, 0.25 m
        - ``proximity_range``: clearance (m) at which the proximity feature reaches 0, 1.0
        - ``path_range``: path distance (m) at which the path feature saturates at 1, 1.0
        - ``start_lateral_noise`` (0.2 m), ``start_heading_noise`` (0.1 rad): uniform start offsets
        - ``obstacle_shift``: ``[dx, dy]`` (m), ``[0, 0]``; each reset moves all obstacles by one
          uniform draw in ``[-dx, dx] x [-dy, dy]``
        - ``collision_penalty``: subtracted from the reward on a collision, 1.0
        - ``resolution``: cell size of the distance fields, 0.05 m
        - ``free``, ``obstacles``, ``path``, ``closed_path``: the geometry
          (:mod:`sb3_eil.envs.scenarios`); the base class has the hallway's
        """
        return {
            "observation": "features",
            "max_steps": 70,
            "speed": 1.0,
            "dt": 0.2,
            "wheelbase": 0.33,
            "max_steering": 0.34,
            "n_primitives": 64,
            "horizon": 15,
            "switch_step": 5,
            "car_radius": 0.25,
            "proximity_range": 1.0,
            "path_range": 1.0,
            "start_lateral_noise": 0.2,
            "start_heading_noise": 0.1,
            "obstacle_shift": [0.0, 0.0],
            "collision_penalty": 1.0,
            "resolution": 0.05,
            **HALLWAY,
        }

    # -- features ------------------------------------------------------------------------------
    def action_features(self) -> np.ndarray:
        """The feature matrix ``f(s, a)`` of the current state, shape ``(n_primitives, 5)``."""
        rotation, offset = self.map.grid_transform(self.pose)
        values = self._fields.take(self.map.flat_index(rotation @ self._local + offset), axis=0)
        return np.add.reduceat(values, self._starts, axis=0) / self.library.horizon + self._constant

    def _observation(self) -> np.ndarray:
        if self.config["observation"] == "features":
            return self.action_features()
        x, y, heading = self.pose
        obs = [x, y, math.cos(heading), math.sin(heading), self.config["speed"], self.steering]
        return np.clip(np.array(obs, dtype=np.float32), self.observation_space.low, self.observation_space.high)

    def _info(self, collision: bool, success: bool, overridden: bool = False) -> dict[str, Any]:
        cell = self.map.cell_of(self.pose[0], self.pose[1])
        return {
            "pose": self.pose.copy(),
            "steering": self.steering,
            "steering_override": overridden,
            "collision": collision,
            "obstacle_distance": float(self._clearance[cell]),
            "path_distance": float(self._path_distance[cell]),
            "progress": float(self.map.path_arc[self._path_index] / self.map.path_length),
            "is_success": success,
        }

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        cfg = self.config
        if np.any(self._obstacle_shift > 0) and len(cfg["obstacles"]):
            offset = self.np_random.uniform(-self._obstacle_shift, self._obstacle_shift)
            self._build_map(
                (np.asarray(cfg["obstacles"], dtype=np.float64).reshape(-1, 4) + np.tile(offset, 2)).tolist()
            )
        start, nxt = self.map.waypoints[0], self.map.waypoints[1]
        heading = math.atan2(nxt[1] - start[1], nxt[0] - start[0])
        lateral = self.np_random.uniform(-cfg["start_lateral_noise"], cfg["start_lateral_noise"])
        turn = self.np_random.uniform(-cfg["start_heading_noise"], cfg["start_heading_noise"])
        normal = np.array([-math.sin(heading), math.cos(heading)])
        self.pose = np.array([*(start + lateral * normal), heading + turn])
        self.steering = 0.0
        self.steps = 0
        self._path_index = 0
        self._last_choice = None
        self._override = None
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(collision=False, success=False)

    def override_steering(self, steering: float) -> None:
        """Execute ``steering`` (rad) on the next :meth:`step` instead of its primitive's first control.

        It holds for one step, clipped to ``max_steering``: a continuous expert overrides each
        step it drives.

        :param steering: the steering angle, rad (positive turns left)
        """
        value = float(steering)
        if not math.isfinite(value):
            raise ValueError(f"steering={steering!r} is not a finite angle: pass the steering in rad")
        limit = self.config["max_steering"]
        self._override = min(max(value, -limit), limit)

    def nearest_primitive(self, steering: float) -> int:
        """The primitive nearest to holding ``steering`` (:func:`~sb3_eil.envs.projection.nearest_primitive`).

        :param steering: the steering angle, rad
        """
        return nearest_primitive(self.library.controls, steering)

    def hold_distances(self, steering: float) -> np.ndarray:
        """Each primitive's distance to holding ``steering`` (:func:`~sb3_eil.envs.projection.hold_distances`).

        :param steering: the steering angle, rad
        """
        return hold_distances(self.library.controls, steering)

    def step(self, action: int) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        cfg = self.config
        overridden, self._override = self._override, None
        if overridden is not None:
            self._last_choice = None  # no primitive was chosen: none is drawn
            self.steering = overridden
            x, y, heading = bicycle_step(self.pose, overridden, cfg["speed"], cfg["wheelbase"], cfg["dt"])
        else:
            self._last_choice = (self.pose.copy(), int(action))
            self.steering = float(self.library.controls[int(action), 0])
            # Executing the first control moves the car to the primitive's first predicted state.
            dx, dy, turn = self.library.states[int(action), 0]
            x, y, heading = self.pose
            c, s = math.cos(heading), math.sin(heading)
            x, y, heading = x + c * dx - s * dy, y + s * dx + c * dy, heading + turn
        self.pose = np.array([x, y, math.remainder(heading, math.tau)])
        self.steps += 1

        before = self._path_index
        self._path_index = self._nearest_path_index()
        collision = bool(self._clearance[self.map.cell_of(self.pose[0], self.pose[1])] < cfg["car_radius"])
        success = not collision and self._path_index == len(self.map.path_arc) - 1
        reward = (self.map.path_arc[self._path_index] - self.map.path_arc[before]) / self.map.path_length
        reward -= cfg["collision_penalty"] * collision
        truncated = self.steps >= cfg["max_steps"] and not (collision or success)
        if self.render_mode == "human":
            self.render()
        info = self._info(collision, success, overridden is not None)
        return self._observation(), float(reward), collision or success, truncated, info

    def _nearest_path_index(self) -> int:
        """The nearest path sample within a window around the last one (so a lap cannot jump)."""
        lo = max(self._path_index - 10, 0)
        window = self.map.path_points[lo : self._path_index + 40]
        return lo + int(np.argmin(np.sum((window - self.pose[:2]) ** 2, axis=1)))

    # -- rendering -----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        import pygame

        scale = self._scale()
        x0, _, _, y1 = self.map.extent

        def to_px(xy: np.ndarray) -> list[tuple[float, float]]:
            return [((px - x0) * scale, (y1 - py) * scale) for px, py in np.asarray(xy).reshape(-1, 2)]

        if self._background is None:
            grey = np.where(self.map.free[::-1], 245, 70).astype(np.uint8)
            rgb = np.repeat(grey[..., None], 3, axis=2)
            surface = pygame.surfarray.make_surface(np.ascontiguousarray(rgb.transpose(1, 0, 2)))
            size = (
                round(self.map.shape[1] * self.map.resolution * scale),
                round(self.map.shape[0] * self.map.resolution * scale),
            )
            self._background = pygame.transform.scale(surface, size)
        canvas = self._background.copy()
        pygame.draw.lines(canvas, (60, 110, 220), self.map.closed, to_px(self.map.waypoints), 2)
        fan = self.primitive_paths()
        for path in fan:
            pygame.draw.lines(canvas, (170, 170, 170), False, to_px(path), 1)
        if self._last_choice is not None:
            pose, action = self._last_choice
            pygame.draw.lines(canvas, (220, 40, 40), False, to_px(self.primitive_paths(pose)[action]), 3)
        x, y, heading = self.pose
        c, s = math.cos(heading), math.sin(heading)
        corners = np.array([[0.22, 0.12], [0.22, -0.12], [-0.22, -0.12], [-0.22, 0.12]])
        body = corners @ np.array([[c, s], [-s, c]]) + (x, y)
        pygame.draw.polygon(canvas, (20, 20, 20), to_px(body))
        pygame.draw.circle(canvas, (220, 130, 0), to_px(self.pose[:2])[0], self.config["car_radius"] * scale, 1)

        if self.render_mode == "human":
            if self._window is None:
                pygame.display.init()
                self._window = pygame.display.set_mode(canvas.get_size())
                pygame.display.set_caption(type(self).__name__)
                self._clock = pygame.time.Clock()
            self._window.blit(canvas, (0, 0))
            pygame.event.pump()
            pygame.display.flip()
            self._clock.tick(self.metadata["render_fps"])
            return None
        return np.transpose(pygame.surfarray.array3d(canvas), (1, 0, 2))

    def _scale(self) -> float:
        """Pixels per metre: the map fits 900 x 700 pixels, at most 80 px/m."""
        width = self.map.shape[1] * self.map.resolution
        height = self.map.shape[0] * self.map.resolution
        return min(900 / width, 700 / height, 80.0)

    def primitive_paths(self, pose: np.ndarray | None = None) -> np.ndarray:
        """Every primitive's predicted positions from ``pose``, with the start: ``(n, H + 1, 2)``.

        :param pose: ``(x, y, heading)``; default the car's current pose
        """
        pose = self.pose if pose is None else np.asarray(pose, dtype=np.float64)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        world = self.library.states[..., :2] @ np.array([[c, s], [-s, c]]) + pose[:2]
        start = np.broadcast_to(pose[:2], (world.shape[0], 1, 2))
        return np.concatenate([start, world], axis=1)

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None


class HallwayEnv(PrimitiveDrivingEnv):
    """``sb3_eil/Hallway-v0``: a straight 1.6 m corridor, 12 m of path (about 60 steps); repetitive."""


class HallwayHardEnv(PrimitiveDrivingEnv):
    """``sb3_eil/HallwayHard-v0``: a 2.4 m corridor whose reference path runs through an obstacle's edge.

    The paper's Fig. 4 allows a path through obstacles. The key states (the box ahead) are about
    a quarter of the ~63 steps, and a pure path follower hits the box. ``max_steps`` stays 70.
    """

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {**super().default_config(), **HALLWAY_HARD}


class RightTurnEnv(PrimitiveDrivingEnv):
    """``sb3_eil/RightTurn-v0``: a sharp right corner whose reference path cuts the wall tip."""

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {**super().default_config(), **RIGHT_TURN}


class TrackEnv(PrimitiveDrivingEnv):
    """``sb3_eil/Track-v0``: one clockwise lap of a rectangular track (about 100 steps, limit 120)."""

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {**super().default_config(), **TRACK, "max_steps": 120}


def action_features(env: gym.Env) -> np.ndarray:
    """The feature matrix of a (wrapped) driving env: the expert's view for a ``pose`` learner.

    :param env: a driving env, possibly wrapped
    """
    return cast(PrimitiveDrivingEnv, env.unwrapped).action_features()


def driving_view(env: gym.Env) -> dict[str, np.ndarray]:
    """The view of an expert that steers by the pose and judges by the features (a ``PurePursuitExpert``'s).

    It is ``{"features": action_features(env), "pose": (x, y, heading)}``.

    :param env: a driving env, possibly wrapped
    """
    driving = cast(PrimitiveDrivingEnv, env.unwrapped)
    return {"features": driving.action_features(), "pose": driving.pose.copy()}


# default_expert is built on the experts' side, so importing a task loads no expert
__getattr__, __dir__ = lazy_attributes(__name__, {"default_expert": "sb3_eil.experts.registry:driving_expert"})
