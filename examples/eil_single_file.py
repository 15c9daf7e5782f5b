"""EIL in one file: Algorithm 1 of Spencer et al. (2021), "Expert Intervention Learning".

CleanRL style: the settings are the ``Args`` dataclass, which ``--help`` lists. ``train``
reads top to bottom as Algorithm 1::

    iteration 0: demonstrate n_demo_episodes expert episodes, refit  (section 5.1: one example)
    for n = 1 .. N:
        execute the greedy learner argmin_a Q(s, a); the expert takes over while the cost of
        the learner's action is above its threshold B_E
        label the episode GOOD / BAD / INTERVENTION (section 4.1) and aggregate it
        minimise l_B + lam * l_C on all data so far (eq. 14: Follow-the-Leader)
    return the best iterate on validation                            (Algorithm 1, last line)

It needs only gymnasium, numpy, torch, the env under test and two pure modules of sb3_eil,
``labeling`` and ``losses``; no Stable-Baselines3. The env is the paper's Appendix B
counter-example, with its expert. The gate is inline in ``run_episode``, three lines, not
``sb3_eil.wrappers.InterventionWrapper``. A robot replaces it with the takeover button or e-stop
that sets ``in_control``.

On your own task, replace the env, the expert and ``q_values``. The expert needs ``act``, and
``cost`` for the simulated gate and the validation (a human has none: return the last iterate).
``q_values`` may be any differentiable function with one cost per action.

Its refit is a fixed number of Adam steps on the exact loss. With the same settings it
reproduces ``sb3_eil.EIL(refit="minibatch")``: the same rows, weights and final loss
(tests/test_single_file.py). The library's default refit runs until the loss stops improving
(docs/algorithms.md, "The refit").

Run: ``python examples/eil_single_file.py`` (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch as th

from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, label_episode
from sb3_eil.common.losses import EILLoss, eil_loss
from sb3_eil.envs.counter_example import counter_example_expert

# theta[2 s + a] = Q(s, a) on the counter-example: Left is cheaper at s0, straight into s1,
# where the expert takes over (the appendix's trap, which HG-DAgger never leaves)
TRAP = (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class Args:
    env_id: str = "sb3_eil/CounterExample-v0"
    """the env (its expert is built in train): observations hold the features f(s, a), a row per action"""
    seed: int = 0
    """seed of the first env reset (the later resets continue its random stream)"""
    n_iterations: int = 8
    """learner episodes N, each followed by a refit"""
    n_demo_episodes: int = 1
    """expert episodes demonstrated and fitted first (section 5.1 gives every algorithm one)"""
    alpha_l: int = 1
    """learner steps before a takeover labelled BAD (the paper: 15, its MPC horizon)"""
    alpha_e: int = 1
    """first expert steps of a takeover also labelled BAD (the paper: 0)"""
    lam: float = 1.0
    """weight of the classification term l_C (0: learn from the takeovers alone, Corollary 1)"""
    bound: float = 0.0
    """the level set B: GOOD steps should have Q(s, a) <= B, BAD steps Q(s, a) > B"""
    margin: float = 1.0
    """hinge margin m (with m = 0 a zero Q gets no gradient from the strict inequalities)"""
    learning_rate: float = 1e-2
    """Adam's learning rate"""
    gradient_steps: int = 100
    """Adam steps per refit, each on the exact loss over all data (full batch)"""
    initial_theta: tuple[float, ...] = TRAP
    """starting weights (the paper starts every algorithm from the same bad ones)"""
    n_validation_episodes: int = 3
    """seeded expert episodes whose states form the validation set D_T (at least 1)"""
    validation_seed: int = 10_000
    """seed of the first validation episode (far from the training seed)"""


def q_values(theta: th.Tensor, obs: Any) -> th.Tensor:
    """Q(s, a) = theta . f(s, a) for every action: the paper's function class (a learned cost,
    lower is better, not a Bellman value). Shape (..., n_actions)."""
    return th.as_tensor(obs, dtype=th.float32) @ theta


