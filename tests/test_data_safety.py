"""Nothing the expert gave is lost: data_dir under kills, concurrent writers, gaps, corrupt files,
another env's rows; atomic model saves."""

import errno
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from sb3_eil import EIL, HGDAgger, cli
from sb3_eil.common import files
from sb3_eil.common.data_dir import DataDir, DataDirError, read_manifest
from sb3_eil.common.files import atomic_write

RIGHT_TURN = "sb3_eil/RightTurn-v0"
COUNTER = "sb3_eil/CounterExample-v0"


def chunks(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("chunk_*.npz"))


def rows_in(folder: Path) -> int:
    total = 0
    for path in folder.glob("chunk_*.npz"):
        with np.load(path) as data:
            total += len(data["labels"])
    return total


# -- one writer at a time ------------------------------------------------------------------------


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    space, actions = gym.spaces.Box(0, 1, (2,)), gym.spaces.Discrete(2)
    first = DataDir(tmp_path, space, actions, "EIL")
    first.lock()
    second = DataDir(tmp_path, space, actions, "EIL")
    with pytest.raises(
        DataDirError, match=rf"being written by another process \(pid {os.getpid()}\).*another data_dir"
    ):
        second.lock()
    first.unlock()
    second.lock()  # free again
    second.unlock()


def test_a_model_learning_on_a_data_dir_in_use_is_refused(tmp_path):
    holder = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)
    holder.data_writer.data.lock()  # as while it learns
    other = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=1)
    with pytest.raises(DataDirError, match="being written by another process"):
        other.learn(n_iterations=1)
    assert chunks(tmp_path) == []  # nothing was collected
    holder.close()
    other.learn(n_iterations=1)
    assert not other.data_writer.data.locked  # released when learn() returns


@pytest.mark.slow
def test_a_killed_holder_never_blocks_the_next_run(tmp_path):
    script = f"""
        import os, signal, gymnasium as gym
        from sb3_eil.common.data_dir import DataDir
        DataDir({str(tmp_path)!r}, gym.spaces.Box(0, 1, (2,)), gym.spaces.Discrete(2), "EIL").lock()
        os.kill(os.getpid(), signal.SIGKILL)
    """
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True)
    assert result.returncode == -signal.SIGKILL
    DataDir(tmp_path, gym.spaces.Box(0, 1, (2,)), gym.spaces.Discrete(2), "EIL").lock()


# -- numbering: never overwrite ------------------------------------------------------------------


def test_a_gap_in_the_chunk_numbers_never_makes_a_run_overwrite_a_chunk(tmp_path):
    EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0).learn(n_iterations=2)
    assert chunks(tmp_path) == ["chunk_00000000.npz", "chunk_00000001.npz", "chunk_00000002.npz"]
    (tmp_path / "chunk_00000001.npz").unlink()
    last = (tmp_path / "chunk_00000002.npz").read_bytes()
    EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=1).learn(n_iterations=1)
    assert chunks(tmp_path) == ["chunk_00000000.npz", "chunk_00000002.npz", "chunk_00000003.npz"]
    assert (tmp_path / "chunk_00000002.npz").read_bytes() == last


def test_chunk_names_never_collide_even_when_the_next_number_is_taken(tmp_path):
    data = DataDir(tmp_path, gym.spaces.Box(0, 1, (2,)), gym.spaces.Discrete(2), "EIL")
    data.lock()
    (tmp_path / "chunk_00000000.npz").write_bytes(b"someone else's")  # appears after the lock was taken
    rows = {"labels": np.ones(1, np.uint8)}
    assert data.write(rows).name == "chunk_00000001.npz"
    assert (tmp_path / "chunk_00000000.npz").read_bytes() == b"someone else's"


# -- corrupt chunks ------------------------------------------------------------------------------


