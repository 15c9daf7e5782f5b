"""Data that travels: a data_dir exported to Minari and loaded back by Minari with every step and
label; a Minari dataset (or plain arrays) as the demonstration; format-1 folders still load and export."""

import argparse
import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from recording import Recorder
from test_data_safety import dead_pid

import sb3_eil
from sb3_eil import EIL, HGDAgger, cli
from sb3_eil.cli import export, parsers
from sb3_eil.common.data_dir import ROW_DTYPES, DataDir
from sb3_eil.common.datasets import Demonstration, demonstrations_of, export_minari
from sb3_eil.common.episodes import Labeler
from sb3_eil.common.files import host_tag
from sb3_eil.common.labeling import BAD, INTERVENTION
from sb3_eil.config import ConfigError

minari = pytest.importorskip("minari")
# Minari's advice to record an author and a code link
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:minari.*")

ENV = "CartPole-v1"  # Box(4,) observations, Discrete(2): a spec any Gymnasium makes
OBS, ACTIONS = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), gym.spaces.Discrete(2)
#: HG-DAgger's labelling (learner steps are not trained on: label 0), with the rejected proposals kept BAD
HG_DAGGER = Labeler(lambda intervened, failed: np.where(intervened, INTERVENTION, 0).astype(np.uint8), len, True)


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def obs(value: float) -> np.ndarray:
    return np.full(4, value, dtype=np.float32)


def step(buffer, env, t, executed, learner, expert, intervened, takeover=False, reward=1.0, done=False, **info):
    info = {
        "executed_action": executed,
        "learner_action": learner,
        "expert_action": expert,
        "intervened": intervened,
        "expert_sample": intervened,
        "takeover": takeover,
        **info,
    }
    buffer.add_step(env, obs(t + 10 * env), info, None, reward, done)


def recorded_buffer(folder) -> Recorder:
    """Two envs: env 0 settles every step (one chunk per step), takes over at step 2 (its learner
    proposed another action: a rejected row) and terminates; env 1 is truncated by its time
    limit; env 0's next episode is cut by a new learn()."""
    buffer = Recorder(OBS, ACTIONS)
    buffer.attach(DataDir(folder, OBS, ACTIONS, "HGDAgger", env_spec=gym.spec(ENV)))
    buffer.start_episodes(2, HG_DAGGER, iteration=3)
    steps0 = [(0, 0, 0, False), (1, 1, 0, False), (1, 0, 1, True), (0, 0, 0, True), (1, 1, 1, False)]
    for t, (executed, learner, expert, intervened) in enumerate(steps0):
        done = t == 4
        extra = {"terminal_observation": obs(99)} if done else {}
        step(buffer, 0, t, executed, learner, expert, intervened, t == 2, reward=t / 2, done=done, **extra)
        if done:
            buffer.close_episode(0, failed=True, iteration=3)
        else:
            buffer.settle(0, iteration=3)
        if t < 3:
            last = t == 2
            extra = {"terminal_observation": obs(77), "TimeLimit.truncated": True} if last else {}
            step(buffer, 1, t, 1, 0, 1, True, t == 0, reward=-1.0, done=last, **extra)
            if last:
                buffer.close_episode(1, failed=False, iteration=3)
    step(buffer, 0, 20, 0, 0, 1, False)
    step(buffer, 0, 21, 1, 0, 1, True, True)
    buffer.start_episodes(2, HG_DAGGER, iteration=4, last_obs=np.stack([obs(55), obs(66)]))
    buffer.data.unlock()
    return buffer


#: what Minari must give back, episode by episode (the infos' entry 0 is the reset: no step)
EXPECTED = [
    {
        "observations": [0, 1, 2, 3, 4, 99],
        "actions": [0, 1, 1, 0, 1],
        "rewards": [0, 0.5, 1, 1.5, 2],
        "terminations": [0, 0, 0, 0, 1],
        "truncations": [0, 0, 0, 0, 0],
        "label": [0, 0, 0, 4, 4, 0],
        "learner_action": [-1, 0, 1, 0, 0, 1],
        "expert_action": [-1, 0, 0, 1, 0, 1],
        "intervened": [0, 0, 0, 1, 1, 0],
        "takeover": [0, 0, 0, 1, 0, 0],
        "rejected": [0, 0, 0, 1, 0, 0],
        "iteration": [-1, 3, 3, 3, 3, 3],
    },
    {
        "observations": [10, 11, 12, 77],
        "actions": [1, 1, 1],
        "rewards": [-1, -1, -1],
        "terminations": [0, 0, 0],
        "truncations": [0, 0, 1],
        "label": [0, 4, 4, 4],
        "learner_action": [-1, 0, 0, 0],
        "expert_action": [-1, 1, 1, 1],
        "intervened": [0, 1, 1, 1],
        "takeover": [0, 1, 0, 0],
        "rejected": [0, 1, 0, 0],
        "iteration": [-1, 3, 3, 3],
    },
    {
        "observations": [20, 21, 55],
        "actions": [0, 1],
        "rewards": [1, 1],
        "terminations": [0, 0],
        "truncations": [0, 1],  # cut by a new learn(): the env is reset before its next step
        "label": [0, 0, 4],
        "learner_action": [-1, 0, 0],
        "expert_action": [-1, 1, 1],
        "intervened": [0, 0, 1],
        "takeover": [0, 0, 1],
        "rejected": [0, 0, 1],
        "iteration": [-1, 4, 4],
    },
]


