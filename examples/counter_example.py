"""EIL against HG-DAgger on the paper's Appendix B counter-example (docs/counter_example.md).

Run: ``python examples/counter_example.py``
"""

import gymnasium as gym
import numpy as np

from sb3_eil import EIL, HGDAgger
from sb3_eil.envs.counter_example import LEFT, counter_example_expert
from sb3_eil.wrappers import InterventionWrapper

ENV = "sb3_eil/CounterExample-v0"
# theta[2 s + a] = Q(s, a): Left is cheaper at s0, so the learner starts in the trap
TRAP = [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
NAMES = ("L", "R")


def tabular(model) -> str:
    q = model.policy.q_net[0].weight.data.view(4, 2).numpy()
    return ", ".join(f"(s{s}, {NAMES[int(np.argmin(q[s]))]})" for s in (0, 1))


for algorithm in (EIL, HGDAgger):
    kwargs = {"alpha_l": 1, "alpha_e": 1} if algorithm is EIL else {}
    model = algorithm(ENV, n_demo_episodes=0, initial_parameters=TRAP, seed=0, **kwargs)
    model.learn(n_iterations=6)
    takeovers = [h["takeovers"] for h in model.history]
    print(f"{algorithm.__name__:>9}: takeovers per iteration {takeovers}, policy {tabular(model)}")

env = InterventionWrapper(gym.make(ENV), counter_example_expert())
obs, _ = env.reset(seed=0)
_, _, _, _, info = env.step(LEFT)
_, _, _, _, info = env.step(LEFT)
print(
    f"entering s1: intervened={info['intervened']}, expert_cost={info['expert_cost']}, expert_action={NAMES[info['expert_action']]}"
)
