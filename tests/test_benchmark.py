"""sb3_eil.benchmark: run keys, resumability, presets, the B_E scale, the metrics, the recorder, the report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import sb3_eil
from sb3_eil import cli
from sb3_eil.benchmark import presets, report, sections, stats
from sb3_eil.benchmark.execution import load_results, record_invocation, run_grid
from sb3_eil.benchmark.experiments import BEFORE, EXPERIMENTS, FULL_REPORT, grid
from sb3_eil.benchmark.runs import (
    EVAL_FIELDS,
    RECORD_FIELDS,
    RunSpec,
    build_env,
    episode_jerkiness,
    episode_proximity,
    jerkiness,
    learner_metrics,
    run_one,
)
from sb3_eil.common.evaluation import Episode, collect_validation_set
from sb3_eil.common.seeds import VALIDATION_SEED
from sb3_eil.envs.driving import BAD_THETA
from sb3_eil.experts import make_expert
from sb3_eil.experts.registry import make_env

RIGHT_TURN = "sb3_eil/RightTurn-v0"
BASE = RunSpec("eil", RIGHT_TURN, "paper", 0, 24, (("lam", 1.0),), 1, 10)


# -- the run key -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "changed",
    [
        {"algorithm": "hg_dagger"},
        {"task": "sb3_eil/Hallway-v0"},
        {"preset": "default"},
        {"seed": 1},
        {"n_iterations": 23},
        {"overrides": (("lam", 2.0),)},
        {"overrides": (("lam", 1.0), ("gate.b_e", 0.5))},
        {"eval_every": 2},
        {"eval_episodes": 9},
        {"n_iterations": None, "total_timesteps": 200},
    ],
)
def test_the_run_key_changes_with_any_setting(changed):
    fields = {**BASE.to_dict(), **changed}
    assert RunSpec.from_dict(fields).key != BASE.key


def test_the_run_key_changes_with_the_version_and_not_with_the_order_of_the_overrides(monkeypatch):
    one = RunSpec("eil", RIGHT_TURN, overrides={"lam": 1.0, "margin": 2.0})
    other = RunSpec("eil", RIGHT_TURN, overrides=(("margin", 2.0), ("lam", 1.0)))
    assert one == other and one.key == other.key and one.overrides == (("lam", 1.0), ("margin", 2.0))
    assert RunSpec.from_dict(json.loads(json.dumps(one.to_dict()))).key == one.key
    before = one.key
    monkeypatch.setattr(sb3_eil, "__version__", "99.0.0")
    assert one.key != before


def test_a_run_spec_refuses_what_cannot_run():
    with pytest.raises(ValueError, match="unknown algorithm 'eli'"):
        RunSpec("eli", RIGHT_TURN)
    with pytest.raises(ValueError, match="exactly one budget"):
        RunSpec("eil", RIGHT_TURN, total_timesteps=200)
    with pytest.raises(ValueError, match="unknown preset 'papr'"):
        RunSpec("eil", RIGHT_TURN, "papr")
    with pytest.raises(ValueError, match="override\\(s\\) lam given twice"):
        RunSpec("eil", RIGHT_TURN, overrides=(("lam", 1.0), ("lam", 2.0)))


# -- resumability --------------------------------------------------------------------------------------
def test_a_second_grid_reruns_nothing_and_a_failed_run_is_retried(tmp_path):
    calls = []

    def fake(spec):
        calls.append(spec.key)
        if spec.seed == 2 and calls.count(spec.key) == 1:
            raise RuntimeError("a run that fails once")
        return {"key": spec.key, "spec": spec.to_dict(), "records": [{"iteration": 0}]}

    specs = [RunSpec("eil", RIGHT_TURN, seed=s) for s in (0, 1, 2, 0)]  # seed 0 twice: run once
    first = run_grid(specs, tmp_path, workers=1, run=fake, progress=False)
    assert (len(first.ran), first.skipped, list(first.failed)) == (2, [], [specs[2].label()])
    assert "a run that fails once" in first.failed[specs[2].label()]
    assert sorted(load_results(tmp_path)) == sorted([specs[0].key, specs[1].key])
    second = run_grid(specs, tmp_path, workers=1, run=fake, progress=False)
    assert (second.ran, len(second.skipped), second.failed) == ([specs[2].label()], 2, {})
    assert len(calls) == 4  # 3 the first time (one failed), only the failed one again
    third = run_grid(specs, tmp_path, workers=1, run=fake, progress=False)
    assert (third.ran, len(third.skipped), len(calls)) == ([], 3, 4)
    assert (tmp_path / "iterations.csv").read_text().count("\n") == 1 + 3  # a header and a record per run


# -- presets and the B_E scale ---------------------------------------------------------------------------
def test_the_paper_preset_is_the_bad_start_and_one_demonstration_on_the_driving_tasks():
    settings = presets.resolve(RIGHT_TURN, "eil", "paper")
    assert settings["algorithm"] == {"initial_parameters": list(BAD_THETA), "n_demo_episodes": 1}
    assert (settings["expert"], settings["demonstrator"], settings["gate"]) == ("default", None, presets.GATE_DEFAULTS)
    counter = "sb3_eil/CounterExample-v0"
    assert presets.resolve(counter, "eil", "paper")["algorithm"] == {
        "initial_parameters": presets.TRAP,
        "n_demo_episodes": 0,
        "alpha_l": 1,
        "alpha_e": 1,
    }
    assert "alpha_l" not in presets.resolve(counter, "hg_dagger", "paper")["algorithm"]
    with pytest.raises(ValueError, match="no conditions for 'CartPole-v1'"):
        presets.resolve("CartPole-v1", "eil", "paper")


def test_the_human_like_preset_keeps_the_default_expert_as_demonstrator():
    settings = presets.resolve(RIGHT_TURN, "hg_dagger", "human_like")
    assert (settings["expert"], settings["demonstrator"]) == ("human_like", "default")
    assert (settings["gate"]["delay"], settings["gate"]["min_steps"]) == (presets.HUMAN_DELAY, presets.HUMAN_MIN_STEPS)
    env = build_env(RunSpec("hg_dagger", RIGHT_TURN, "human_like"), settings)
    assert repr(env.gate) == "MinTakeoverGate(DelayedGate(ThresholdGate(threshold=0.0, release=0.0)))"
    assert type(env.expert).__name__ == "HumanLikeExpert"


def test_overrides_merge_into_the_preset_and_restrict_the_initial_weights_to_the_columns_learned():
    settings = presets.resolve(
        RIGHT_TURN,
        "eil",
        "paper",
        (("policy_kwargs", {"features_extractor_kwargs": {"columns": [0, 1, 2, 3]}}), ("gate.p_miss", 0.5)),
    )
    assert settings["algorithm"]["initial_parameters"] == list(BAD_THETA[:4])
    assert settings["gate"]["p_miss"] == 0.5
    with pytest.raises(ValueError, match="unknown gate setting 'mis'"):
        presets.resolve(RIGHT_TURN, "eil", "paper", (("gate.mis", 0.5),))


def test_b_e_is_the_threshold_on_the_expert_cost_from_aggressive_to_passive():
    validation = collect_validation_set(make_env(RIGHT_TURN), make_expert(RIGHT_TURN), 3, VALIDATION_SEED)
    own = validation.costs[np.arange(len(validation)), validation.expert_actions]
    thresholds = [presets.threshold_for(RIGHT_TURN, b) for b in np.linspace(-1, 1, 9)]
    assert thresholds == pytest.approx(list(np.linspace(-1, 1, 9)))  # the paper's units: Q_E itself
    assert presets.threshold_for(RIGHT_TURN, 0.0) == make_expert(RIGHT_TURN).default_threshold
    assert np.mean(own > thresholds[0]) > 0.9  # aggressive: even the expert's own action exceeds it
    assert np.mean(own > thresholds[4]) == 0.0 and np.mean(validation.costs > thresholds[-1]) > 0.5
    with pytest.raises(ValueError, match="outside the paper's scale"):
        presets.threshold_for(RIGHT_TURN, 1.5)
    with pytest.raises(ValueError, match="on the scale of the driving tasks' linear expert"):
        presets.threshold_for("sb3_eil/CarRacingSteer-v0", 0.0)


# -- the metrics ---------------------------------------------------------------------------------------
def episode(steering, distances, terminated=False, success=False):
    infos = [
        {"steering": s, "obstacle_distance": d, "is_success": False} for s, d in zip(steering, distances, strict=True)
    ]
    infos[-1]["is_success"] = success
    return Episode({}, infos=infos, rewards=[0.5] * len(infos), terminated=terminated)


def test_jerkiness_is_the_sum_of_steering_changes_and_proximity_the_mean_distance():
    assert jerkiness([0.0, 0.1, -0.1, -0.1, 0.34]) == pytest.approx(0.1 + 0.2 + 0.0 + 0.44)
    crash = episode([0.0, 0.34, -0.34], [0.5, 0.3, 0.1], terminated=True)
    assert episode_jerkiness(crash) == pytest.approx(1.02)
    assert episode_proximity(crash) == pytest.approx(0.3)
    no_steering = Episode({}, infos=[{"is_success": False}], rewards=[0.0])
    assert (episode_jerkiness(no_steering), episode_proximity(no_steering)) == (None, None)


def test_learner_metrics_count_collisions_as_terminations_without_success():
    crash = episode([0.0, 0.34, -0.34], [0.5, 0.3, 0.1], terminated=True)
    goal = episode([0.0, 0.0], [1.0, 0.8], terminated=True, success=True)
    time_limit = episode([0.1, 0.2], [0.6, 0.6])
    metrics = learner_metrics([crash, goal, time_limit])
    assert metrics == {
        "eval_episodes": 3,
        "eval_steps": 7,
        "collisions": 1,
        "successes": 1,
        "mean_return": pytest.approx(7 * 0.5 / 3),
        "jerkiness": pytest.approx((1.02 + 0.0 + 0.1) / 3),
        "proximity": pytest.approx((0.3 + 0.9 + 0.6) / 3),
    }
    assert learner_metrics([crash, Episode({}, infos=[{}], rewards=[0.0])])["jerkiness"] is None


# -- one run ------------------------------------------------------------------------------------------
def test_a_run_records_every_iterate_and_scoring_it_changes_nothing_it_learns():
    spec = RunSpec("eil", RIGHT_TURN, "paper", 0, 1, eval_every=1, eval_episodes=1)
    result = run_one(spec)
    records = result["records"]
    assert [r["iteration"] for r in records] == [-1, 0, 1]
    assert [r["eval_episodes"] for r in records] == [1, 1, None]  # the last iterate: the best is restored first
    assert [r["expert_samples"] for r in records[:2]] == [0, records[1]["steps"]]  # the demonstration
    assert records[-1]["best_suboptimality"] == min(r["suboptimality"] for r in records)
    assert result["final"]["suboptimality"] == records[-1]["best_suboptimality"]  # keep_best
    assert result["final"]["expert_samples"] == records[-1]["expert_samples"]
    assert result["threshold"] == 0.0 and result["key"] == spec.key
    unscored = run_one(RunSpec("eil", RIGHT_TURN, "paper", 0, 1, eval_every=0, eval_episodes=1))
    assert all(r["eval_episodes"] is None for r in unscored["records"])
    strip = ("wall_time", "learn_time", *EVAL_FIELDS)
    assert [{k: v for k, v in r.items() if k not in strip} for r in unscored["records"]] == [
        {k: v for k, v in r.items() if k not in strip} for r in records
    ]


# -- the experiments and the report ------------------------------------------------------------------------
def test_the_experiments_have_the_issues_sizes():
    sizes = {name: len(EXPERIMENTS[name]()) for name in EXPERIMENTS}
    # Fig. 5 twice: the converged refit and the refit of before (100 Adam steps)
    assert sizes["fig5"] == 2 * 4 * 2 * 10 and sizes["table2"] == 4 * 10 and sizes["fig8"] == 4 * 2 * 5
    assert sum(dict(spec.overrides) == BEFORE for spec in EXPERIMENTS["fig5"]()) == 4 * 2 * 10
    assert {spec.seed for spec in EXPERIMENTS["fig8"]()} == set(range(5))
    assert all(spec.total_timesteps == 200 for spec in EXPERIMENTS["fig6"]())
    # the conditions: the four algorithms where they apply, 10 seeds (5 for the neural cost)
    assert sizes["no_demo"] == sizes["unseen"] == 4 * 2 * 10 and sizes["estop"] == 3 * 2 * 10
    assert sizes["neural"] == (4 + 3 + 2) * 2 * 5
    assert {spec.preset for spec in EXPERIMENTS["neural"]()} == {"neural", "neural+no_demo"}
    # quick: 2 seeds of EIL and HG-DAgger in the paper preset, one EIL run of each new condition
    quick = grid(["quick"], seeds=3)
    assert len(quick) == 6 + 4 and "quick" not in FULL_REPORT
    assert {spec.preset for spec in quick} == {"paper", "estop", "neural", "no_demo", "unseen"}
    with pytest.raises(ValueError, match="unknown experiment"):
        grid(["fig7"])


def result_of(points, collisions=None):
    records = [
        {"expert_samples": x, "total_samples": 2 * x, "suboptimality": y, "collisions": c}
        for (x, y), c in zip(points, collisions or [None] * len(points), strict=True)
    ]
    return {"records": records, "final": {}}


def test_the_report_reads_samples_to_a_target_areas_and_zero_collisions_from_the_records():
    run = result_of([(0, 8.0), (60, 0.2), (70, 0.05), (80, 0.01)], [10, 5, 0, 0])
    assert stats.first_reach(run, 0.05) == 70 and stats.first_reach(run, 0.05, "total_samples") == 140
    assert stats.first_reach(run, 0.001) is None
    assert stats.normalised_area(run, "expert_samples", 75) == pytest.approx((60 * 8.0 + 10 * 0.2 + 5 * 0.05) / 75)
    assert stats.first_zero_collisions(run) == 70


def test_the_statistics_by_hand():
    run = result_of([(0, 8.0), (60, 0.2), (70, 0.05), (80, 0.01)])
    run["records"].insert(1, {"expert_samples": 30, "total_samples": 60, "suboptimality": None})  # not scored
    # past the last iterate its suboptimality holds: (60 * 8 + 10 * 0.2 + 10 * 0.05 + 20 * 0.01) / 100
    assert stats.normalised_area(run, "expert_samples", 100) == pytest.approx(4.827)
    assert math.isnan(stats.normalised_area(run, "expert_samples", 0))
    assert stats.first_reach(run, 8.0) == 0 and stats.first_reach(run, 0.1) == 70
    takeovers = [(-1, False, 5), (0, True, 0), (1, False, 2), (2, False, None), (3, False, 3)]
    records = [{"iteration": i, "demonstration": d, "takeovers": t} for i, d, t in takeovers]
    assert stats.takeovers_after_demonstration({"records": records}) == 5.0
    assert stats.Summary(12345.6, None, None, 1, 1).format() == "12346"
    assert stats.Summary(0.012345, 0.01, 0.02, 3, 2).format() == "0.0123 [0.01, 0.02] (2/3)"
    assert stats.Summary(2.0, 1.0, 3.0, 3, 3).format(count=True) == "2 [1, 3] (3/3)"
    assert stats.summarize([]).format() == "-"
    a, b = result_of([(0, 1.0), (10, 0.5)]), result_of([(2, 3.0), (12, 0.5), (22, 0.1)])
    xs, ys, lows, highs = stats.median_curve([a, b], "expert_samples", "suboptimality")
    assert xs.tolist() == [1.0, 11.0] and ys.tolist() == [2.0, 0.5]  # as long as the shortest run
    assert lows[1] == highs[1] == 0.5 and 1.0 <= lows[0] <= 2.0 <= highs[0] <= 3.0


def test_summaries_count_a_seed_that_did_not_reach_as_infinitely_many_samples():
    assert stats.summarize([1.0, 2.0, 3.0, None], censored=True).median == 2.5
    assert stats.summarize([1.0, 2.0, 3.0, None]).median == 2.0  # a missing value is left out
    half = stats.summarize([1.0, None], censored=True)
    assert math.isinf(half.median) and half.format() == "n.r. [1, n.r.] (1/2)"
    same = stats.summarize([4.0, 4.0, 4.0])
    assert (same.median, same.low, same.high, same.format()) == (4.0, 4.0, 4.0, "4 [4, 4]")
    spread = stats.summarize([1.0, 2.0, 3.0, 4.0, 5.0])
    assert spread.median == 3.0 and 1.0 <= spread.low <= 3.0 <= spread.high <= 5.0


def fake_result(spec):
    """A made-up result of ``spec``'s shape: suboptimality 8 / (iteration + 2 + seed), collisions
    falling to 0 at iteration 3, a threshold of 2 + 3 B_E (0 without one)."""
    n = spec.n_iterations if spec.n_iterations is not None else 2
    records = []
    for i in range(-1, n + 1):
        record = dict.fromkeys(RECORD_FIELDS)
        sub = 8.0 / (i + 2 + spec.seed)
        samples = 60 * (i + 1) + 5 * spec.seed
        record.update(iteration=i, demonstration=i == 0, steps=60, expert_samples=samples, total_samples=2 * samples)
        record.update(takeovers=int(i > 0), suboptimality=sub, best_suboptimality=sub, wall_time=i + 1.0)
        if spec.eval_every and i < n and (i == -1 or i % spec.eval_every == 0):
            record.update(eval_episodes=spec.eval_episodes, collisions=max(0, 3 - i), would_takeovers=max(0, 2 - i))
            record.update(successes=1, mean_return=float(i), jerkiness=0.5, proximity=0.6)
        records.append(record)
    b_e = dict(spec.overrides).get("gate.b_e")
    final = {
        **records[-1],
        "collisions": 0,
        "would_takeovers": 0,
        "mean_return": 1.0,
        "jerkiness": 0.4,
        "proximity": 0.7,
    }
    return {
        "key": spec.key,
        "spec": spec.to_dict(),
        "threshold": 0.0 if b_e is None else 2.0 + 3.0 * b_e,
        "records": records,
        "final": final,
        "wall_time": 1.0,
    }


def test_the_report_has_a_section_and_plots_for_every_experiment(tmp_path):
    run_grid(grid(FULL_REPORT, seeds=1), tmp_path, workers=1, run=fake_result, progress=False)
    entry = {"command": "sb3-eil benchmark --seeds 1", "experiments": list(FULL_REPORT), "seeds": 1}
    record_invocation(tmp_path, {**entry, "ran": 1, "skipped": 0, "failed": 0, "wall_time": 60.0})
    text = report.build_report(tmp_path).read_text()
    for title, _ in sections.SECTIONS.values():
        assert (f"## {title}" in text) == (title != sections.SECTIONS["quick"][0])
    assert "`sb3-eil benchmark --seeds 1`" in text and "0 missing" in text and "1 missing" not in text
    assert "The expert's default threshold, 0 (the other experiments'), is B_E = -0.67." in text
    assert "Target: HG-DAgger's median final suboptimality, 0.3077." in text  # 8 / 26 after 24 iterations
    for name in ("fig5", "fig6", "fig8", "fig8_return", "inconsistency"):
        assert (tmp_path / "report" / f"{name}.png").stat().st_size > 0
        assert f"({name}.png)" in text


def test_the_command_refuses_arguments_that_do_not_fit(tmp_path, capsys):
    for argv, message in [
        (["benchmark", "--quick", "--experiments", "fig5"], "leave out --experiments"),
        (["benchmark", "report", str(tmp_path)], "holds no benchmark results"),
        (["benchmark", "--quick", "--peer", "imitation"], "--peer builds another library's venv"),
        (["benchmark", "--experiments", "fig7"], "invalid choice: 'fig7'"),
    ]:
        with pytest.raises(SystemExit) as raised:
            cli.main(argv)
        assert raised.value.code == 2
        assert message in capsys.readouterr().err


@pytest.mark.slow
def test_quick_runs_its_grid_and_report_and_a_second_call_reruns_nothing(tmp_path, capsys):
    results = tmp_path / "results"
    argv = ["benchmark", "--quick", "--results", str(results), "--workers", "2", "--no-progress"]
    cli.main(argv)
    assert "8 runs done, 0 found done" in capsys.readouterr().out
    text = (results / "report" / "report.md").read_text()
    for part in ("## Quick: the tiny grid", "![quick_paper](quick_paper.png)", "expert samples to 0 collisions"):
        assert part in text
    assert "## Presets" in text and "### Preset `estop`" in text and "**estop**: The expert only stops" in text
    assert "`sb3-eil benchmark --quick --results" in text
    for preset in ("paper", "neural", "estop", "no_demo", "unseen"):
        assert (results / "report" / f"quick_{preset}.png").stat().st_size > 0
    cli.main(argv)
    assert "0 runs done, 8 found done" in capsys.readouterr().out
    (results / "report" / "report.md").unlink()
    cli.main(["benchmark", "report", str(results)])
    assert (results / "report" / "report.md").read_text().count("## Quick") == 1
    manifest = json.loads((results / "manifest.json").read_text())
    assert [(i["ran"], i["skipped"]) for i in manifest["invocations"]] == [(8, 0), (0, 8)]


@pytest.mark.slow  # a Ray cluster of 2 worker processes
def test_the_same_grid_runs_on_a_ray_cluster(tmp_path):
    ray = pytest.importorskip("ray")
    specs = [RunSpec(a, RIGHT_TURN, "paper", 0, 1, eval_every=0, eval_episodes=1) for a in ("eil", "hg_dagger")]
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        outcome = run_grid(specs, tmp_path, ray_address="auto", progress=False)
    finally:
        ray.shutdown()
    assert (len(outcome.ran), outcome.failed) == (2, {})
    assert sorted(load_results(tmp_path)) == sorted(spec.key for spec in specs)


def test_the_peer_comparison_is_written_once_and_read_by_the_report(tmp_path, monkeypatch):
    from sb3_eil.benchmark import peer, suite

    calls = []

    def record(library):
        def run(seeds, **kwargs):
            calls.append(library)
            return [
                {"algorithm": "dagger", "library": library, "seed": s, "reached": True, "expert_samples": 100 * (s + 1)}
                for s in seeds
            ]

        return run

    monkeypatch.setattr(peer, "our_cartpole", record("sb3-eil"))
    monkeypatch.setattr(peer, "run_imitation_peer", record("imitation"))
    table = suite.compare_with_imitation(tmp_path / "peer", range(3))
    assert "| DAgger | sb3-eil | 200 | 100-300 | 3/3 |" in table.read_text()
    suite.compare_with_imitation(tmp_path / "peer", range(3))  # done for these seeds: kept
    assert calls == ["sb3-eil", "imitation"]
    suite.compare_with_imitation(tmp_path / "peer", range(2))  # other seeds: run again
    assert calls == ["sb3-eil", "imitation"] * 2


def test_the_recorded_command_names_every_flag_that_changes_the_runs():
    from sb3_eil import cli
    from sb3_eil.cli.benchmark import command_of

    argv = ["benchmark", "--experiments", "fig5", "--seeds", "3", "--peer", "imitation", "--results", "r"]
    args = cli.build_parser().parse_args(argv)
    assert command_of(args) == "sb3-eil benchmark --experiments fig5 --results r --seeds 3 --peer imitation"
