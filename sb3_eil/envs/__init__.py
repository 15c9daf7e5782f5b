"""The built-in tasks, registered with Gymnasium under ``sb3_eil/...`` with their default experts.

Each task module registers its env ids (``gymnasium.register``) and default experts
(``sb3_eil.experts.register_expert``) when imported.
"""

import sb3_eil.envs.car_racing
import sb3_eil.envs.counter_example
import sb3_eil.envs.driving
import sb3_eil.envs.highway  # noqa: F401