def corrupt(path: Path, how: str) -> None:
    with np.load(path) as data:
        rows = {name: data[name] for name in data.files}
    if how == "truncated":
        path.write_bytes(path.read_bytes()[:100])
        return
    if how == "empty":
        path.write_bytes(b"")
        return
    if how == "random bytes":
        path.write_bytes(np.random.default_rng(0).bytes(500))
        return
    if how == "wrong shapes":
        rows["observations"] = rows["observations"][:, :3]
    elif how == "missing field":
        del rows["expert_actions"]
    elif how == "labels out of range":
        rows["labels"][0] = 9
    elif how == "another dtype":
        rows["actions"] = rows["actions"].astype(np.float32)
    with open(path, "wb") as f:
        np.savez(f, **rows)


CORRUPTIONS = {
    "truncated": "not a readable chunk",
    "empty": "not a readable chunk",
    "random bytes": "not a readable chunk",
    "wrong shapes": r"field observations has shape \(\d+, 3, 5\), expected \(\d+, 64, 5\)",
    "missing field": "missing field.*expert_actions",
    "labels out of range": "labels out of range",
    "another dtype": "field actions has dtype float32, expected int64",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recorded")
    EIL(RIGHT_TURN, data_dir=str(folder), seed=0).learn(n_iterations=1)
    return folder


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_a_corrupt_chunk_is_named_with_what_is_wrong_or_skipped(how, recorded, tmp_path):
    for path in recorded.iterdir():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    rows = rows_in(tmp_path)
    corrupt(tmp_path / "chunk_00000001.npz", how)
    with pytest.raises(DataDirError, match=rf"chunk_00000001\.npz: {CORRUPTIONS[how]}.*skip_corrupt_data=True"):
        EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)
    with pytest.warns(UserWarning, match="skipped a corrupt chunk"):
        model = EIL(RIGHT_TURN, data_dir=str(tmp_path), skip_corrupt_data=True, seed=0)
    with np.load(tmp_path / "chunk_00000000.npz") as first:
        assert model.replay_buffer.size() == len(first["labels"]) < rows
    assert [p.name for p in model.data_writer.data.skipped] == ["chunk_00000001.npz"]


# -- the manifest ----------------------------------------------------------------------------------


def test_rows_from_another_env_are_refused_on_resume_and_in_load_replay_buffer(tmp_path):
    model = EIL(RIGHT_TURN, data_dir=str(tmp_path / "data"), seed=0).learn(n_iterations=1)
    assert (tmp_path / "data" / "manifest.json").exists()
    with pytest.raises(
        DataDirError, match=r"holds rows of another env: its observation_space is .*64, 5.*this model's is"
    ):
        EIL(COUNTER, data_dir=str(tmp_path / "data"))
    model.save_replay_buffer(tmp_path / "buffer")
    other = EIL(COUNTER)
    with pytest.raises(
        ValueError, match=r"holds rows of another env: its observation space is Box.*64, 5.*this model's is Box"
    ):
        other.load_replay_buffer(tmp_path / "buffer.pkl")


def test_a_resumed_run_with_aggregate_false_trains_on_its_own_newest_rows(tmp_path):
    first = EIL(RIGHT_TURN, aggregate=False, data_dir=str(tmp_path), seed=0).learn(n_iterations=2)
    newest = first.replay_buffer.max_iteration()
    resumed = EIL(RIGHT_TURN, aggregate=False, data_dir=str(tmp_path), seed=1)
    assert resumed.iteration_offset == newest
    before = resumed.replay_buffer.size()
    resumed.learn(n_iterations=1, log_interval=0)  # no dump: the last iteration's values stay readable
    new_rows = resumed.replay_buffer.rows(newest + 1)
    assert len(new_rows) == resumed.replay_buffer.size() - before > 0  # numbered past the resumed ones
    fitted = resumed.logger.name_to_value
    counts = resumed.replay_buffer.label_counts(newest + 1)
    assert [fitted[f"train/n_{label}"] for label in counts] == list(counts.values())
    assert sum(counts.values()) >= len(new_rows) > 0 and counts != resumed.replay_buffer.label_counts(None)