def assert_episodes(dataset, expected):
    episodes = list(dataset.iterate_episodes())
    assert len(episodes) == len(expected)
    for episode, want in zip(episodes, expected, strict=True):
        assert episode.observations[:, 0].tolist() == want["observations"]
        for name in ("actions", "rewards", "terminations", "truncations"):
            assert getattr(episode, name).tolist() == want[name], name
        for name in ("label", "learner_action", "expert_action", "intervened", "takeover", "rejected", "iteration"):
            assert episode.infos[name].tolist() == want[name], name


def test_a_data_dir_exports_to_minari_and_loads_back_with_every_step_and_label(tmp_path):
    buffer = recorded_buffer(tmp_path / "data")
    # the buffer trains on the expert's steps and the rejected proposal only
    i, b = INTERVENTION, BAD
    # in the order written: A's takeover (and the learner's rejected proposal), B, A's step 3, C's takeover
    assert buffer.array("labels").tolist() == [i, b, i, i, i, b, i, i, b]
    export_minari(tmp_path / "data", "sb3-eil-test/hg-dagger-v0")
    dataset = minari.load_dataset("sb3-eil-test/hg-dagger-v0")
    assert (dataset.spec.env_spec.id, dataset.total_episodes, dataset.total_steps) == (ENV, 3, 10)
    assert dataset.storage.metadata["algorithm_name"] == "sb3-eil HGDAgger"
    assert_episodes(dataset, EXPECTED)
    # a resumed run loads the trained rows only, the same as before
    resumed = Recorder(OBS, ACTIONS)
    resumed.attach(DataDir(tmp_path / "data", OBS, ACTIONS, "HGDAgger"))
    for name in ("observations", *ROW_DTYPES):
        assert np.array_equal(resumed.array(name), buffer.array(name)), name
    assert resumed.next_episode == 3


def test_a_minari_dataset_is_the_demonstration_as_an_expert_episode_would_be(tmp_path):
    recorded_buffer(tmp_path / "data")
    export_minari(tmp_path / "data", "demo-v0")
    episodes = demonstrations_of("demo-v0", OBS, ACTIONS)  # an id: loaded with minari.load_dataset
    assert [len(e.actions) for e in episodes] == [5, 3, 2]
    buffer = Recorder(OBS, ACTIONS)
    buffer.attach(DataDir(tmp_path / "demo_data", OBS, ACTIONS, "EIL"))
    assert buffer.add_demonstrations(episodes, iteration=0) == 10
    actions = [0, 1, 1, 0, 1, 1, 1, 1, 0, 1]
    assert buffer.array("observations")[:, 0].tolist() == [0, 1, 2, 3, 4, 10, 11, 12, 20, 21]
    for name in ("actions", "learner_actions", "expert_actions"):
        assert buffer.array(name).tolist() == actions
    assert buffer.array("labels").tolist() == [INTERVENTION] * 10
    assert buffer.stats.expert_samples == 10
    # written to the data_dir as demonstrations, with their end and final observations
    buffer.data.unlock()
    export_minari(tmp_path / "demo_data", "again-v0", env=ENV)
    again = [dict(want, label=[0] + [4] * (len(want["label"]) - 1)) for want in EXPECTED]
    for want in again:
        n = len(want["actions"])
        want |= {"learner_action": [-1, *want["actions"]], "expert_action": [-1, *want["actions"]]}
        want |= {"intervened": [0] + [1] * n, "takeover": [0] * (n + 1), "rejected": [0] * (n + 1)}
        want["iteration"] = [-1] + [0] * n
    assert_episodes(minari.load_dataset("again-v0"), again)


