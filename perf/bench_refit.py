"""The refit against the exact optimum of eq. (14), and its time, side by side in one run.

For each row count, each learner's buffer is filled and fitted once ("first"). Then ``--repeats``
times, one episode (60 rows) is appended and the warm-started refit timed, as between the
episodes of a teleop run. The learners take turns, so a change in load hits them alike. After
the last refit, the linear heads' loss is computed in float64 on their hinges
(:mod:`sb3_eil.common.hinges`). It is compared with the optimum of the linear program on those
rows (``exact_optimum``: HiGHS, one program, its time printed too).

Targets:

- the default linear refit (L-BFGS) within ``max(1e-3 x optimum, 1e-6)`` of the optimum at every row count;
- the default linear refit at most 100 ms at 1e4 rows;
- the MLP's default refit (epochs until the loss stops improving) at most 1 s at 1e4 rows.

The linear learner is the driving tasks' ``ActionFeaturePolicy`` on (64, 5) features. It runs
the default refit (``refit="auto"``: L-BFGS) and the exact refit (``refit="exact"``:
constraint generation from the current weights). It also runs the minibatch refit
(``refit="minibatch"``, 100 Adam steps of 256). ``MlpPolicy`` ([64, 64], on the same features
flattened) runs the default refit (epochs) and 100 Adam steps. Torch runs one thread. The load
average is printed before and after, since a busy machine slows every figure alike.

``--data driving`` (the default) takes 60-row pieces of EIL's rows on RightTurn. That run takes
one Adam step per refit, so its learner keeps being taken over: GOOD, BAD and INTERVENTION rows.
``--data synthetic`` takes a pool of random features.

Run: ``python perf/bench_refit.py [--rows 1000 10000 100000] [--repeats 7] [--data driving]``
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np
import torch as th
from bench_algorithms import fill, synthetic_episodes, synthetic_model

from sb3_eil import EIL

#: the learners compared: a name, the model's keyword arguments, the target at 1e4 rows (s)
LEARNERS: tuple[tuple[str, dict[str, Any], float | None], ...] = (
    ("linear, L-BFGS (default)", {}, 0.1),
    ("linear, exact LP", {"refit": "exact"}, None),
    ("linear, 100 Adam steps (before)", {"refit": "minibatch", "gradient_steps": 100}, None),
    ("MLP [64, 64], epochs (default)", {"policy": "MlpPolicy"}, 1.0),
    ("MLP [64, 64], 100 Adam steps", {"policy": "MlpPolicy", "refit": "minibatch", "gradient_steps": 100}, None),
)


def driving_episodes(length: int = 60, iterations: int = 60) -> list[tuple[np.ndarray, ...]]:
    """A pool of ``length``-row pieces of EIL's own rows on RightTurn, collected with cheap refits.

    :param length: rows per piece
    :param iterations: EIL's iterations
    """
    model = EIL("sb3_eil/RightTurn-v0", refit="minibatch", gradient_steps=1, validation_set=None, seed=0, device="cpu")
    model.learn(n_iterations=iterations)
    buffer = model.replay_buffer
    fields = [buffer.array(name) for name in ("observations", "actions", "learner_actions", "expert_actions", "labels")]
    return [tuple(f[k : k + length] for f in fields) for k in range(0, buffer.size() - length + 1, length)]


def make_model(kwargs: dict[str, Any]) -> EIL:
    """EIL on RightTurn's spaces (64 actions, (64, 5) features), no validation set.

    :param kwargs: the learner's arguments (``policy`` among them, or the linear default)
    """
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", None)
    if policy is None:
        return synthetic_model(**kwargs)
    return EIL(policy, "sb3_eil/RightTurn-v0", validation_set=None, seed=0, device="cpu", **kwargs)


def refit_times(
    n_rows: int, repeats: int, pool: list[tuple[np.ndarray, ...]]
) -> tuple[list[dict[str, Any]], list[EIL]]:
    """Per learner, the first fit on ``n_rows`` rows, then ``repeats`` refits, each after one more episode.

    The learners take turns, so a change in the machine's load hits them alike.

    :param n_rows: the rows of the first fit
    :param repeats: the refits timed
    :param pool: the episodes to append
    :return: per learner its times (s), the exact loss after the last refit and the parameter
        updates per refit; and the models
    """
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
        result["loss"] = exact_loss(model)
        result["updates"] = (model._n_updates - result["updates"]) / repeats
    return results, models


def exact_loss(model: EIL) -> float:
    """Eq. (14) at the model's weights: in float64 on its hinges for a linear head, else ``evaluate_loss``.

    :param model: the model
    """
    if not model.policy.linear_head:
        return model.evaluate_loss().loss.item()
    theta = th.nn.utils.parameters_to_vector(model.trainable_parameters()).detach().double().numpy()
    return model._hinges(None, model.replay_buffer.label_counts()).value(theta)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--data", choices=("synthetic", "driving"), default="driving")
    args = parser.parse_args()
    th.set_num_threads(1)
    pool = synthetic_episodes() if args.data == "synthetic" else driving_episodes()
    print(f"episodes: {args.data} ({len(pool)} in the pool)")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    print(f"refit after one more episode, median (min - max) of {args.repeats}; first fit; updates per refit")
    header = f"{'rows':>7}  {'learner':<34} {'refit ms':>22}  {'first ms':>9}  {'updates':>7}  {'exact loss':>12}"
    print(header)
    for n in args.rows:
        results, models = refit_times(n, args.repeats, pool)
        started = time.perf_counter()
        optimum = models[0].exact_optimum()
        lp_seconds = time.perf_counter() - started
        for (name, _, target), r in zip(LEARNERS, results, strict=True):
            ms = np.array(r["times"]) * 1e3
            median = float(np.median(ms))
            goal = (
                f"  target <= {target * 1e3:.0f} ms: ratio {median / (target * 1e3):.2f}"
                if target and n == 10_000
                else ""
            )
            print(
                f"{int(n):>7}  {name:<34} {median:8.1f} ({ms.min():6.1f} - {ms.max():6.1f})"
                f"  {r['first'] * 1e3:9.1f}  {r['updates']:7.1f}  {r['loss']:12.7g}{goal}"
            )
        tolerance = max(1e-3 * optimum.value, 1e-6)
        gaps = ", ".join(
            f"{name.split(',')[1].strip()} {r['loss'] - optimum.value:.2g}"
            for (name, _, _), r in zip(LEARNERS[:3], results[:3], strict=True)
        )
        met = "met" if results[0]["loss"] - optimum.value <= tolerance else "MISSED"
        print(
            f"{'':>7}  LP optimum {optimum.value:.7g} ({optimum.n_hinges} hinges merged, {lp_seconds:.2f} s); "
            f"above it: {gaps}; target gap <= {tolerance:.2g} for the default: {met}"
        )
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