def greedy(theta: th.Tensor, obs: Any) -> np.ndarray:
    """pi(s) = argmin_a Q(s, a); there is no exploration: the takeovers supply the hard states."""
    with th.no_grad():
        return q_values(theta, obs).argmin(dim=-1).numpy()


def run_episode(
    env: gym.Env, expert: Any, theta: th.Tensor, demonstrate: bool, seed: int | None
) -> tuple[list[tuple[np.ndarray, int, int, bool]], bool, int]:
    """One episode: the learner drives, and the expert takes over while the gate fires.

    In a demonstration the expert drives throughout. Returns the steps, whether the episode
    failed, and the number of takeovers."""
    obs, _ = env.reset(seed=seed)
    steps, in_control, takeovers = [], False, 0
    while True:
        learner_action, expert_action = int(greedy(theta, obs)), int(expert.act(obs))
        # the gate: the expert is in control while its cost of the learner's proposal is above
        # B_E; once it is not, the learner's own action executes this very step
        was_in_control = in_control
        in_control = demonstrate or expert.cost(obs, learner_action) > expert.default_threshold
        takeovers += int(in_control and not was_in_control and not demonstrate)
        action = expert_action if in_control else learner_action
        steps.append((np.array(obs), action, expert_action, in_control))  # a copy: envs may reuse obs
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            # a termination that is not a success is a failure: its last learner steps are BAD
            return steps, terminated and not info.get("is_success", False), takeovers


def loss_on(theta: th.Tensor, rows: dict[str, th.Tensor], args: Args) -> EILLoss:
    """Eq. (14) on all aggregated rows, exactly.

    It is one mean of l_B over the GOOD and BAD rows, plus lam times one mean of l_C over the
    INTERVENTION rows. An empty set counts 0."""
    labels = rows["labels"]
    return eil_loss(
        q_values(theta, rows["obs"]),
        rows["actions"],  # the a of the bounds constraints: the executed action
        rows["expert_actions"],  # the a_E of the ranking constraints
        labels,
        n_bounds=int(((labels & int(GOOD | BAD)) > 0).sum()),
        n_intervention=int(((labels & int(INTERVENTION)) > 0).sum()),
        lam=args.lam,
        bound=args.bound,
        margin=args.margin,
    )


