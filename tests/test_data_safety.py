"""Nothing the expert gave is lost: data_dir under kills, concurrent writers, gaps, corrupt files,
another env's rows; atomic model saves."""

import os
import signal
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_eil import EIL, HGDAgger
from sb3_eil.common.data_dir import DataDir, DataDirError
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
    holder.replay_buffer.data.lock()  # as while it learns
    other = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=1)
    with pytest.raises(DataDirError, match="being written by another process"):
        other.learn(n_iterations=1)
    assert chunks(tmp_path) == []  # nothing was collected
    holder.close()
    other.learn(n_iterations=1)
    assert not other.replay_buffer.data.locked  # released when learn() returns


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
    assert [p.name for p in model.replay_buffer.data.skipped] == ["chunk_00000001.npz"]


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


def test_a_killed_writers_temporary_files_are_cleaned_and_chunks_get_the_usual_permissions(tmp_path):
    stale = tmp_path / ".sb3_eil.abc.tmp"
    stale.write_bytes(b"half a chunk")
    model = EIL(RIGHT_TURN, data_dir=str(tmp_path), seed=0)
    assert stale.exists()  # not while nobody holds the lock
    model.learn(n_iterations=1)
    assert not stale.exists()
    umask = os.umask(0)
    os.umask(umask)
    assert {(tmp_path / name).stat().st_mode & 0o777 for name in chunks(tmp_path)} == {0o666 & ~umask}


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
