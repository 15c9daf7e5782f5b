"""The experiments of the report: each a named list of runs.

An experiment is a function ``(seeds) -> list[RunSpec]``; its docstring says what it
reproduces. By default it runs 10 seeds on the motion-primitive tasks. The ablations, the
neural cost, CarRacing and highway run 5. Experiments share runs: a run is known by its key.
So Fig. 5's paper-preset runs are also the ablations' baselines, and run once. The full report
(every experiment but ``quick``) takes about 150 core-minutes (docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sb3_eil.algorithms import ALGOS
from sb3_eil.benchmark.presets import COUNTER_EXAMPLE, DQN_TASKS
from sb3_eil.benchmark.runs import RunSpec

HALLWAY_HARD, RIGHT_TURN = "sb3_eil/HallwayHard-v0", "sb3_eil/RightTurn-v0"
CAR_RACING, HIGHWAY = DQN_TASKS
#: The tasks of Fig. 5 and of the ablations.
MOTION_TASKS = (HALLWAY_HARD, RIGHT_TURN)
ALL_ALGORITHMS = tuple(ALGOS)
PAIR = ("eil", "hg_dagger")
#: Seeds on the motion-primitive tasks and on CarRacing / highway.
MOTION_SEEDS, DQN_SEEDS = 10, 5
#: Seeds of the one-factor grids (ablations, inconsistency, beyond, regularisation) and of the
#: neural cost, whose runs take 10-30 s: the full report's budget (docs/benchmarks.md).
FACTOR_SEEDS = 5
#: The minibatch refit: 100 warm-started Adam steps of 256 rows (the reports' "before").
BEFORE: dict[str, Any] = {"refit": "minibatch", "gradient_steps": 100}
#: Iterations after the demonstration (the paper's Table 2: 24 iterations of 70 steps).
ITERATIONS = 24
#: Learner-alone episodes per evaluation on the motion-primitive tasks.
EVAL_EPISODES = 10
#: Fig. 6: the B_E values (the paper's -1..1 scale) and the step budget.
B_E_SWEEP = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)
FIG6_STEPS = 200
#: Fig. 8: CarRacing episodes end after this many learner steps (``max_episode_steps``; the
#: registered limit is 950 after the zoom-in): a 5-seed grid of the four algorithms fits the
#: time budget, and 250 steps (about 5 s of driving) already contain the first curves.
CAR_RACING_STEPS = 250
#: Readable names of the override sets a report shows as learners of their own.
VARIANTS: dict[str, str] = {
    "gradient_steps=100 refit=minibatch": "100 Adam steps, before",
    "lam=0.0": "lam=0",
    "policy=MlpPolicy": "MlpPolicy",
    f"env.max_episode_steps={CAR_RACING_STEPS}": "",  # Fig. 8's CarRacing runs, all of them
}
#: Fig. 8: iterations on CarRacing (episodes of up to 250 steps; a run of 12 took 116 s, nearly
#: all of it the env's rendering) and highway (up to 30 steps).
FIG8_ITERATIONS = {CAR_RACING: 8, HIGHWAY: 24}
#: Fig. 8: the learner is scored every this many iterations, on this many episodes.
FIG8_EVAL_EVERY, FIG8_EVAL_EPISODES = 4, 3
#: Inconsistency: gate setting -> increasing levels (``NoisyGate``'s miss and false-alarm
#: probabilities per step, its threshold jitter on the B_E scale; ``DelayedGate``'s delay in steps).
INCONSISTENCY: dict[str, tuple[float, ...]] = {
    "gate.p_miss": (0.2, 0.5, 0.8),
    "gate.p_false": (0.02, 0.05, 0.1),
    "gate.jitter_b_e": (0.1, 0.25, 0.5),
    "gate.delay": (2, 4, 8),
}
#: Appendix B: iterations from the trap.
APPENDIX_B_ITERATIONS = 10
#: Learn on the driving features without the constant bias (column 4).
NO_BIAS = {"policy_kwargs": {"features_extractor_kwargs": {"columns": [0, 1, 2, 3]}}}

Overrides = dict[str, Any]
#: One factor at a time from the paper preset: factor -> (the baseline's value, the algorithms
#: it applies to, ``(label, overrides)`` of each other value).
ABLATIONS: dict[str, tuple[str, tuple[str, ...], tuple[tuple[str, Overrides], ...]]] = {
    "lam": ("1", ("eil",), (("0", {"lam": 0.0}), ("0.1/63", {"lam": 0.1 / 63}), ("10", {"lam": 10.0}))),
    "ranking_reduction": ("sum", PAIR, (("mean", {"ranking_reduction": "mean"}),)),
    "bias feature": ("on", PAIR, (("off", NO_BIAS),)),
    # fewer BAD steps before a takeover: closer to the state the expert rejects
    "alpha_l": (
        "15 steps",
        ("eil",),
        (("2 steps", {"alpha_l": 2}), ("5 steps", {"alpha_l": 5}), ("0.25 of the segment", {"alpha_l": 0.25})),
    ),
    "margin": ("1", PAIR, (("0.1", {"margin": 0.1}), ("10", {"margin": 10.0}))),
    "label_failures": ("on", ("eil",), (("off", {"label_failures": False}),)),
    # the converged refit finds the minimiser whatever it starts from (reinit), and fully online it
    # would be one solve per env step: the minibatch refits carry those two
    "refit": (
        "converged (the default: L-BFGS to its tolerance)",
        PAIR,
        (
            ("the exact LP (refit='exact')", {"refit": "exact"}),
            ("100 Adam steps, warm start (before)", BEFORE),
            ("100 Adam steps from the initial weights (reinit=True, before)", {**BEFORE, "reinit": True}),
            ("online gradient descent (aggregate=False, 100 Adam steps, before)", {**BEFORE, "aggregate": False}),
            ("the newest iteration only, converged (aggregate=False)", {"aggregate": False}),
        ),
    ),
    # the default threshold is B_E = 0 (threshold_for): half a unit to each side of it
    "expert threshold": (
        "the expert's default (B_E = 0)",
        PAIR,
        (("B_E = -0.5 (more aggressive)", {"gate.b_e": -0.5}), ("B_E = +0.5 (more passive)", {"gate.b_e": 0.5})),
    ),
}
#: Beyond the paper: EIL variants its theory suggests make implicit feedback count.
BEYOND: tuple[tuple[str, Overrides], ...] = (
    ("no bias feature", NO_BIAS),
    ("BAD label on the rejected proposal (label_rejected=True)", {"label_rejected": True}),
    ("GOOD/BAD weighed by their counts (loss_mean='pooled')", {"loss_mean": "pooled"}),
)


def _seeds(seeds: int | None, default: int) -> range:
    n = default if seeds is None else seeds
    if n < 1:
        raise ValueError(f"seeds={n}: at least one seed")
    return range(n)


def paper_run(
    algorithm: str, task: str, seed: int, overrides: Overrides | None = None, preset: str = "paper", **spec: Any
) -> RunSpec:
    """A run in ``preset`` for :data:`ITERATIONS` iterations, its learner scored after every refit.

    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param task: the env id
    :param seed: the run's seed
    :param overrides: settings that differ from the preset
    :param preset: the preset (default: the paper's)
    :param spec: other ``RunSpec`` fields
    """
    options = {"n_iterations": ITERATIONS, "eval_every": 1, "eval_episodes": EVAL_EPISODES, **spec}
    return RunSpec(algorithm, task, preset, seed, overrides=tuple((overrides or {}).items()), **options)


def final_run(algorithm: str, task: str, seed: int, overrides: Overrides | None = None) -> RunSpec:
    """A paper-preset run whose learner is scored only at the end (ablations, sweeps).

    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param task: the env id
    :param seed: the run's seed
    :param overrides: settings that differ from the preset
    """
    return paper_run(algorithm, task, seed, overrides, eval_every=0)


def fig5(seeds: int | None = None) -> list[RunSpec]:
    """Fig. 5: validation suboptimality against expert and total samples.

    The four algorithms run on HallwayHard and RightTurn in the paper preset, 24 iterations each.
    Each also runs with the minibatch refit (:data:`BEFORE`), to show what the converged refit gives.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [
        paper_run(a, t, s, overrides)
        for t in MOTION_TASKS
        for overrides in ({}, BEFORE)
        for a in ALL_ALGORITHMS
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


def table2(seeds: int | None = None) -> list[RunSpec]:
    """Table 2: the four algorithms on RightTurn with the human-like expert.

    The runs use the ``human_like`` preset: 24 iterations of up to 70 steps. The report reads the
    samples to a policy without collisions, its jerkiness and its distance to obstacles.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [
        RunSpec(a, RIGHT_TURN, "human_like", s, ITERATIONS, eval_every=1, eval_episodes=EVAL_EPISODES)
        for a in ALL_ALGORITHMS
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


def fig6(seeds: int | None = None) -> list[RunSpec]:
    """Fig. 6: suboptimality and expert samples across the B_E sweep.

    EIL, HG-DAgger and DAgger run 200 env steps on RightTurn, the demonstration included.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [
        RunSpec(a, RIGHT_TURN, "paper", s, None, (("gate.b_e", b),), 0, EVAL_EPISODES, total_timesteps=FIG6_STEPS)
        for b in B_E_SWEEP
        for a in ("eil", "hg_dagger", "dagger")
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


def fig8_run(algorithm: str, task: str, seed: int, overrides: Overrides | None = None) -> RunSpec:
    """A Fig. 8 run, with CarRacing's episodes cut at :data:`CAR_RACING_STEPS`.

    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param task: the env id
    :param seed: the run's seed
    :param overrides: settings that differ from the preset
    """
    cut = {"env.max_episode_steps": CAR_RACING_STEPS} if task == CAR_RACING else {}
    pairs = tuple({**cut, **(overrides or {})}.items())
    return RunSpec(algorithm, task, "paper", seed, FIG8_ITERATIONS[task], pairs, FIG8_EVAL_EVERY, FIG8_EVAL_EPISODES)


def fig8(seeds: int | None = None) -> list[RunSpec]:
    """Fig. 8: the four algorithms on CarRacingSteer and highway, with their DQN experts.

    On CarRacingSteer the learner is linear, 27 parameters on the expert's hidden features. On
    highway (``HighwayKinematics``) the same learner reads 256 features. Each runs 5 seeds, and the
    learner is scored every 4th iteration on 3 episodes.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [
        fig8_run(a, task, s) for task in (CAR_RACING, HIGHWAY) for a in ALL_ALGORITHMS for s in _seeds(seeds, DQN_SEEDS)
    ]


def inconsistency(seeds: int | None = None) -> list[RunSpec]:
    """Observation 4: an inconsistent expert on RightTurn, for EIL and HG-DAgger.

    One gate setting changes at a time, at increasing levels. ``NoisyGate`` misses takeovers,
    raises false alarms or jitters its threshold per episode; ``DelayedGate`` reacts late. Level 0,
    the consistent expert, is Fig. 5's run.

    :param seeds: how many seeds (default: the experiment's own)
    """
    consistent = [paper_run(a, RIGHT_TURN, s) for a in PAIR for s in _seeds(seeds, FACTOR_SEEDS)]
    return consistent + [
        final_run(a, RIGHT_TURN, s, {key: level})
        for key, levels in INCONSISTENCY.items()
        for level in levels
        for a in PAIR
        for s in _seeds(seeds, FACTOR_SEEDS)
    ]


def appendix_b(seeds: int | None = None) -> list[RunSpec]:
    """Appendix B: EIL against HG-DAgger on the counter-example, from the trap, with no demonstration.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [
        paper_run(a, COUNTER_EXAMPLE, s, n_iterations=APPENDIX_B_ITERATIONS)
        for a in PAIR
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


def ablation_runs(seeds: int | None = None) -> dict[str, list[tuple[str, RunSpec]]]:
    """The runs of each ablation factor, the baseline (Fig. 5's paper-preset run) first.

    :param seeds: how many seeds (default: the experiment's own)
    :return: factor -> ``(setting label, run)`` pairs
    """
    grid: dict[str, list[tuple[str, RunSpec]]] = {}
    for factor, (baseline, algorithms, settings) in ABLATIONS.items():
        rows = [
            (baseline, paper_run(a, t, s))
            for t in MOTION_TASKS
            for a in algorithms
            for s in _seeds(seeds, FACTOR_SEEDS)
        ]
        rows += [
            (label, final_run(a, t, s, overrides))
            for label, overrides in settings
            for t in MOTION_TASKS
            for a in algorithms
            for s in _seeds(seeds, FACTOR_SEEDS)
        ]
        grid[factor] = rows
    return grid


def ablations(seeds: int | None = None) -> list[RunSpec]:
    """Why EIL and HG-DAgger tie: one factor at a time from the paper preset (:data:`ABLATIONS`).

    The runs are on RightTurn and HallwayHard, for EIL and HG-DAgger where a factor applies to both.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [spec for rows in ablation_runs(seeds).values() for _, spec in rows]


def beyond_runs(seeds: int | None = None) -> list[tuple[str, RunSpec]]:
    """The ``(label, run)`` pairs of :func:`beyond`, the paper-preset EIL and HG-DAgger runs first.

    :param seeds: how many seeds (default: the experiment's own)
    """
    names = {"eil": "EIL (paper preset)", "hg_dagger": "HG-DAgger (paper preset)"}
    rows = [(names[a], paper_run(a, t, s)) for a in PAIR for t in MOTION_TASKS for s in _seeds(seeds, FACTOR_SEEDS)]
    rows += [
        (f"EIL, {label}", final_run("eil", t, s, overrides))
        for label, overrides in BEYOND
        for t in MOTION_TASKS
        for s in _seeds(seeds, FACTOR_SEEDS)
    ]
    return rows


def beyond(seeds: int | None = None) -> list[RunSpec]:
    """Beyond the paper: EIL variants that should make implicit feedback count (:data:`BEYOND`).

    The runs are on RightTurn and HallwayHard.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [spec for _, spec in beyond_runs(seeds)]


def neural_grid(seeds: int | None = None) -> list[RunSpec]:
    """A non-linear cost (``neural`` preset: an MLP over each action's features).

    The four algorithms run with the demonstration, and EIL, HG-DAgger and DAgger without it
    (``neural+no_demo``). BC's runs are expert episodes either way. EIL and HG-DAgger also run with
    ``MlpPolicy`` on the flattened features. Each runs 24 iterations on HallwayHard and RightTurn.

    :param seeds: how many seeds (default: the experiment's own)
    """
    n = _seeds(seeds, FACTOR_SEEDS)
    runs = [paper_run(a, t, s, preset="neural") for t in MOTION_TASKS for a in ALL_ALGORITHMS for s in n]
    runs += [paper_run(a, t, s, preset="neural+no_demo") for t in MOTION_TASKS for a in (*PAIR, "dagger") for s in n]
    return runs + [
        paper_run(a, t, s, {"policy": "MlpPolicy"}, preset="neural") for t in MOTION_TASKS for a in PAIR for s in n
    ]


def estop_grid(seeds: int | None = None) -> list[RunSpec]:
    """The expert only stops (``estop`` preset, Corollary 1).

    EIL runs with the default ``lam`` and with ``lam=0`` (the stops alone). HG-DAgger learns from
    the demonstration alone. Each runs 24 iterations on HallwayHard and RightTurn.

    :param seeds: how many seeds (default: the experiment's own)
    """
    variants: tuple[tuple[str, Overrides], ...] = (("eil", {}), ("eil", {"lam": 0.0}), ("hg_dagger", {}))
    return [
        paper_run(a, t, s, overrides, preset="estop")
        for t in MOTION_TASKS
        for a, overrides in variants
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


def no_demo_grid(seeds: int | None = None) -> list[RunSpec]:
    """The expert only corrects (``no_demo`` preset): random initial weights and no demonstration.

    The four algorithms run 24 iterations on HallwayHard and RightTurn.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return _condition_grid("no_demo", seeds)


def unseen_grid(seeds: int | None = None) -> list[RunSpec]:
    """Generalisation (``unseen`` preset): trained as in the paper preset, scored on unseen starts.

    The learner is scored on wider starts, and on HallwayHard with an obstacle moved each episode.
    The four algorithms run 24 iterations.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return _condition_grid("unseen", seeds)


def _condition_grid(preset: str, seeds: int | None) -> list[RunSpec]:
    """The four algorithms in ``preset`` on HallwayHard and RightTurn, 24 iterations each."""
    return [
        paper_run(a, t, s, preset=preset)
        for t in MOTION_TASKS
        for a in ALL_ALGORITHMS
        for s in _seeds(seeds, MOTION_SEEDS)
    ]


#: The L2 weights of the regularisation grid (0 is the paper preset's runs).
L2_SWEEP = (1e-4, 1e-2)


def regularisation_runs(seeds: int | None = None) -> list[tuple[str, RunSpec]]:
    """The ``(label, run)`` pairs of :func:`regularisation`, the paper preset's (``l2=0``) first.

    :param seeds: how many seeds (default: the experiment's own)
    """
    rows: list[tuple[str, RunSpec]] = []
    for l2 in (0.0, *L2_SWEEP):
        overrides = {"l2": l2} if l2 else {}
        label = f"l2={l2:g}"
        motion_run = final_run if l2 else paper_run  # l2=0: the paper preset's own runs
        rows += [
            (label, motion_run(a, t, s, overrides))
            for t in MOTION_TASKS
            for a in PAIR
            for s in _seeds(seeds, FACTOR_SEEDS)
        ]
        rows += [
            (label, paper_run(a, COUNTER_EXAMPLE, s, overrides, n_iterations=APPENDIX_B_ITERATIONS))
            for a in PAIR
            for s in _seeds(seeds, FACTOR_SEEDS)
        ]
        rows += [
            (label, fig8_run("eil", t, s, overrides))
            for t in (CAR_RACING, HIGHWAY)
            for s in _seeds(None if seeds is None else min(seeds, 2), 2)
        ]
    return rows


def regularisation(seeds: int | None = None) -> list[RunSpec]:
    """What an L2 penalty does under the converged refit: ``l2`` of 0, 1e-4 and 1e-2.

    EIL and HG-DAgger run on HallwayHard, RightTurn and the counter-example. EIL also runs Fig. 8's
    CarRacing and highway runs, with 2 seeds.

    :param seeds: how many seeds (default: the experiment's own)
    """
    return [spec for _, spec in regularisation_runs(seeds)]


def quick(seeds: int | None = None) -> list[RunSpec]:
    """A tiny grid that runs every code path of a run and of the report.

    EIL and HG-DAgger run on RightTurn in the paper preset: 2 seeds, 3 iterations, scored on 3
    episodes. One EIL run of 2 iterations follows in each of the neural, estop, no_demo and unseen presets.

    :param seeds: how many seeds (default: the experiment's own)
    """
    runs = [
        RunSpec(a, RIGHT_TURN, "paper", s, 3, eval_every=1, eval_episodes=3) for a in PAIR for s in _seeds(seeds, 2)
    ]
    return runs + [
        RunSpec("eil", RIGHT_TURN, preset, 0, 2, eval_every=1, eval_episodes=2)
        for preset in ("neural", "estop", "no_demo", "unseen")
    ]


#: experiment name -> its grid. ``all`` on the command line is every one but ``quick``.
EXPERIMENTS: dict[str, Callable[[int | None], list[RunSpec]]] = {
    "fig5": fig5,
    "table2": table2,
    "fig6": fig6,
    "fig8": fig8,
    "inconsistency": inconsistency,
    "appendix_b": appendix_b,
    "ablations": ablations,
    "beyond": beyond,
    "neural": neural_grid,
    "estop": estop_grid,
    "no_demo": no_demo_grid,
    "unseen": unseen_grid,
    "regularisation": regularisation,
    "quick": quick,
}
FULL_REPORT = tuple(name for name in EXPERIMENTS if name != "quick")
#: Peer comparisons ``--peer`` may name (the imitation library's DAgger and BC on CartPole,
#: :mod:`sb3_eil.benchmark.peer`); the hook for wiring them into the command and the report.
PEERS = ("imitation",)


def grid(names: list[str] | tuple[str, ...], seeds: int | None = None) -> list[RunSpec]:
    """The runs of the named experiments, in order; a shared run appears once per experiment.

    :param names: keys of :data:`EXPERIMENTS`
    :param seeds: seeds per experiment (default: each experiment's own)
    """
    unknown = [name for name in names if name not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {', '.join(unknown)}: one of {', '.join(EXPERIMENTS)} or all")
    return [spec for name in names for spec in EXPERIMENTS[name](seeds)]