def collect_validation_set(env: gym.Env, expert: Any, args: Args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """D_T: the states of seeded expert episodes, the expert's cost of every action and its action."""
    observations, costs, actions = [], [], []
    for k in range(args.n_validation_episodes):
        obs, _ = env.reset(seed=args.validation_seed + k)
        done = False
        while not done:
            observations.append(obs)
            costs.append([expert.cost(obs, a) for a in range(env.action_space.n)])
            actions.append(int(expert.act(obs)))
            obs, _, terminated, truncated, _ = env.step(actions[-1])
            done = terminated or truncated
    return np.stack(observations), np.array(costs), np.array(actions)


def suboptimality(theta: th.Tensor, validation: tuple[np.ndarray, np.ndarray, np.ndarray]) -> float:
    """Section 5.1's score: the mean over D_T of Q_E(s, pi(s)) - Q_E(s, pi_E(s))."""
    observations, costs, expert_actions = validation
    rows = np.arange(len(costs))
    return float(np.mean(costs[rows, greedy(theta, observations)] - costs[rows, expert_actions]))


class Result(NamedTuple):
    """What ``train`` returns: the weights best on validation, their loss, the record, the rows.

    The loss is eq. (14) on all rows. The record holds, per iteration, the expert samples so far,
    the takeovers, the loss and the suboptimality."""

    theta: th.Tensor
    loss: float
    history: list[dict[str, Any]]
    data: dict[str, list]


def train(args: Args) -> Result:
    """Algorithm 1 (see the module docstring), printing one line per iteration."""
    if args.n_demo_episodes + args.n_iterations < 1:
        raise ValueError("nothing to learn from: give n_iterations >= 1 (or n_demo_episodes >= 1)")
    if args.n_validation_episodes < 1:
        raise ValueError("an empty validation set scores nothing: give n_validation_episodes >= 1")
    env = gym.make(args.env_id)
    # the env's expert (change both together): act(obs) -> a_E, cost(obs, a) (here -V_E(s)) and
    # default_threshold B_E
    expert = counter_example_expert()
    theta = th.nn.Parameter(th.tensor(args.initial_theta, dtype=th.float32))
    # one optimizer for the whole run: each refit warm-starts from the last iterate (and Adam's
    # moments); fused=True as sb3_eil's policies, so that the test matches EIL exactly (any Adam will do)
    optimizer = th.optim.Adam([theta], lr=args.learning_rate, fused=True)
    validation = collect_validation_set(gym.make(args.env_id), expert, args)
    best = (suboptimality(theta, validation), theta.detach().clone())  # theta_1 is a candidate too
    data: dict[str, list] = {"obs": [], "actions": [], "expert_actions": [], "labels": []}
    history: list[dict[str, Any]] = []
    expert_samples, seed = 0, args.seed
    for iteration in range(0 if args.n_demo_episodes else 1, args.n_iterations + 1):
        demonstrate, takeovers = iteration == 0, 0
        for _ in range(args.n_demo_episodes if demonstrate else 1):
            steps, failed, episode_takeovers = run_episode(env, expert, theta, demonstrate, seed)
            seed = None  # only the first reset is seeded, as SB3's VecEnv does
            obs, actions, expert_actions, intervened = (list(column) for column in zip(*steps, strict=True))
            # a demonstration is expert data only: no state in it was judged bad
            labels = (
                [INTERVENTION] * len(steps)
                if demonstrate
                else label_episode(intervened, args.alpha_l, args.alpha_e, failed)
            )
            # aggregate (Algorithm 1): rows are never dropped, the refit sees all of them
            for name, column in zip(data, (obs, actions, expert_actions, labels), strict=True):
                data[name].extend(column)
            expert_samples += sum(intervened)  # an expert sample: the executed action was the expert's
            takeovers += episode_takeovers
        # Follow-the-Leader: minimise eq. (14) on everything aggregated so far
        rows = {name: th.as_tensor(np.array(column)) for name, column in data.items()}
        for _ in range(args.gradient_steps):
            optimizer.zero_grad()
            loss_on(theta, rows, args).loss.backward()
            optimizer.step()
        with th.no_grad():
            parts = loss_on(theta, rows, args)  # the exact loss after the refit, and its terms
        loss = parts.loss
        score = suboptimality(theta, validation)
        if score <= best[0]:  # on a tie the later iterate, fitted on more data, is kept
            best = (score, theta.detach().clone())
        history.append(dict(expert_samples=expert_samples, takeovers=takeovers, loss=loss.item(), suboptimality=score))
        print(
            f"iteration {iteration:2d}{' (demonstration)' if demonstrate else ''}: expert samples {expert_samples:3d}, "
            f"takeovers {takeovers}, loss {loss.item():.4f} (l_B {parts.bounds.item():.4f}, "
            f"l_C {parts.classification.item():.4f}), suboptimality {score:.3f}"
        )
    with th.no_grad():
        final = loss_on(best[1], rows, args).loss.item()
    return Result(best[1], final, history, data)


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: one ``--flag`` per field, its docstring as the help (as tyro)."""
    body = ast.parse(inspect.getsource(Args)).body[0].body  # type: ignore[attr-defined]
    pairs = itertools.pairwise(body)
    docs = {a.target.id: b.value.value for a, b in pairs if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)}
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    for field in dataclasses.fields(Args):
        several = isinstance(field.default, tuple)
        kind = type(field.default[0] if several else field.default)
        flag = "--" + field.name.replace("_", "-")
        parser.add_argument(
            flag, type=kind, nargs="+" if several else None, default=field.default, help=docs[field.name]
        )
    values = vars(parser.parse_args(argv))
    return Args(**{name: tuple(v) if isinstance(v, list) else v for name, v in values.items()})


if __name__ == "__main__":
    th.set_num_threads(1)  # tiny tensors: one thread is faster
    result = train(parse_args())
    print(f"returned theta {np.round(result.theta.numpy(), 4).tolist()}, loss {result.loss:.6f}")