def test_demonstrations_from_arrays_and_mismatches_refused(tmp_path):
    observations, actions = np.stack([obs(0), obs(1)]), np.array([1, 0])
    (episode,) = demonstrations_of((observations, actions), OBS, ACTIONS)
    assert np.isnan(episode.rewards).all() and episode.terminated.tolist() == episode.truncated.tolist() == [0, 0]
    assert len(demonstrations_of([Demonstration(observations, actions)] * 2, OBS, ACTIONS)) == 2
    with pytest.raises(ValueError, match=r"observations has shape \(2, 4\), expected \(2, 3\)"):
        demonstrations_of((observations, actions), gym.spaces.Box(0, 1, (3,)), ACTIONS)
    with pytest.raises(ValueError, match=r"expert actions outside the action space Discrete\(2\): \[0, 2\]"):
        demonstrations_of((observations, np.array([2, 0])), OBS, ACTIONS)
    with pytest.raises(TypeError, match="pass a Minari dataset"):
        demonstrations_of(3, OBS, ACTIONS)
    recorded_buffer(tmp_path / "data")
    dataset = export_minari(tmp_path / "data", "other-v0")
    with pytest.raises(ValueError, match=r"'other-v0' has another observation space than this model: Box.*\(5,\)"):
        demonstrations_of(dataset, gym.spaces.Box(0, 1, (5,)), ACTIONS)
    masked = Recorder(OBS, ACTIONS)
    masked.buffer.masked = True
    with pytest.raises(ValueError, match="this env has action masks, the demonstration has none"):
        masked.add_demonstrations([episode], iteration=0)


