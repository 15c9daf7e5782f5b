"""``sb3-eil demo``: learn on a built-in task with its simulated expert, then show what was learned.

Each iteration is printed as it ends. Then the learner runs alone on new episodes, and a linear
cost's weights are shown. ``--compare`` then runs EIL against HG-DAgger on the paper's Appendix B
counter-example (:func:`compare_on_counter_example`). On the driving tasks the two tie
(docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import difflib
from typing import TYPE_CHECKING, Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

from sb3_eil.algorithms import ALGOS
from sb3_eil.common.env_util import intervention_env
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.common.policies import ActionFeaturePolicy
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.config import ConfigError
from sb3_eil.envs.driving import FEATURE_NAMES, PrimitiveDrivingEnv
from sb3_eil.experts import LinearExpert, known_experts

if TYPE_CHECKING:
    from sb3_eil.common.intervention_algorithm import InterventionAlgorithm

#: Iterations of each algorithm in :func:`compare_on_counter_example`.
COMPARE_ITERATIONS = 6
#: The demo's table: a column's title and width.
COLUMNS = (("iteration", 9), ("takeovers", 9), ("expert samples", 14), ("total samples", 13), ("suboptimality", 13))
#: The table's header line (the demo's and teleop's).
TABLE_HEADER = " ".join(f"{title:>{width}}" for title, width in COLUMNS)
#: What the columns mean, printed above the table.
COLUMN_HELP = """\
  takeovers       times the expert took control from the learner in the iteration's episode(s)
  expert samples  env steps so far whose action label came from the expert (every step for
                  DAgger and BC; the demonstration included)
  total samples   env steps so far, the learner's and the expert's
  suboptimality   mean over the validation states (seeded expert rollouts, not counted as samples)
                  of the expert's cost of the learner's action minus that of the expert's own
                  action: 0 = the learner chooses as the expert does (-: the expert has no cost)"""


def iteration_row(record: dict[str, Any]) -> str:
    """One line of the demo's table: an iteration's record from ``model.history``.

    :param record: the record
    """
    sub = "-" if record["suboptimality"] is None else f"{record['suboptimality']:.4f}"
    label = "demo" if record["demonstration"] else record["iteration"]
    values = (label, record["takeovers"], record["expert_samples"], record["total_samples"], sub)
    return " ".join(f"{value:>{width}}" for value, (_, width) in zip(values, COLUMNS, strict=True))


class IterationPrinter(BaseCallback):
    """Prints each iteration's line (:func:`iteration_row`) as soon as the iteration has finished.

    A record joins ``model.history`` after its refit and validation. So the line is printed when
    the next collection starts, and the last one when training ends.
    """

    model: InterventionAlgorithm

    def __init__(self) -> None:
        super().__init__()
        self._printed = 0

    def _on_training_start(self) -> None:
        self._printed = len(self.model.history)

    def _print_new(self) -> None:
        for record in self.model.history[self._printed :]:
            print(iteration_row(record), flush=True)
        self._printed = len(self.model.history)

    def _on_rollout_start(self) -> None:
        self._print_new()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._print_new()


def describe_weights(model: Any, env: gym.Env, expert: Any) -> str | None:
    """The learned weights of a linear cost ``Q(s, a) = theta . f(s, a)`` and what they weigh (None otherwise).

    :param model: the trained model
    :param env: an env of the task (for the names of its features)
    :param expert: its expert (a linear expert's weights are shown beside the learner's)
    """
    policy = model.policy
    if not isinstance(policy, ActionFeaturePolicy) or policy.net_arch:
        return None
    (weight,) = policy.q_net.parameters()  # the linear head's (1, d) weights, no bias
    theta = weight.detach().view(-1).tolist()
    driving = isinstance(env.unwrapped, PrimitiveDrivingEnv)
    features = f"the features ({', '.join(FEATURE_NAMES)})" if driving else "the env's features"
    lines = [f"cost weights theta over {features}:", f"  learner: {[round(w, 3) for w in theta]}"]
    if isinstance(expert, LinearExpert) and len(expert.theta) == len(theta):
        lines.append(f"  expert:  {[round(float(w), 3) for w in expert.theta]}")
    lines.append(
        "  the cost of action a in state s is Q(s, a) = theta . f(s, a), f(s, a) its features; the action of\n"
        "  least cost is taken, so only the direction of theta matters"
    )
    return "\n".join(lines)


def demo(algo: str, env_id: str, iterations: int, seed: int, eval_episodes: int) -> None:
    """Learn on ``env_id`` for ``iterations`` iterations, printing each, then the learner's evaluation.

    :param algo: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param env_id: an env id with a default expert
    :param iterations: iterations after the demonstration
    :param seed: the model's seed
    :param eval_episodes: episodes of the learner alone at the end, seeded from
        :data:`~sb3_eil.common.seeds.EVALUATION_SEED`
    """
    known = known_experts()
    if env_id not in known:
        close = difflib.get_close_matches(env_id, known, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(
            f"--env {env_id!r} has no default expert; {hint}demo runs one of: {', '.join(known)} "
            "(other envs: sb3-eil train with a config, or the Python API)"
        )
    model = ALGOS[algo](env_id, seed=seed, num_threads=None)  # the command has set torch's threads
    print(
        f"{type(model).__name__} on {env_id}: {model.n_demo_episodes} expert demonstration(s), then {iterations} "
        "iterations, each line printed as its iteration ends (refit and validation done)",
        COLUMN_HELP,
        TABLE_HEADER,
        sep="\n",
        flush=True,
    )
    model.learn(n_iterations=iterations, callback=IterationPrinter(), progress_bar=False)  # a line per iteration
    env = intervention_env(env_id)  # wrapped as the model's own: the default expert, with its view
    result = evaluate_interventions(model, env, eval_episodes, seed=EVALUATION_SEED)
    print(
        f"the learner alone on {eval_episodes} new episodes: {result['takeovers']:.0f} would-be takeovers, "
        f"{result['failures']:.0f} failures, {result['takeover_rate']:.1%} of steps the expert would have driven"
    )
    weights = describe_weights(model, env, env.expert)
    if weights is not None:
        print(weights)
    env.close()


def compare_on_counter_example(iterations: int, seed: int, eval_episodes: int) -> dict[str, list[int]]:
    """EIL against HG-DAgger on the paper's Appendix B counter-example.

    Each one's takeovers per iteration are printed as it finishes, then the learner alone. Both
    start from the same trap, with no demonstration: the benchmark's paper preset. HG-DAgger learns
    the expert's recovery and nothing about the state before it. EIL's implicit BAD label on that
    state makes it leave. It is the one condition measured where the two separate.

    :param iterations: iterations of each algorithm
    :param seed: the models' seed
    :param eval_episodes: episodes of each learner alone at the end
    :return: algorithm name -> takeovers per iteration
    """
    from sb3_eil.benchmark.presets import COUNTER_EXAMPLE
    from sb3_eil.benchmark.runs import RunSpec, build_env, build_model

    print(
        "\nEIL against HG-DAgger where implicit feedback decides: the counter-example of the paper's "
        f"Appendix B\n({COUNTER_EXAMPLE}), both from the same trap; takeovers per iteration:",
        flush=True,
    )
    takeovers: dict[str, list[int]] = {}
    for algo in ("eil", "hg_dagger"):
        spec = RunSpec(algo, COUNTER_EXAMPLE, "paper", seed, iterations)
        settings = spec.settings()
        env = build_env(spec, settings)
        model = build_model(spec, settings, env)
        model.num_threads = None  # the command has set torch's threads
        model.learn(n_iterations=iterations, progress_bar=False)
        name = type(model).__name__
        takeovers[name] = [int(record["takeovers"]) for record in model.history]
        result = evaluate_interventions(model, env, eval_episodes, seed=EVALUATION_SEED)
        print(
            f"  {name:>9}: {' '.join(f'{n:>2}' for n in takeovers[name])}   alone on {eval_episodes} new episodes: "
            f"{result['takeovers']:.0f} would-be takeovers",
            flush=True,
        )
        env.close()
    print(
        "  (HG-DAgger imitates the expert's recovery and keeps driving into the state where it takes over;\n"
        "  EIL's implicit feedback labels the step into it BAD. On the driving tasks the demonstration\n"
        "  already gives both a collision-free learner, and EIL is then taken over a little less: see\n"
        "  docs/benchmarks.md, 'Why EIL and HG-DAgger (nearly) tie')"
    )
    return takeovers


def run(args: argparse.Namespace) -> None:
    """``sb3-eil demo`` with its parsed arguments (:func:`sb3_eil.cli.parsers.add_demo`).

    :param args: the parsed arguments
    """
    iterations = args.iterations if args.iterations is not None else ALGOS[args.algo].default_iterations
    demo(args.algo, args.env, iterations, args.seed, args.eval_episodes)
    if args.compare:
        compare_on_counter_example(COMPARE_ITERATIONS, args.seed, args.eval_episodes)
