"""The built-in tasks, registered with Gymnasium under ``sb3_eil/...`` (on ``import sb3_eil``).

The entry points are ``"module:attr"`` strings, as highway-env registers its own ids. So
registering imports no task module, and ``gym.make`` imports the one it makes. Their default
experts are in the table of :mod:`sb3_eil.experts.registry`.
"""

import difflib
import importlib
from collections.abc import Sequence

import gymnasium as gym

from sb3_eil.config.names import ConfigError

#: The motion-primitive driving tasks: env id -> entry point.
DRIVING_ENVS = {
    "sb3_eil/Hallway-v0": "sb3_eil.envs.driving:HallwayEnv",
    "sb3_eil/HallwayHard-v0": "sb3_eil.envs.driving:HallwayHardEnv",
    "sb3_eil/RightTurn-v0": "sb3_eil.envs.driving:RightTurnEnv",
    "sb3_eil/Track-v0": "sb3_eil.envs.driving:TrackEnv",
}

for _env_id, _entry_point in DRIVING_ENVS.items():
    gym.register(id=_env_id, entry_point=_entry_point)
gym.register(
    id="sb3_eil/CounterExample-v0", entry_point="sb3_eil.envs.counter_example:CounterExampleEnv", max_episode_steps=10
)
gym.register(id="sb3_eil/CarRacingSteer-v0", entry_point="sb3_eil.envs.car_racing:make_car_racing_steer")
gym.register(id="sb3_eil/HighwayKinematics-v0", entry_point="sb3_eil.envs.highway:highway_kinematics_env")
gym.register(id="sb3_eil/HighwayPixels-v0", entry_point="sb3_eil.envs.highway:highway_pixels_env")


def ensure_registered(env_id: str, packages: Sequence[str] = ()) -> None:
    """Import ``packages`` (and highway-env, for its ids) until ``env_id`` is registered.

    ``sb3-eil train`` and ``enjoy`` call it for ``--env`` and ``--gym-packages``, as the zoo does.

    :param env_id: the env id
    :param packages: modules that register env ids when imported
    :raises ConfigError: a package that does not import, or an id still unknown (with the closest ones)
    """
    for package in packages:
        try:
            importlib.import_module(package)
        except ImportError as error:
            raise ConfigError(
                f"--gym-packages {package}: cannot import it ({error}); name a module that registers env ids "
                "(installed, or on the path)"
            ) from None
    if env_id not in gym.registry:
        import highway_env  # noqa: F401  (registers highway-fast-v0 & co.)
    if env_id not in gym.registry:
        close = ", ".join(difflib.get_close_matches(env_id, list(gym.registry), n=3)) or "none close"
        raise ConfigError(
            f"{env_id!r} is not a registered env id (closest: {close}); register it or use --gym-packages"
        )
