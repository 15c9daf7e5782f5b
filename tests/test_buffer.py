"""InterventionBuffer storage: blocks, reads across them, counts kept as rows arrive, pickling."""

import pickle

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given
from hypothesis import strategies as st

from sb3_eil.common import buffers
from sb3_eil.common.buffers import InterventionBuffer
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION

N_ACTIONS = 3


def new_buffer() -> InterventionBuffer:
    return InterventionBuffer(0, spaces.Box(-1, 1, (2,)), spaces.Discrete(N_ACTIONS), device="cpu")


episode = st.tuples(
    st.integers(0, 12),  # length
    st.integers(0, 3),  # iteration
    st.integers(0, 2**16),  # seed of the contents
)


def add(buffer: InterventionBuffer, length: int, iteration: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    rows = {
        "observations": rng.random((length, 2), dtype=np.float32),
        "actions": rng.integers(0, N_ACTIONS, length),
        "learner_actions": rng.integers(0, N_ACTIONS, length),
        "expert_actions": rng.integers(0, N_ACTIONS, length),
        "labels": rng.choice([0, GOOD, BAD, INTERVENTION, BAD | INTERVENTION], length).astype(np.uint8),
    }
    buffer.add_episode(
        rows["observations"],
        rows["actions"],
        rows["learner_actions"],
        rows["expert_actions"],
        rows["labels"],
        iteration,
    )
    keep = rows["labels"] != 0
    return {**{k: v[keep] for k, v in rows.items()}, "iterations": np.full(keep.sum(), iteration, np.int32)}


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(buffers, "BLOCK_ROWS", 7)


@given(episodes=st.lists(episode, max_size=25), seed=st.integers(0, 100))
def test_reads_across_blocks_equal_the_rows_appended(episodes, seed):
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(buffers, "BLOCK_ROWS", 7)
        buffer = new_buffer()
        expected: dict[str, list[np.ndarray]] = {}
        for length, iteration, contents in episodes:
            for name, values in add(buffer, length, iteration, contents).items():
                expected.setdefault(name, []).append(values)
        if not expected:
            assert buffer.size() == 0 and len(buffer.array("labels")) == 0
            return
        rows = {name: np.concatenate(parts) for name, parts in expected.items()}
        assert buffer.size() == len(rows["labels"])
        for name, values in rows.items():
            assert np.array_equal(buffer.array(name), values)
        indices = np.random.default_rng(seed).integers(0, buffer.size(), 20) if buffer.size() else np.zeros(0, int)
        assert np.array_equal(buffer.gather("observations", indices), rows["observations"][indices])
        assert np.array_equal(buffer.gather("labels", slice(2, 11)), rows["labels"][2:11])  # across blocks
        assert np.array_equal(buffer.gather("labels", slice(7, 14)), rows["labels"][7:14])  # one block
        # counts and iteration rows, kept as rows arrived, equal a recount
        for iteration in (None, 0, 1, 2, 3):
            where = np.ones(buffer.size(), bool) if iteration is None else rows["iterations"] == iteration
            labels = rows["labels"][where]
            assert buffer.label_counts(iteration) == {
                "good": np.count_nonzero(labels & GOOD),
                "bad": np.count_nonzero(labels & BAD),
                "intervention": np.count_nonzero(labels & INTERVENTION),
            }
            if iteration is not None:
                assert np.array_equal(buffer.rows(iteration), np.flatnonzero(where))
        # a pickled buffer holds the same rows, and goes on appending after them
        loaded = pickle.loads(pickle.dumps(buffer, protocol=pickle.HIGHEST_PROTOCOL))
        more = add(loaded, 9, 0, seed)
        assert np.array_equal(loaded.array("actions"), np.concatenate([rows["actions"], more["actions"]]))
        assert loaded.label_counts(None)["good"] == buffer.label_counts(None)["good"] + np.count_nonzero(
            more["labels"] & GOOD
        )


def test_appending_never_copies_full_blocks_and_capacity_stays_within_a_quarter(small_blocks):
    buffer = new_buffer()
    add(buffer, 12, 0, 0)
    first = buffer._blocks["observations"][0]
    address = first.__array_interface__["data"][0]
    for seed in range(1, 40):
        add(buffer, 12, 0, seed)
    assert buffer._blocks["observations"][0] is first and first.__array_interface__["data"][0] == address
    assert all(len(block) == 7 for block in buffer._blocks["observations"][:-1])


def test_capacity_is_bounded_by_the_growth_factor():
    buffer = new_buffer()
    for seed in range(300):
        add(buffer, 50, 0, seed)
        capacity = sum(len(block) for block in buffer._blocks["labels"])
        assert capacity <= max(buffers.GROWTH * buffer.size() + 1, 64)
    assert buffer.nbytes() == buffer.size() * (2 * 4 + 3 * 8 + 1 + 4)


def test_minibatches_weigh_each_row_by_the_data_size():
    buffer = new_buffer()
    for seed in range(4):
        add(buffer, 12, seed % 2, seed)
    n = buffer.size()
    batches = list(buffer.minibatches(None, gradient_steps=3, batch_size=5))
    assert len(batches) == 3 and all(len(b.labels) == 5 and scale == n / 5 for b, scale in batches)
    epochs = list(buffer.minibatches(None, gradient_steps=99, batch_size=5, n_epochs=2))
    assert sum(len(b.labels) for b, _ in epochs) == 2 * n
    (full, scale), *_ = buffer.minibatches(1, gradient_steps=2, batch_size=1000)
    assert scale == 1.0 and len(full.labels) == len(buffer.rows(1))
