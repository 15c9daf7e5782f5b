"""The peer: the ``imitation`` library's DAgger and BC against ours, on CartPole with one expert.

``imitation`` 1.0.x pins gymnasium 0.29 and SB3 2.2, so it cannot share our venv. It gets its
own, built once in a cache folder (:func:`ensure_imitation_venv`).
``peer_imitation_script.py`` runs it there (:func:`run_imitation_peer`). Both sides use the same
hand-coded expert, ``a = int(theta + 0.5 * theta_dot > 0)`` (return 500). Both count the expert
samples until the learner alone reaches a mean return >= 475 on fixed evaluation seeds. Ours are
scored after every iteration (:func:`our_cartpole`), theirs after every round.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from importlib.metadata import version
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

import sb3_eil
from sb3_eil.algorithms import ALGOS
from sb3_eil.common.checks import check_choice
from sb3_eil.common.evaluation import model_policy, run_episodes
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import InterventionWrapper, ThresholdGate

#: the venv's home when none is given
DEFAULT_CACHE_DIR = Path.home() / ".cache" / "sb3_eil" / "imitation-venv"
#: what the peer's venv installs: torch first, so pip takes the local CPU wheel (STACK.md: an
#: unpinned torch pulls a CUDA build of gigabytes); imitation pinned to the measured release
PEER_REQUIREMENTS = ("torch==2.13.0", "imitation==1.0.1")
#: written last, with the venv's ``pip freeze``: a venv without it is incomplete and rebuilt
MARKER = "sb3_eil-peer-ready.txt"
#: lines of a failed command's output shown in the error
ERROR_TAIL_LINES = 30
#: the distributions whose versions each record names (besides sb3-eil, or imitation's)
VERSIONED = ("stable-baselines3", "gymnasium", "torch")


def venv_python(venv: Path) -> Path:
    """The interpreter of a venv.

    :param venv: the venv's folder
    """
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def pip_install_command(python: Path) -> list[str]:
    """The command that installs the peer's requirements with ``python``'s pip, torch named first.

    ``-I`` keeps our ``PYTHONPATH`` out: it cannot make pip think something is installed already.

    :param python: the peer venv's interpreter
    """
    return [str(python), "-I", "-m", "pip", "install", *PEER_REQUIREMENTS]


def _failed(command: list[str], output: str) -> str:
    """A failed command and the last :data:`ERROR_TAIL_LINES` lines of its output, for an error message."""
    tail = "\n".join(output.splitlines()[-ERROR_TAIL_LINES:])
    return f"  {' '.join(command)}\n--- last lines of its output ---\n{tail}\n---\n"


def _run_or_explain(command: list[str], what: str, venv: Path) -> str:
    """Run ``command`` and return its output; on failure, a ``RuntimeError`` with its tail and what to try."""
    result = subprocess.run(command, capture_output=True, text=True)
    output = result.stdout + result.stderr
    if result.returncode != 0:
        raise RuntimeError(
            f"building the imitation peer's venv failed while {what} (exit code {result.returncode}):\n"
            f"{_failed(command, output)}"
            f"Try: run that command by hand to see the whole output; check that the package index is "
            f"reachable (pip config list); delete {venv} to start afresh, or pass another cache_dir."
        )
    return output


def ensure_imitation_venv(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The ``imitation`` library's own venv: built once in ``cache_dir``, reused when complete.

    The venv is complete when its marker file (its ``pip freeze``) exists. A folder without it,
    such as an interrupted build, is rebuilt from scratch.

    :param cache_dir: the venv's folder (default ``~/.cache/sb3_eil/imitation-venv``)
    :return: the venv's folder
    :raises RuntimeError: when creating the venv or installing into it fails, with the tail of
        the output and what to try
    :raises ValueError: when ``cache_dir`` holds something other than a venv (it would be emptied)
    """
    venv = Path(cache_dir).expanduser() if cache_dir is not None else DEFAULT_CACHE_DIR
    marker = venv / MARKER
    if marker.is_file() and venv_python(venv).is_file():
        return venv
    if venv.exists() and any(venv.iterdir()) and not (venv / "pyvenv.cfg").is_file():
        # ``venv --clear`` empties the folder: never one that holds something else
        raise ValueError(
            f"cache_dir {venv} is not empty and not a venv: pass a new or empty folder for the peer's venv"
        )
    venv.parent.mkdir(parents=True, exist_ok=True)
    _run_or_explain([sys.executable, "-m", "venv", "--clear", str(venv)], "creating the venv", venv)
    python = venv_python(venv)
    _run_or_explain(pip_install_command(python), "installing " + " ".join(PEER_REQUIREMENTS), venv)
    freeze = _run_or_explain([str(python), "-I", "-m", "pip", "freeze"], "listing what it installed", venv)
    temporary = marker.with_suffix(".tmp")
    temporary.write_text(freeze)
    temporary.replace(marker)  # atomic: a marker is never half written
    return venv