def dead_pid() -> int:
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(child.stdout)


def test_only_stale_temporary_files_are_cleaned_and_chunks_get_the_usual_permissions(tmp_path):
    host = files.host_tag()
    dead = tmp_path / f".sb3_eil.{dead_pid()}.{host}.abc.tmp"  # a killed writer's
    alive = tmp_path / f".sb3_eil.{os.getpid()}.{host}.def.tmp"  # a save being written now
    fresh = tmp_path / ".sb3_eil.ghi.tmp"  # no pid: stale only when old
    old = tmp_path / ".sb3_eil.jkl.tmp"
    for path in (dead, alive, fresh, old):
        path.write_bytes(b"half a file")
    long_ago = time.time() - files.STALE_AFTER - 60
    os.utime(old, (long_ago, long_ago))
    EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0).learn(n_iterations=1)
    assert (alive.exists(), fresh.exists(), dead.exists(), old.exists()) == (True, True, False, False)
    umask = os.umask(0)
    os.umask(umask)
    assert {(tmp_path / name).stat().st_mode & 0o777 for name in chunks(tmp_path)} == {0o666 & ~umask}


def test_a_save_removes_a_killed_saves_temporary_file_but_not_a_live_one(tmp_path):
    model = EIL(COUNTER, seed=0)
    dead = tmp_path / f".sb3_eil.{dead_pid()}.{files.host_tag()}.abc.tmp"
    alive = tmp_path / f".sb3_eil.{os.getpid()}.{files.host_tag()}.def.tmp"
    dead.write_bytes(b"a killed save")
    alive.write_bytes(b"a save in progress")
    model.save(tmp_path / "model")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([alive.name, "model.zip"])


# -- kills at every point ------------------------------------------------------------------------

CHILD = """
import os, signal, sys
import numpy as np
import torch as th
th.set_num_threads(1)
from stable_baselines3.common.callbacks import BaseCallback
from sb3_eil import EIL
import sb3_eil.common.data_dir as data_dir_module
import sb3_eil.common.files as files

point, when = sys.argv[2], int(sys.argv[3])
calls = {"n": 0}

def kill_on(name, real):
    def wrapper(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == when:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(*args, **kwargs)
    return wrapper

if point == "before link":  # the chunk's temporary file is written, not yet in place
    files.os.link = kill_on("link", os.link)
elif point == "during write":  # half of the temporary file written
    real_savez = np.savez
    def savez(f, **rows):
        calls["n"] += 1
        if calls["n"] == when:
            f.write(b"PK\\x03\\x04 half")
            f.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        real_savez(f, **rows)
    data_dir_module.np.savez = savez

class Kill(BaseCallback):
    def _on_step(self):
        if point == "mid episode" and self.num_timesteps == when:
            os.kill(os.getpid(), signal.SIGKILL)
        return True

real_write = data_dir_module.DataDir.write
def write(self, rows):
    path = real_write(self, rows)
    print(path.name, flush=True)  # confirmed
    return path
data_dir_module.DataDir.write = write
EIL("sb3_eil/RightTurn-v0", data_dir=sys.argv[1], validation_set=None, seed=0).learn(n_iterations=10, callback=Kill())
"""


@pytest.mark.slow
@pytest.mark.parametrize(("point", "when"), [("before link", 3), ("during write", 2), ("mid episode", 150)])
def test_a_sigkill_at_any_point_loses_no_closed_episode(point, when, tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", CHILD, str(tmp_path), point, str(when)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == -signal.SIGKILL, result.stderr
    confirmed = result.stdout.split()
    assert confirmed and set(confirmed) <= set(chunks(tmp_path))
    resumed = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)  # every chunk there reads back
    assert resumed.replay_buffer.size() == rows_in(tmp_path)
    resumed.learn(n_iterations=1)
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


