"""What EIL's implicit feedback adds over HG-DAgger's explicit feedback on the driving tasks.

EIL and HG-DAgger are trained side by side in the benchmark's ``paper`` preset: the same very
bad start, one demonstration, 24 iterations. EIL's GOOD rows are the learner steps the expert
let pass, and its BAD rows those just before a takeover. HG-DAgger never saw those labels. The
script asks whether it already orders them. It prints the AUC of ``Q(s, a)`` of BAD rows above
GOOD rows: 1 when every BAD step costs more than every GOOD step, 0.5 for chance. The same AUC
of the expert's own cost ``Q_E = theta_E . f(s, a)`` says how separable the labels are in the
paper's function class at all.

It prints the share of BAD rows whose action the expert's own cost rates good enough
(``Q_E <= B_E``, the gate's threshold). A threshold expert lets a step pass only when it is. So
every BAD step before a takeover is one. It also prints how often the two final policies choose
the same primitive on EIL's visited states. For linear costs, it prints the direction of each
one's feature weights against the expert's ``theta_E``. The bias is left out, since the greedy
action ignores it. Last come the takeovers each had after the demonstration. A learner that is
never taken over gets no BAD row to learn from.

``--preset`` runs another preset (``neural``). AUCs are "-" where EIL has no BAD row.

Run::

    python perf/implicit_feedback.py --seeds 5 [--preset paper]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th
from scipy.stats import mannwhitneyu

from sb3_eil.benchmark.runs import RunSpec, build_env, build_model
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.envs.driving import default_expert

TASKS = ("sb3_eil/RightTurn-v0", "sb3_eil/HallwayHard-v0")


def train(algorithm: str, task: str, seed: int, iterations: int, preset: str) -> InterventionAlgorithm:
    """Train one algorithm in a preset of the benchmark.

    :param algorithm: the algorithm key
    :param task: the env id
    :param seed: the seed
    :param iterations: iterations after the demonstration
    :param preset: the benchmark's preset
    """
    spec = RunSpec(algorithm, task, preset, seed, iterations)
    settings = spec.settings()
    model = build_model(spec, settings, build_env(spec, settings))
    model.learn(n_iterations=iterations)
    return model


def costs(model: InterventionAlgorithm, observations: np.ndarray) -> np.ndarray:
    """The model's costs ``Q(s, .)`` of a batch of observations.

    :param model: the model
    :param observations: the batch
    """
    with th.no_grad():
        return model.policy(th.as_tensor(observations)).numpy()


def direction(weights: np.ndarray) -> np.ndarray:
    """A vector scaled to unit length.

    :param weights: the vector
    """
    return weights / np.linalg.norm(weights)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=24)
    parser.add_argument("--preset", default="paper")
    args = parser.parse_args()
    th.set_num_threads(1)
    theta = np.asarray(default_expert().theta, dtype=np.float64)
    theta_e = direction(theta[:-1])
    print(
        "task seed | EIL rows GOOD BAD | AUC(BAD > GOOD): EIL HG-DAgger expert | BAD rows Q_E <= B_E | same action | "
        "cos(theta, theta_E): EIL HG | takeovers after the demonstration: EIL HG"
    )
    summary: dict[str, list[tuple[float, ...]]] = {task: [] for task in TASKS}
    for task in TASKS:
        for seed in range(args.seeds):
            eil = train("eil", task, seed, args.iterations, args.preset)
            hg = train("hg_dagger", task, seed, args.iterations, args.preset)
            buffer = eil.replay_buffer
            obs, labels, actions = buffer.array("observations"), buffer.array("labels"), buffer.array("actions")
            learner = (labels & INTERVENTION) == 0
            good, bad = learner & ((labels & GOOD) > 0), learner & ((labels & BAD) > 0)
            pairs = bad.sum() * good.sum()
            row = []
            for model in (eil, hg):
                q = costs(model, obs)[np.arange(len(actions)), actions]
                row.append(mannwhitneyu(q[bad], q[good]).statistic / pairs if pairs else np.nan)
            q_e = obs[np.arange(len(actions)), actions] @ theta
            row.append(mannwhitneyu(q_e[bad], q_e[good]).statistic / pairs if pairs else np.nan)
            threshold = eil.get_env().get_attr("gate")[0].threshold
            row.append(float(np.mean(q_e[bad] <= threshold)) if bad.any() else np.nan)
            same = float(np.mean(costs(eil, obs).argmin(1) == costs(hg, obs).argmin(1)))
            cos = [
                float(direction(next(m.policy.q_net.parameters()).detach().numpy().ravel()[:-1]) @ theta_e)
                if m.policy.linear_head
                else np.nan
                for m in (eil, hg)
            ]
            takeovers = [sum(h["takeovers"] for h in m.history if not h["demonstration"]) for m in (eil, hg)]
            summary[task].append((*row, same, *cos, *takeovers))
            shown = " ".join("-" if np.isnan(v) else f"{v:.3f}" for v in row[:3])
            print(
                f"{task.split('/')[-1]} {seed} | {good.sum()} {bad.sum()} | {shown} | "
                f"{'-' if np.isnan(row[3]) else f'{row[3]:.3f}'} | {same:.3f} | {cos[0]:.3f} {cos[1]:.3f} | "
                f"{takeovers[0]} {takeovers[1]}",
                flush=True,
            )
    for task, values in summary.items():
        med = np.nanmedian(np.asarray(values, dtype=np.float64), axis=0)
        print(
            f"{task}: median AUC EIL {med[0]:.3f}, HG-DAgger {med[1]:.3f}, expert {med[2]:.3f}; BAD rows with "
            f"Q_E <= B_E {med[3]:.3f}; same action {med[4]:.3f}; cos to theta_E EIL {med[5]:.3f}, HG-DAgger "
            f"{med[6]:.3f}; takeovers after the demonstration EIL {med[7]:.1f}, HG-DAgger {med[8]:.1f} (nan: no value)"
        )


if __name__ == "__main__":
    main()
