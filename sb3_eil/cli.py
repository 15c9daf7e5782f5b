"""The ``sb3-eil`` command.

``sb3-eil demo`` is the main job on a built-in task: it learns with EIL (or a baseline) on a
motion-primitive driving task with its simulated expert, then prints what was learned.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import gymnasium as gym

from sb3_eil import BC, EIL, DAgger, HGDAgger
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.experts import make_expert
from sb3_eil.wrappers import InterventionWrapper

ALGOS = {"eil": EIL, "hg_dagger": HGDAgger, "dagger": DAgger, "bc": BC}


def demo(algo: str, env_id: str, iterations: int, seed: int, eval_episodes: int) -> None:
    """Learn on ``env_id`` for ``iterations`` iterations and print the run and the learner's evaluation."""
    model = ALGOS[algo](env_id, seed=seed)
    print(
        f"{type(model).__name__} on {env_id}: {iterations} iterations after {model.n_demo_episodes} expert demonstration(s)"
    )
    model.learn(n_iterations=iterations)
    print(f"{'iteration':>9} {'takeovers':>9} {'expert samples':>14} {'total samples':>13} {'suboptimality':>13}")
    for h in model.history:
        sub = "-" if h["suboptimality"] is None else f"{h['suboptimality']:.4f}"
        label = "demo" if h["demonstration"] else h["iteration"]
        print(f"{label:>9} {h['interventions']:>9} {h['expert_samples']:>14} {h['total_samples']:>13} {sub:>13}")
    result = evaluate_interventions(
        model, InterventionWrapper(gym.make(env_id), make_expert(env_id)), eval_episodes, seed=1000
    )
    print(
        f"the learner alone on {eval_episodes} new episodes: {result['takeovers']:.0f} would-be takeovers, "
        f"{result['failures']:.0f} failures, {result['takeover_rate']:.1%} of steps the expert would have driven"
    )
    if hasattr(model.policy.q_net[0], "weight") and model.policy.q_net[0].weight.numel() < 16:
        print("learned weights:", [round(float(w), 3) for w in model.policy.q_net[0].weight.data.view(-1)])


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="sb3-eil", description="Learning from expert interventions with Stable-Baselines3"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("demo", help="learn on a built-in task with its simulated expert and print the result")
    run.add_argument("--algo", choices=sorted(ALGOS), default="eil")
    run.add_argument("--env", default="sb3_eil/RightTurn-v0")
    run.add_argument("--iterations", type=int, default=EIL.default_iterations)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--eval-episodes", type=int, default=5)
    args = parser.parse_args(argv)
    if args.command == "demo":
        demo(args.algo, args.env, args.iterations, args.seed, args.eval_episodes)


if __name__ == "__main__":
    main()