@pytest.mark.slow
def test_model_save_is_atomic_under_sigkill(tmp_path):
    script = f"""
        import os, signal
        from sb3_eil import EIL
        import sb3_eil.common.files as files
        model = EIL("sb3_eil/CounterExample-v0", seed=0)
        model.save({str(tmp_path / "model")!r})
        model.learn(n_iterations=2)
        files.os.replace = lambda *a: os.kill(os.getpid(), signal.SIGKILL)
        model.save({str(tmp_path / "model")!r})
    """
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, timeout=120)
    assert result.returncode == -signal.SIGKILL
    loaded = EIL.load(tmp_path / "model")  # the first, whole zip
    assert loaded.n_refits == 0
    assert zipfile.ZipFile(tmp_path / "model.zip").testzip() is None


def test_atomic_write_leaves_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "f"
    target.write_bytes(b"old")

    def fail(f):
        f.write(b"new, half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, fail)
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


# -- loading the wrong thing -----------------------------------------------------------------------


def test_loading_with_the_wrong_class_names_the_class_that_saved_it(tmp_path):
    from stable_baselines3 import DQN

    EIL(COUNTER, seed=0).save(tmp_path / "eil")
    with pytest.raises(ValueError, match=r"saved by sb3_eil's EIL: load it with sb3_eil.EIL.load\(path\)"):
        HGDAgger.load(tmp_path / "eil")
    with pytest.raises(TypeError, match=r"sb3_eil policy.*EIL.load\(path\)"):
        DQN.load(tmp_path / "eil")
    DQN("MlpPolicy", "CartPole-v1", buffer_size=10).save(tmp_path / "dqn")
    with pytest.raises(
        ValueError, match=r"saved by stable_baselines3's DQN .*not by sb3_eil: load it with stable_baselines3.DQN.load"
    ):
        EIL.load(tmp_path / "dqn")
    (tmp_path / "text.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="is not a model saved by Stable-Baselines3"):
        EIL.load(tmp_path / "text.zip")


# -- two writers one after the other, a lost lock, a full disk, a cut episode ---------------------


def episode_ids(folder: Path) -> list[int]:
    """The id of each closing chunk (one per episode closed in the folder)."""
    ids = []
    for path in folder.glob("chunk_*.npz"):
        with np.load(path) as data:
            if bool(data["closed"]):
                ids.append(int(data["episode"]))
    return ids


@pytest.mark.parametrize("first", [0, 1])
def test_two_models_opened_on_one_data_dir_never_close_the_same_episode_id(first, tmp_path):
    models = [HGDAgger(RIGHT_TURN, data_dir=str(tmp_path), validation_set=None, seed=seed) for seed in (0, 1)]
    models[first].learn(n_iterations=1)
    later = models[1 - first]
    later.learn(n_iterations=1)  # reads the first model's chunks when it takes the lock
    ids = episode_ids(tmp_path)
    closed = sum(len(model.history) for model in models)  # an episode per iteration (the first's demonstration too)
    assert len(ids) == len(set(ids)) == closed == 3
    assert later.replay_buffer.size() == HGDAgger(RIGHT_TURN, data_dir=str(tmp_path)).replay_buffer.size()


def test_a_writer_whose_lock_file_was_removed_stops_and_writes_its_rows_later(tmp_path):
    class RemoveLock(BaseCallback):
        def _on_step(self):
            if self.num_timesteps == 5:
                (tmp_path / ".lock").unlink()
            return True

    model = HGDAgger(RIGHT_TURN, data_dir=str(tmp_path), validation_set=None, seed=0)
    with pytest.raises(DataDirError, match=r"\.lock was deleted while this process held it: a second writer"):
        model.learn(n_iterations=1, callback=RemoveLock())
    assert chunks(tmp_path) == []  # the demonstration's chunk waits in memory
    other = DataDir(tmp_path, model.observation_space, model.action_space, "HGDAgger")
    other.lock()  # the second writer, on a new .lock
    with pytest.raises(DataDirError, match="being written by another process"):
        model.learn(n_iterations=1, reset_num_timesteps=False)
    other.unlock()
    model.learn(n_iterations=1, reset_num_timesteps=False)
    assert rows_in(tmp_path) == model.num_timesteps  # every step reached the folder


def test_rows_that_failed_to_write_on_a_full_disk_are_written_by_the_next_learn(tmp_path, monkeypatch):
    import sb3_eil.common.data_dir as data_dir_module

    real = data_dir_module.write_new_file
    full = {"disk": True}

    def write_new_file(*args):
        if full["disk"]:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*args)

    model = HGDAgger(RIGHT_TURN, data_dir=str(tmp_path), validation_set=None, seed=0).learn(n_iterations=1)
    monkeypatch.setattr(data_dir_module, "write_new_file", write_new_file)
    with pytest.raises(DataDirError, match=r"1 chunk\(s\), \d+ rows, could not be written .*No space left.*next learn"):
        model.learn(n_iterations=1, reset_num_timesteps=False)
    with pytest.raises(DataDirError, match="could not be written"):  # still full: refused before any step
        model.learn(n_iterations=1, reset_num_timesteps=False)
    full["disk"] = False
    model.learn(n_iterations=1, reset_num_timesteps=False)
    assert rows_in(tmp_path) == model.num_timesteps
    assert HGDAgger(RIGHT_TURN, data_dir=str(tmp_path)).replay_buffer.size() == model.replay_buffer.size()


@pytest.mark.parametrize("algorithm", [HGDAgger, EIL])
def test_a_step_budget_writes_the_settled_rows_of_the_episode_it_cuts(algorithm, tmp_path):
    model = algorithm(RIGHT_TURN, data_dir=str(tmp_path), n_demo_episodes=0, validation_set=None, seed=0)
    model.learn(total_timesteps=30)
    # HG-DAgger's labels are all settled; EIL's last alpha_l = 15 learner steps wait for what follows
    unsettled = 0 if algorithm is HGDAgger else 15
    assert model.num_timesteps - unsettled <= rows_in(tmp_path) <= model.num_timesteps == 30
    model.learn(total_timesteps=30, reset_num_timesteps=False)  # the cut episode goes on: no row twice
    steps = []
    for path in tmp_path.glob("chunk_*.npz"):
        with np.load(path) as data:
            steps += [(int(data["episode"]), int(step)) for step in data["steps"][~data["rejected"]]]
    assert len(steps) == len(set(steps))
    model.end_episodes()  # as sb3-eil train does when the run ends: every step is written
    assert rows_in(tmp_path) == model.num_timesteps == 60


def test_another_class_reading_an_eil_run_keeps_only_the_labels_it_trains_on(tmp_path):
    eil = EIL(RIGHT_TURN, data_dir=str(tmp_path / "data"), validation_set=None, seed=0).learn(n_iterations=2)
    counts = eil.replay_buffer.label_counts()
    assert counts["good"] and counts["intervention"]
    only_expert = {"good": 0, "bad": 0, "intervention": counts["intervention"]}
    kept = r"rows hold labels HGDAgger does not train on \(it keeps INTERVENTION\).*EIL trains on all of them"
    with pytest.warns(UserWarning, match=kept):
        resumed = HGDAgger(RIGHT_TURN, data_dir=str(tmp_path / "data"), seed=0)
    assert resumed.replay_buffer.label_counts() == only_expert
    assert resumed.evaluate_loss().bounds.item() == 0.0  # no GOOD or BAD row reaches its loss
    eil.save_replay_buffer(tmp_path / "buffer")
    loaded = HGDAgger(RIGHT_TURN, seed=0)
    with pytest.warns(UserWarning, match=kept):
        loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert loaded.replay_buffer.label_counts() == only_expert
    back = EIL(RIGHT_TURN, seed=0)
    back.load_replay_buffer(tmp_path / "buffer.pkl")  # EIL trains on every label: nothing to leave out
    assert back.replay_buffer.label_counts() == counts


# -- a damaged manifest: named with the repair, rebuilt from the chunks -----------------------------


def copy_folder(source: Path, target: Path) -> None:
    for path in source.iterdir():
        if path.is_file():
            (target / path.name).write_bytes(path.read_bytes())


@pytest.mark.parametrize("damage", ["garbled", "truncated", "deleted"])
def test_a_damaged_manifest_names_the_repair_which_rebuilds_it_from_the_chunks(damage, recorded, tmp_path, capsys):
    copy_folder(recorded, tmp_path)
    manifest = tmp_path / "manifest.json"
    if damage == "garbled":
        manifest.write_bytes(np.random.default_rng(0).bytes(300))
    elif damage == "truncated":
        manifest.write_text(manifest.read_text()[:40])
    else:
        manifest.unlink()
    repair = rf"rebuild it .*sb3-eil data repair {re.escape(str(tmp_path))} --env ENV_ID"
    with pytest.raises(DataDirError, match=repair):  # what export reads
        read_manifest(tmp_path)
    if damage != "deleted":  # a model writes a missing manifest from its own spaces
        with pytest.raises(DataDirError, match=repair):
            EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)
    cli.main(["data", "repair", str(tmp_path), "--env", RIGHT_TURN])
    out = capsys.readouterr().out
    assert f"wrote {tmp_path}/manifest.json for {RIGHT_TURN}: 2 chunk(s) read" in out
    garbled = tmp_path / "manifest.json.garbled"
    assert garbled.exists() == (damage != "deleted") and (f"kept as {garbled}" in out) == garbled.exists()
    resumed = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)
    assert resumed.replay_buffer.size() == EIL(RIGHT_TURN, data_dir=str(recorded), seed=0).replay_buffer.size() > 0
    resumed.learn(n_iterations=1)