def write_format_1(folder) -> None:
    """A folder as sb3-eil wrote it before format 2: trained rows only, no episode fields."""
    folder.mkdir()
    manifest = {"format_version": 1, "observation_space": {"type": "Box", "shape": [4], "dtype": "float32"}}
    manifest |= {"action_space": {"type": "Discrete", "n": 2, "start": 0}, "algorithm": "EIL"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    rows = {"observations": np.stack([obs(0), obs(1), obs(2)]), "actions": np.array([0, 1, 1])}
    rows |= {"learner_actions": np.array([0, 1, 0]), "expert_actions": np.array([1, 1, 1])}
    rows |= {"labels": np.array([1, 2, 4], np.uint8), "iterations": np.zeros(3, np.int32)}
    np.savez(folder / "chunk_00000000.npz", **rows)


def test_format_1_chunks_load_and_export_with_a_warning_and_the_first_writer_moves_the_manifest_on(tmp_path):
    folder = tmp_path / "old"
    write_format_1(folder)
    with pytest.warns(UserWarning, match="1 chunk.s. of format 1"):
        export_minari(folder, "old-v0", env=ENV)
    (episode,) = minari.load_dataset("old-v0").iterate_episodes()
    assert episode.observations[:, 0].tolist() == [0, 1, 2, 2]  # the last repeated: no final observation
    assert episode.actions.tolist() == [0, 1, 1] and np.isnan(episode.rewards).all()
    assert episode.truncations.tolist() == [0, 0, 1] and episode.infos["label"].tolist() == [0, 1, 2, 4]
    buffer = Recorder(OBS, ACTIONS)
    with pytest.warns(UserWarning, match="format 1"):
        assert buffer.attach(DataDir(folder, OBS, ACTIONS, "EIL", env_spec=gym.spec(ENV))) == 3
    buffer.start_episodes(1, HG_DAGGER, iteration=1)
    step(buffer, 0, 5, 1, 0, 1, True, done=True, terminal_observation=obs(6))
    buffer.close_episode(0, failed=False, iteration=1)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert (manifest["format_version"], manifest["format_1_chunks_below"], manifest["algorithm"]) == (2, 1, "EIL")
    assert json.loads(manifest["env_spec"])["id"] == ENV
    buffer.data.unlock()
    with pytest.warns(UserWarning, match="1 chunk.s. of format 1"):
        dataset = export_minari(folder, "both-v0")
    assert [e.observations[:, 0].tolist() for e in dataset.iterate_episodes()] == [[0, 1, 2, 2], [5, 6]]


def test_the_export_command(tmp_path, capsys):
    recorded_buffer(tmp_path / "data")
    parser = argparse.ArgumentParser()
    parsers.add_export(parser.add_subparsers(dest="command"))
    export.run(parser.parse_args(["export", "--format", "minari", str(tmp_path / "data"), "--dataset-id", "cli-v0"]))
    assert "wrote the Minari dataset 'cli-v0': 3 episodes, 10 steps" in capsys.readouterr().out
    assert minari.load_dataset("cli-v0").total_steps == 10
    with pytest.raises(ConfigError, match="already exists.*pass another --dataset-id"):
        export.run(parser.parse_args(["export", str(tmp_path / "data"), "--dataset-id", "cli-v0"]))
    with pytest.raises(ConfigError, match="is not a data folder .no manifest.json."):
        export.run(parser.parse_args(["export", str(tmp_path)]))
    write_format_1(tmp_path / "old")
    with pytest.raises(ConfigError, match="records no env spec.*--env ENV_ID"):
        export.run(parser.parse_args(["export", str(tmp_path / "old")]))


def test_a_run_exports_every_step_and_a_model_demonstrates_from_the_dataset(tmp_path):
    counter = "sb3_eil/CounterExample-v0"
    hg = HGDAgger(counter, data_dir=str(tmp_path / "data"), validation_set=None, seed=0).learn(n_iterations=2)
    assert json.loads(json.loads((tmp_path / "data" / "manifest.json").read_text())["env_spec"])["id"] == counter
    dataset = export_minari(tmp_path / "data", "counter-v0")  # the env from the manifest
    episodes = list(dataset.iterate_episodes())
    assert sum(len(e.actions) for e in episodes) == hg.num_timesteps
    assert all(e.terminations[-1] and len(e.observations) == len(e.actions) + 1 for e in episodes)
    labels = np.concatenate([e.infos["label"][1:] for e in episodes])
    assert np.count_nonzero(labels) == hg.replay_buffer.size()  # learner steps exported too, labelled 0
    model = EIL(counter, demonstrations="counter-v0", validation_set=None, seed=0)
    assert model.n_demo_episodes == 0
    model.learn(n_iterations=0)
    assert model.history[0]["demonstration"] and model.history[0]["expert_samples"] == hg.num_timesteps
    assert model.num_timesteps == 0  # no env step for it
    assert model.replay_buffer.label_counts() == {"good": 0, "bad": 0, "intervention": hg.num_timesteps}


def test_the_export_command_prints_one_line_and_no_warning(tmp_path, capsys):
    recorded_buffer(tmp_path / "data")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli.main(["export", str(tmp_path / "data"), "--dataset-id", "quiet-v0"])
    assert [str(warning.message) for warning in caught] == []
    out, err = capsys.readouterr()
    assert len(out.splitlines()) == 1 and err == ""
    metadata = minari.load_dataset("quiet-v0").storage.metadata
    assert metadata["code_permalink"] == f"sb3-eil=={sb3_eil.__version__}" and "author" not in metadata
    cli.main(["export", str(tmp_path / "data"), "--dataset-id", "credited-v0", "--author", "A. Driver"])
    assert "A. Driver" in str(minari.load_dataset("credited-v0").storage.metadata["author"])


def test_an_export_that_fails_half_way_leaves_no_dataset_and_the_next_one_writes_it(tmp_path, monkeypatch):
    from minari.dataset._storages.hdf5_storage import HDF5Storage

    recorded_buffer(tmp_path / "data")
    real = HDF5Storage.update_episodes

    def half(self, episodes):
        real(self, list(episodes)[:1])
        raise KeyboardInterrupt  # killed after its first episode

    monkeypatch.setattr(HDF5Storage, "update_episodes", half)
    with pytest.raises(KeyboardInterrupt):
        export_minari(tmp_path / "data", "cut/export-v0")
    assert "cut/export-v0" not in minari.list_local_datasets()
    monkeypatch.setattr(HDF5Storage, "update_episodes", real)
    killed = tmp_path / f".sb3_eil.{dead_pid()}.{host_tag()}.abc.tmp"  # a SIGKILLed export's folder
    (killed / "cut" / "export-v0").mkdir(parents=True)
    dataset = export_minari(tmp_path / "data", "cut/export-v0")
    assert dataset.total_episodes == len(EXPECTED) == minari.load_dataset("cut/export-v0").total_episodes
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".sb3_eil.")]  # both folders gone


def test_a_partial_dataset_under_the_id_is_named_with_the_fix(tmp_path):
    recorded_buffer(tmp_path / "data")
    (tmp_path / "minari" / "half-v0" / "data").mkdir(parents=True)  # an older export, killed
    with pytest.raises(ValueError, match=r"half-v0 already exists, and does not load .*minari delete half-v0"):
        export_minari(tmp_path / "data", "half-v0")
