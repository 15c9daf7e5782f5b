"""The built-in tasks, registered with Gymnasium under ``sb3_eil/...`` (on ``import sb3_eil``).

The entry points are ``"module:attr"`` strings, as highway-env registers its own ids, so
registering imports no task module (no OpenCV, Box2D, scipy or highway-env): ``gym.make``
imports the one it makes. Their default experts are in the table of
:mod:`sb3_eil.experts.registry`.
"""

import gymnasium as gym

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