def test_the_repair_refuses_another_envs_spaces_and_a_manifest_that_reads(recorded, tmp_path, capsys):
    copy_folder(recorded, tmp_path)
    (tmp_path / "manifest.json").write_text("{")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["data", "repair", str(tmp_path), "--env", COUNTER])
    assert exit_info.value.code == 2
    assert "no chunk is of these spaces" in capsys.readouterr().err
    assert (tmp_path / "manifest.json").read_text() == "{"  # nothing written
    cli.main(["data", "repair", str(tmp_path), "--env", RIGHT_TURN])
    with pytest.raises(SystemExit):
        cli.main(["data", "repair", str(tmp_path), "--env", RIGHT_TURN])
    assert "manifest.json reads: nothing to repair" in capsys.readouterr().err


def test_train_on_a_step_budget_keeps_every_step_in_its_data_dir(tmp_path, capsys):
    flags = ["-f", str(tmp_path / "logs"), "--seed", "0", "--no-progress", "--verbose", "0", "--eval-freq", "-1"]
    flags += ["-params", "validation_set:0", "gradient_steps:5", f"data_dir:{tmp_path / 'data'}"]
    cli.main(["train", "--env", "sb3_eil/Hallway-v0", "-n", "100", *flags])
    assert "100 env steps" in capsys.readouterr().out
    assert rows_in(tmp_path / "data") == 100  # the episode the budget cut too


def test_a_learn_refused_for_rows_it_cannot_write_lets_the_folder_go(tmp_path, monkeypatch):
    import sb3_eil.common.data_dir as data_dir_module

    def full(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    model = HGDAgger(RIGHT_TURN, data_dir=str(tmp_path), validation_set=None, seed=0)
    monkeypatch.setattr(data_dir_module, "write_new_file", full)
    for _ in range(2):  # the second is refused before a step
        with pytest.raises(DataDirError, match="could not be written"):
            model.learn(n_iterations=1)
        assert not model.data_writer.data.locked  # another process may take the folder
