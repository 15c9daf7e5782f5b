"""The label protocol of the buffer: ``label_pending`` steps are never settled early, ``relabel``
sets the final expert labels of the last steps, a step still pending at the close keeps its label."""

import numpy as np
import pytest
from gymnasium import spaces
from recording import Recorder

from sb3_eil.common.episodes import Labeler
from sb3_eil.common.labeling import label_all, label_episode, settled_steps

N_ACTIONS = 8


def new_buffer(labeler: Labeler) -> Recorder:
    buffer = Recorder(spaces.Box(-10, 10, (1,)), spaces.Discrete(N_ACTIONS))
    buffer.start_episodes(1, labeler, iteration=0)
    return buffer


#: DAgger's labelling: every step settled at once, unless the wrapper holds its label
EVERY_STEP = Labeler(lambda intervened, failed: label_all(len(intervened)), len)


def step(buffer: Recorder, t: int, expert: int, intervened: bool = True, **extra) -> None:
    info = {
        "executed_action": expert if intervened else 0,
        "learner_action": 0,
        "expert_action": expert,
        "intervened": intervened,
        "expert_sample": intervened,
        "takeover": False,
        **extra,
    }
    buffer.add_step(0, np.array([t], dtype=np.float32), info, None)
    buffer.settle(0, iteration=0)


def test_pending_steps_wait_and_relabel_sets_their_expert_actions():
    buffer = new_buffer(EVERY_STEP)
    step(buffer, 0, expert=1)
    step(buffer, 1, expert=1, label_pending=True)  # e.g. a continuous takeover, projected later
    step(buffer, 2, expert=1, label_pending=True)
    step(buffer, 3, expert=2)  # settled by the labeler, but after a pending step
    assert buffer.array("observations").ravel().tolist() == [0.0]
    step(buffer, 4, expert=1, relabel=(4, np.array([5, 6, 7, 3])))  # steps 1..4, this one included
    assert buffer.array("observations").ravel().tolist() == [0, 1, 2, 3, 4]
    assert buffer.array("expert_actions").tolist() == [1, 5, 6, 7, 3]
    assert buffer.array("actions").tolist() == [1, 5, 6, 7, 3]  # the expert drove: its label is what it did


def test_relabel_changes_the_executed_action_only_where_the_expert_drove():
    buffer = new_buffer(EVERY_STEP)
    step(buffer, 0, expert=1, intervened=False, label_pending=True)
    step(buffer, 1, expert=1, label_pending=True)
    step(buffer, 2, expert=2, intervened=False, relabel=(3, np.array([3, 4, 5])))
    assert buffer.array("expert_actions").tolist() == [3, 4, 5]
    assert buffer.array("actions").tolist() == [0, 4, 0]


def test_the_settled_part_is_the_labelers_or_up_to_the_first_pending_step_whichever_is_shorter():
    # EIL's labelling with alpha_l=2: the last 2 learner steps of an open segment wait
    eil = Labeler(lambda i, failed: label_episode(i, 2, 0, failed), lambda i: settled_steps(i, 2, 0))
    buffer = new_buffer(eil)
    for t in range(4):
        step(buffer, t, expert=t, intervened=False)
    assert len(buffer.array("labels")) == 2  # the labeler's bound
    step(buffer, 4, expert=4, intervened=False, label_pending=True)
    step(buffer, 5, expert=5, intervened=False)
    step(buffer, 6, expert=6, intervened=False)
    assert len(buffer.array("labels")) == 4  # the labeler would settle 5 steps; step 4 is pending
    step(buffer, 7, expert=7, intervened=False, relabel=(4, np.array([0, 1, 2, 3])))
    assert len(buffer.array("labels")) == 6
    assert buffer.array("expert_actions").tolist() == [0, 1, 2, 3, 0, 1]


def test_a_step_pending_at_the_close_keeps_its_provisional_label():
    buffer = new_buffer(EVERY_STEP)
    step(buffer, 0, expert=1)
    step(buffer, 1, expert=4, label_pending=True)
    step(buffer, 2, expert=2, label_pending=True)
    buffer.close_episode(0, failed=False, iteration=0)
    assert buffer.array("expert_actions").tolist() == [1, 4, 2]


@pytest.mark.parametrize(
    ("relabel", "message"),
    [
        ((3, np.array([1, 1])), r"must be \(n, actions\), n steps"),
        ((5, np.array([1] * 5)), r"0 <= n <= 3"),
        ((1, np.array([1.5])), "an int array"),
        ((1, np.array([N_ACTIONS])), r"outside \[0, 8\)"),
        ((3, np.array([1, 1, 1])), "steps before 1 were written already.*mark a step label_pending"),
    ],
)
def test_a_relabel_that_does_not_fit_is_refused(relabel, message):
    buffer = new_buffer(EVERY_STEP)
    step(buffer, 0, expert=1)
    step(buffer, 1, expert=1, label_pending=True)
    with pytest.raises(ValueError, match=message):
        step(buffer, 2, expert=1, relabel=relabel)