# -- the measurement, both sides --------------------------------------------------------------------
#: the learner alone is scored on one episode per seed (the same seeds on both sides)
EVAL_SEEDS = tuple(range(EVALUATION_SEED, EVALUATION_SEED + 10))
#: the mean return that counts as solved (CartPole-v1's maximum is 500)
TARGET_RETURN = 475.0
#: a run stops once it has used this many expert samples without reaching the target
MAX_EXPERT_SAMPLES = 5000
#: our algorithms, by their ``--algo`` keys; the imitation side runs the two it has
OUR_ALGORITHMS = tuple(ALGOS)
PEER_ALGORITHMS = ("dagger", "bc")
#: the keys every run's record carries (both sides)
RECORD_KEYS = ("algorithm", "library", "seed", "reached", "expert_samples", "total_samples", "curve")
SCRIPT = Path(__file__).with_name("peer_imitation_script.py")


def cartpole_expert_action(obs: np.ndarray) -> int:
    """The hand-coded expert of README.md: push toward where the pole is falling (return 500).

    :param obs: a CartPole observation
    """
    return int(obs[2] + 0.5 * obs[3] > 0)


def cartpole_cost(obs: np.ndarray, action: int) -> float:
    """README.md's cost: ``|theta|`` for disagreeing with the expert, 0 for agreeing.

    :param obs: a CartPole observation
    :param action: the learner's action
    """
    return abs(float(obs[2])) * float(action != cartpole_expert_action(obs))


def cartpole_env() -> InterventionWrapper:
    """CartPole-v1 with README.md's expert gate: ``ThresholdGate(0.05)`` on :func:`cartpole_cost`."""
    expert = CallableExpert(cartpole_expert_action, cartpole_cost)
    return InterventionWrapper(gym.make("CartPole-v1"), expert, ThresholdGate(0.05))


class ScoreEachIteration(BaseCallback):
    """Scores the learner alone after each refit, and stops ``learn()`` at the target or the budget.

    A refit ends an iteration, so the learner is scored when the next collection starts. The last
    refit of ``learn()`` is scored by :meth:`score` afterwards.

    :param score: the current learner's mean return
    :param target: the mean return that ends the run
    :param max_expert_samples: expert samples after which the run ends
    """

    def __init__(self, score: Callable[[], float], target: float, max_expert_samples: int) -> None:
        super().__init__()
        self.score_learner = score
        self.target = target
        self.max_expert_samples = max_expert_samples
        #: ``[expert samples, total samples, mean return]`` per score
        self.curve: list[list[float]] = []
        self.scored_refits = 0
        self.finished = False

    def score(self) -> None:
        """Score the current iterate, unless it has been already."""
        model = cast(InterventionAlgorithm, self.model)
        if model.n_refits == self.scored_refits:
            return
        mean = self.score_learner()
        self.curve.append([model.expert_samples, model.num_timesteps, mean])
        self.scored_refits = model.n_refits
        self.finished = mean >= self.target or model.expert_samples >= self.max_expert_samples

    def _on_rollout_start(self) -> None:
        self.score()

    def _on_step(self) -> bool:
        return not self.finished


def result_of(curve: list[list[float]], target: float) -> dict[str, Any]:
    """Whether a run reached ``target``, and its samples at the first score that did.

    :param curve: ``[expert samples, total samples, mean return]`` per score
    :param target: the mean return to reach
    :return: ``reached``, ``expert_samples`` and ``total_samples`` (``None`` when never), ``curve``
    """
    first = next((point for point in curve if point[2] >= target), None)
    return {
        "reached": first is not None,
        "expert_samples": None if first is None else int(first[0]),
        "total_samples": None if first is None else int(first[1]),
        "curve": curve,
    }


