"""The refit between episodes (issue 13's target: a person never waits for the learner), measured
side by side in one run: the linear head (the driving tasks' ``ActionFeaturePolicy`` on (64, 5)
features) refitted by the default minibatch Adam (100 steps of 256) and by ``refit="lbfgs"``
(at most 100 loss evaluations, the default ``gradient_steps``, or 10), and an MLP
(``MlpPolicy``, [64, 64], on the same features flattened) by the default refit.

For each row count: fill each learner's buffer, fit once (the refit that came before, timed as
"first"), then ``--repeats`` times append one episode (60 rows) and time the warm-started
refit, as between the episodes of a teleop run; the learners take turns. Prints the median
(and range) of those refits, the first fit, and the exact loss after the last
(``evaluate_loss``: eq. 14 on all rows), also relative to the linear head's optimum on those
rows (L-BFGS run far past its tolerance); the targets at 1e4 rows are <= 100 ms for the linear
head and <= 1 s for the MLP. One torch thread; the load average is printed before and after,
since a busy machine slows every figure alike.

``--data driving`` takes the episodes from EIL itself on RightTurn (the rows of a short run, its
takeovers, GOOD, BAD and INTERVENTION labels, in 60-row pieces) instead of the synthetic pool
of random features: the refit a teleop session sees.

Run: ``python benchmarks/bench_refit.py [--rows 1000 10000 100000] [--repeats 7] [--data driving]``
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any
from unittest import mock

import numpy as np
import torch as th
from bench_algorithms import fill, synthetic_episodes, synthetic_model

from sb3_eil import EIL

#: the learners compared: a name, the model's keyword arguments, the target at 1e4 rows (s)
LEARNERS: tuple[tuple[str, dict[str, Any], float], ...] = (
    ("linear, Adam (default)", {}, 0.1),
    ("linear, L-BFGS", {"refit": "lbfgs"}, 0.1),
    ("linear, L-BFGS, 10 evals", {"refit": "lbfgs", "gradient_steps": 10}, 0.1),
    ("MLP [64, 64], Adam", {"policy": "MlpPolicy"}, 1.0),
)
#: the reference optimum of the linear head: L-BFGS run far past the refit's tolerance
OPTIMUM_EVALUATIONS, OPTIMUM_TOLERANCE = 300, 1e-8


def driving_episodes(length: int = 60, iterations: int = 60) -> list[tuple[np.ndarray, ...]]:
    """A pool of ``length``-row pieces of EIL's own rows on RightTurn (cheap refits while collecting)."""
    model = EIL("sb3_eil/RightTurn-v0", gradient_steps=1, validation_set=None, seed=0, device="cpu")
    model.learn(n_iterations=iterations)
    buffer = model.replay_buffer
    fields = [buffer.array(name) for name in ("observations", "actions", "learner_actions", "expert_actions", "labels")]
    return [tuple(f[k : k + length] for f in fields) for k in range(0, buffer.size() - length + 1, length)]


def make_model(kwargs: dict[str, Any]) -> EIL:
    """EIL on RightTurn's spaces (64 actions, (64, 5) features), no validation set."""
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", None)
    if policy is None:
        return synthetic_model(**kwargs)
    return EIL(policy, "sb3_eil/RightTurn-v0", validation_set=None, seed=0, device="cpu", **kwargs)


def refit_times(
    n_rows: int, repeats: int, pool: list[tuple[np.ndarray, ...]]
) -> tuple[list[dict[str, Any]], list[EIL]]:
    """Per learner: the first fit on ``n_rows`` rows, then ``repeats`` refits each after one
    more episode (the learners take turns, so a change in the machine's load hits them alike):
    their times (s), the exact loss after the last, and the parameter updates per refit; and
    the models."""
    models = [make_model(kwargs) for _, kwargs, _ in LEARNERS]
    results: list[dict[str, Any]] = []
    for model in models:
        fill(model, n_rows, pool)
        start = time.perf_counter()
        model.train(model.gradient_steps, model.batch_size)
        results.append({"first": time.perf_counter() - start, "times": [], "updates": model._n_updates})
    for k in range(repeats):
        for model, result in zip(models, results, strict=True):
            model.replay_buffer.add_episode(*pool[k % len(pool)], iteration=0)
            start = time.perf_counter()
            model.train(model.gradient_steps, model.batch_size)
            result["times"].append(time.perf_counter() - start)
    for model, result in zip(models, results, strict=True):
        result["loss"] = model.evaluate_loss().loss.item()
        result["updates"] = (model._n_updates - result["updates"]) / repeats
    return results, models


def optimum(model: EIL) -> float:
    """The exact loss at the optimum of an L-BFGS model's rows (the model is refitted to it)."""
    with mock.patch("sb3_eil.common.base.LBFGS_TOLERANCE", OPTIMUM_TOLERANCE):
        model.train(OPTIMUM_EVALUATIONS)
    return model.evaluate_loss().loss.item()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--data", choices=("synthetic", "driving"), default="synthetic")
    args = parser.parse_args()
    th.set_num_threads(1)
    pool = synthetic_episodes() if args.data == "synthetic" else driving_episodes()
    print(f"episodes: {args.data} ({len(pool)} in the pool)")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    print(f"refit after one more episode, median (min - max) of {args.repeats}; first fit; updates per refit")
    print(f"{'rows':>7}  {'learner':<26} {'refit ms':>22}  {'first ms':>9}  {'updates':>7}  {'exact loss':>10}")
    for n in args.rows:
        results, models = refit_times(n, args.repeats, pool)
        for (name, _, target), r in zip(LEARNERS, results, strict=True):
            ms = np.array(r["times"]) * 1e3
            median = float(np.median(ms))
            goal = f"  target <= {target * 1e3:.0f} ms: ratio {median / (target * 1e3):.2f}" if n == 10_000 else ""
            print(
                f"{int(n):>7}  {name:<26} {median:8.1f} ({ms.min():6.1f} - {ms.max():6.1f})"
                f"  {r['first'] * 1e3:9.1f}  {r['updates']:7.1f}  {r['loss']:10.5f}{goal}"
            )
        adam, lbfgs = results[0]["loss"], results[1]["loss"]
        best = optimum(models[1])
        print(
            f"{'':>7}  L-BFGS / Adam exact loss: {lbfgs / adam:.5f}; above the optimum {best:.5f} "
            f"({OPTIMUM_EVALUATIONS} evaluations at tolerance {OPTIMUM_TOLERANCE:g}): "
            f"Adam {(adam - best) / best:.1e}, L-BFGS {(lbfgs - best) / best:.1e} (relative)"
        )
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