def our_cartpole(
    seeds: Sequence[int],
    algorithms: Sequence[str] = OUR_ALGORITHMS,
    eval_seeds: Sequence[int] = EVAL_SEEDS,
    target: float = TARGET_RETURN,
    max_expert_samples: int = MAX_EXPERT_SAMPLES,
    max_iterations: int = 50,
    algorithm_kwargs: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Our algorithms on :func:`cartpole_env`: expert samples until the learner alone reaches ``target``.

    Each algorithm runs with its defaults in one ``learn()``. So it first gets one expert
    demonstration, as the paper gives every algorithm: 500 expert samples on CartPole. After every
    refit, the learner alone plays one greedy episode per evaluation seed on a bare CartPole-v1.
    ``keep_best=False`` keeps the last iterate at the end, so that it is the one scored. The
    iterates are the same. A run takes 1-5 s per algorithm and seed on one core.

    :param seeds: model seeds, one run per seed and algorithm
    :param algorithms: ``--algo`` keys of :data:`~sb3_eil.algorithms.ALGOS`
    :param eval_seeds: the evaluation episodes' seeds
    :param target: the mean return that counts as reached
    :param max_expert_samples: a run ends once it used this many without reaching ``target``
    :param max_iterations: iterations after the demonstration, at most (a run whose learner never
        asks for the expert again would otherwise not end)
    :param algorithm_kwargs: constructor arguments for every algorithm, e.g. ``{"n_demo_episodes": 0}``
        for a documented variant (the defaults otherwise)
    :return: one record per run (:data:`RECORD_KEYS`, plus ``seconds``, ``settings``, ``versions``)
    """
    check_runs(seeds, algorithms, OUR_ALGORITHMS, eval_seeds)
    evaluation_env = gym.make("CartPole-v1")
    records = []
    for seed in seeds:
        for key in algorithms:
            start = time.perf_counter()
            model = ALGOS[key]("MlpPolicy", cartpole_env(), seed=seed, keep_best=False, **(algorithm_kwargs or {}))

            def mean_return(model: InterventionAlgorithm = model) -> float:
                episodes = run_episodes(evaluation_env, model_policy(model), eval_seeds)
                return float(np.mean([episode.total_reward for episode in episodes]))

            callback = ScoreEachIteration(mean_return, target, max_expert_samples)
            model.learn(n_iterations=max_iterations, callback=callback, progress_bar=False)
            callback.score()  # the last refit, when the iterations ran out
            records.append(
                {
                    "algorithm": key,
                    "library": "sb3-eil",
                    "seed": int(seed),
                    **result_of(callback.curve, target),
                    "seconds": time.perf_counter() - start,
                    "settings": {"max_iterations": max_iterations, **(algorithm_kwargs or {})},
                    "versions": {"sb3-eil": sb3_eil.__version__, **{name: version(name) for name in VERSIONED}},
                }
            )
    evaluation_env.close()
    return records


def check_runs(
    seeds: Sequence[int], algorithms: Sequence[str], known: tuple[str, ...], eval_seeds: Sequence[int]
) -> None:
    """Check that there is a seed, an algorithm and an evaluation seed, and only ``known`` algorithms.

    :param seeds: model seeds
    :param algorithms: algorithm keys
    :param known: the keys allowed
    :param eval_seeds: the evaluation episodes' seeds
    """
    if not len(seeds) or not len(algorithms) or not len(eval_seeds):
        raise ValueError(
            f"seeds={list(seeds)}, algorithms={list(algorithms)} and eval_seeds={list(eval_seeds)} "
            "each need at least one entry"
        )
    for key in algorithms:
        check_choice(key, "algorithm", known)


# -- the imitation side -----------------------------------------------------------------------------
def peer_command(
    python: Path,
    out: Path,
    seeds: Sequence[int],
    algorithms: Sequence[str] = PEER_ALGORITHMS,
    eval_seeds: Sequence[int] = EVAL_SEEDS,
    target: float = TARGET_RETURN,
    max_expert_samples: int = MAX_EXPERT_SAMPLES,
) -> list[str]:
    """The command that runs ``peer_imitation_script.py`` in the peer's venv.

    ``-I`` (isolated) keeps our ``PYTHONPATH`` and user site-packages out of the other venv.

    :param python: the peer venv's interpreter
    :param out: the JSON-lines file the script appends its runs to
    :param seeds: one run per seed and algorithm
    :param algorithms: ``"dagger"`` and/or ``"bc"``
    :param eval_seeds: the evaluation episodes' seeds
    :param target: the mean return that counts as reached
    :param max_expert_samples: a run ends once it used this many without reaching ``target``
    """
    return [
        str(python), "-I", str(SCRIPT), "--out", str(out),
        "--seeds", *map(str, seeds), "--algorithms", *algorithms, "--eval-seeds", *map(str, eval_seeds),
        "--target", str(target), "--max-expert-samples", str(max_expert_samples),
    ]  # fmt: skip


def parse_peer_lines(text: str) -> list[dict[str, Any]]:
    """The runs of the script's JSON-lines output, blank lines skipped.

    :param text: the output
    :raises ValueError: naming the line that is not a JSON object, or the keys it lacks
    """
    records = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise ValueError(f"line {number} of the peer's output is not JSON ({error}): {line[:200]!r}") from None
        if not isinstance(record, dict):
            raise ValueError(f"line {number} of the peer's output is not a JSON object: {line[:200]!r}")
        missing = [key for key in RECORD_KEYS if key not in record]
        if missing:
            raise ValueError(f"line {number} of the peer's output lacks {', '.join(missing)}: {line[:200]!r}")
        records.append(record)
    return records


def run_imitation_peer(
    seeds: Sequence[int],
    algorithms: Sequence[str] = PEER_ALGORITHMS,
    eval_seeds: Sequence[int] = EVAL_SEEDS,
    target: float = TARGET_RETURN,
    max_expert_samples: int = MAX_EXPERT_SAMPLES,
    cache_dir: str | os.PathLike[str] | None = None,
) -> list[dict[str, Any]]:
    """imitation's DAgger and BC on CartPole with our expert, in its own venv (built once).

    DAgger runs rounds of >= 200 env steps, every step labelled by the expert. It trains 4 BC
    epochs per round on all data so far, and is scored after every round. BC learns from the first
    ``k`` expert transitions, for ``k`` = 250, 500, 1000, ... 5000, 2000 batches each. Both take
    about 20 s per seed on one core. The venv's first build takes about 1.5 min and 1.7 GB.

    :param seeds: one run per seed and algorithm
    :param algorithms: ``"dagger"`` and/or ``"bc"``
    :param eval_seeds: the evaluation episodes' seeds (those of :func:`our_cartpole`)
    :param target: the mean return that counts as reached
    :param max_expert_samples: a run ends once it used this many without reaching ``target``
    :param cache_dir: the peer venv's folder (default ``~/.cache/sb3_eil/imitation-venv``)
    :return: one record per run, as :func:`our_cartpole`'s
    :raises RuntimeError: when the venv cannot be built or the script fails (with its output's tail)
    """
    check_runs(seeds, algorithms, PEER_ALGORITHMS, eval_seeds)
    python = venv_python(ensure_imitation_venv(cache_dir))
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "runs.jsonl"
        command = peer_command(python, out, seeds, algorithms, eval_seeds, target, max_expert_samples)
        # one thread each for torch's pools: two shared cores
        result = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if result.returncode != 0:
            raise RuntimeError(
                f"the imitation peer failed (exit code {result.returncode}):\n"
                f"{_failed(command, result.stdout + result.stderr)}"
                f"Try: run that command by hand; if imports fail, delete {python.parents[1]} to rebuild the venv."
            )
        return parse_peer_lines(out.read_text())


# -- the report -------------------------------------------------------------------------------------
def peer_table(ours: Sequence[dict[str, Any]], theirs: Sequence[dict[str, Any]]) -> str:
    """A markdown table of expert samples to the target, one row per algorithm and library.

    A seed that never reached the target counts as infinitely many samples. So the median says
    "not reached" when half the seeds or more did not. The range is over the seeds that did.

    :param ours: :func:`our_cartpole`'s records
    :param theirs: :func:`run_imitation_peer`'s records
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for record in [*ours, *theirs]:
        groups.setdefault((record["algorithm"], record["library"]), []).append(record)
    lines = [
        "| algorithm | library | median expert samples | range | seeds reached |",
        "|---|---|---|---|---|",
    ]
    for (key, library), records in groups.items():
        reached = sorted(r["expert_samples"] for r in records if r["reached"])
        median = float(np.median(reached + [math.inf] * (len(records) - len(reached))))
        name = ALGOS[key].__name__ if key in ALGOS else key
        lines.append(
            f"| {name} | {library} | {'not reached' if math.isinf(median) else f'{median:g}'} "
            f"| {f'{reached[0]}-{reached[-1]}' if reached else '-'} | {len(reached)}/{len(records)} |"
        )
    return "\n".join(lines)
