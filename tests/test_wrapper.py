"""InterventionWrapper, experts and gates."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scripted import CounterEnv, MaskedCounterEnv
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_eil.experts import CallableExpert, Expert, LinearExpert, PolicyExpert, make_expert
from sb3_eil.wrappers import (
    DelayedGate,
    HumanGate,
    InterventionWrapper,
    MinTakeoverGate,
    NoisyGate,
    ThresholdGate,
)

COSTS = [0.0, 2.0, 3.0, 1.5, 0.5, 2.5, 0.0, 0.0, 3.0, 0.0]


def scripted_expert(costs=COSTS, action=1):
    """Expert with a state-based cost read from a script indexed by the observation (step)."""
    return CallableExpert(lambda obs: action, lambda obs, a: costs[int(obs[0])], n_actions=3, name="scripted")


def run(env, learner_action=0, n=None, seed=0):
    env.reset(seed=seed)
    infos = []
    for _ in range(n or env.unwrapped.length):
        *_, truncated, info = env.step(learner_action)
        infos.append(info)
        if truncated:
            break
    return infos


def test_threshold_gate_hysteresis_step_by_step():
    gate = ThresholdGate(threshold=2.0, release=1.0)
    # cost:      0.0    2.0    3.0   1.5   0.5    2.5   0.0    0.0    3.0   0.0
    expected = [False, False, True, True, False, True, False, False, True, False]
    state, got = False, []
    for c in COSTS:
        state = gate(state, c)
        got.append(state)
    assert got == expected


def test_threshold_gate_through_wrapper_counts_and_labels():
    env = InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, release=1.0), mode="gated")
    infos = run(env)
    assert [i["intervened"] for i in infos] == [False, False, True, True, False, True, False, False, True, False]
    assert env.unwrapped.executed == [0, 0, 1, 1, 0, 1, 0, 0, 1, 0]
    assert [i["takeover"] for i in infos].count(True) == 3
    assert env.counters() == {"total_steps": 10, "expert_samples": 4, "takeovers": 3, "would_takeovers": 0}
    assert infos[2]["expert_cost"] == 3.0
    assert infos[2]["executed_action"] == 1 and infos[2]["learner_action"] == 0 and infos[2]["expert_action"] == 1


def test_release_defaults_to_threshold_and_must_not_exceed_it():
    gate = ThresholdGate(2.0)
    assert gate(True, 2.0) is False and gate(True, 2.1) is True
    with pytest.raises(ValueError, match="release=3.0 is above threshold=2.0"):
        ThresholdGate(2.0, release=3.0)


def test_delayed_gate_takes_over_k_steps_after_crossing():
    gate = DelayedGate(ThresholdGate(1.0), delay=2)
    costs = [0, 5, 5, 5, 0, 0]
    state, got = False, []
    for c in costs:
        state = gate(state, c)
        got.append(state)
    # crosses at step 1, takes over at step 3, hands back at step 4 (cost 0)
    assert got == [False, False, False, True, False, False]


def test_min_takeover_gate_holds_control():
    gate = MinTakeoverGate(ThresholdGate(1.0), min_steps=3)
    costs = [5, 0, 0, 0, 0]
    state, got = False, []
    for c in costs:
        state = gate(state, c)
        got.append(state)
    assert got == [True, True, True, False, False]


def test_noisy_gate_is_seeded_and_misses_or_fires():
    always_miss = NoisyGate(ThresholdGate(1.0), p_miss=1.0)
    assert always_miss(False, 5.0) is False
    always_fire = NoisyGate(ThresholdGate(1.0), p_false=1.0)
    assert always_fire(False, 0.0) is True

    def decisions(seed):
        gate = NoisyGate(ThresholdGate(1.0), p_miss=0.3, p_false=0.3, threshold_jitter=0.5)
        gate.reset(seed)
        return [gate(False, c) for c in np.linspace(0, 2, 50)], gate.offset

    assert decisions(3) == decisions(3)
    assert decisions(3) != decisions(4)


def test_noisy_gate_jitter_shifts_threshold():
    gate = NoisyGate(ThresholdGate(1.0), threshold_jitter=1.0)
    gate.reset(seed=0)
    offset = gate.offset
    assert offset != 0.0
    assert gate(False, 1.0 + offset - 1e-6) is False
    assert gate(False, 1.0 + offset + 1e-6) is True


def test_human_gate_reads_the_key():
    pressed = [False, True, True, False]
    env = InterventionWrapper(
        CounterEnv(4), CallableExpert(lambda o: 2), HumanGate(iter(pressed).__next__), mode="gated"
    )
    infos = run(env)
    assert [i["intervened"] for i in infos] == pressed
    assert [i["expert_cost"] for i in infos] == [None] * 4


@pytest.mark.parametrize(
    ("mode", "executed", "intervened", "expert_samples"),
    [
        ("expert", [1] * 10, [True] * 10, 10),
        ("label", [0] * 10, [False] * 10, 10),
        ("monitor", [0] * 10, [False] * 10, 0),
    ],
)
def test_modes_execute_and_label(mode, executed, intervened, expert_samples):
    env = InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, 1.0), mode=mode)
    infos = run(env)
    assert env.unwrapped.executed == executed
    assert [i["intervened"] for i in infos] == intervened
    assert [i["expert_sample"] for i in infos] == [mode != "monitor"] * 10
    assert env.expert_samples == expert_samples
    assert all(i["expert_action"] == 1 and i["learner_action"] == 0 for i in infos)


def test_monitor_counts_would_be_takeovers():
    env = InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, 1.0), mode="monitor")
    infos = run(env)
    assert [i["would_intervene"] for i in infos] == [False, False, True, True, False, True, False, False, True, False]
    assert env.would_takeovers == 3 and env.takeovers == 0


def test_label_mode_beta_executes_expert_with_probability():
    env = InterventionWrapper(CounterEnv(200), scripted_expert([0.0] * 201), mode="label", beta=0.25)
    infos = run(env, seed=1)
    share = np.mean([i["intervened"] for i in infos])
    assert 0.15 < share < 0.35
    assert infos == run(env, seed=1)  # seeded
    env.set_beta(1.0)
    assert all(i["intervened"] for i in run(env))
    env.set_beta(0.0)
    assert not any(i["intervened"] for i in run(env))


def test_mode_switch_and_action_mask():
    env = InterventionWrapper(MaskedCounterEnv(4), scripted_expert(), ThresholdGate(2.0))
    env.set_mode("expert")
    infos = run(env)
    assert [i["action_mask"].tolist() for i in infos] == [[True, True, t % 2 == 0] for t in range(4)]
    assert "action_mask" not in run(InterventionWrapper(CounterEnv(2), scripted_expert(), ThresholdGate(2.0)))[0]


def test_expert_obs_gives_the_expert_its_own_view():
    seen = []
    expert = CallableExpert(lambda obs: seen.append(obs) or 0)
    env = InterventionWrapper(CounterEnv(3), expert, mode="expert", expert_obs=lambda e: ("view", e.unwrapped.t))
    run(env)
    assert seen == [("view", 0), ("view", 1), ("view", 2)]


def test_check_env_passes():
    check_env(InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, 1.0)), skip_render_check=True)
    noisy = NoisyGate(ThresholdGate(2.0), p_miss=0.2, p_false=0.2, threshold_jitter=0.3)
    check_env(InterventionWrapper(CounterEnv(), scripted_expert(), noisy), skip_render_check=True)
    check_env(InterventionWrapper(CounterEnv(), scripted_expert(), mode="label", beta=0.5), skip_render_check=True)


def make_wrapped():
    return InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, 1.0))


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_vec_env_with_two_envs(vec_cls):
    venv = make_vec_env(make_wrapped, n_envs=2, vec_env_cls=vec_cls)
    try:
        venv.seed(0)
        venv.reset()
        venv.env_method("set_mode", "gated")
        intervened = []
        for _ in range(10):
            _, _, _, infos = venv.step(np.zeros(2, dtype=np.int64))
            intervened.append([i["intervened"] for i in infos])
        assert [row[0] for row in intervened] == [False, False, True, True, False, True, False, False, True, False]
        assert [row[1] for row in intervened] == [row[0] for row in intervened]
        venv.env_method("set_mode", "expert", indices=[1])
        assert venv.get_attr("mode") == ["gated", "expert"]
        assert venv.env_method("counters")[0]["takeovers"] == 3
    finally:
        venv.close()


# -- experts -------------------------------------------------------------------------------------


def test_linear_expert_cost_and_argmin():
    expert = LinearExpert([1.0, -2.0], default_threshold=0.5)
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [3.0, 1.0]])
    assert expert.costs(feats).tolist() == [1.0, -2.0, 1.0]
    assert expert.act(feats) == 1 and expert.cost(feats, 2) == 1.0
    with pytest.raises(ValueError, match=r"needs observations of shape \(n_actions, 2\)"):
        expert.act(np.zeros((3, 4)))


def test_expert_without_cost():
    expert = CallableExpert(lambda o: 0)
    assert not expert.has_cost
    with pytest.raises(NotImplementedError, match="has no cost"):
        expert.cost(None, 0)
    assert Expert().default_threshold is None


def test_policy_expert_is_deterministic():
    class Model:
        def predict(self, obs, deterministic=False):
            assert deterministic
            return np.array(2), None

    expert = PolicyExpert(Model())
    assert expert.act(None) == 2 and not expert.has_cost


def test_dqn_expert_costs(tmp_path):
    from stable_baselines3 import DQN

    from sb3_eil.experts import DQNExpert

    model = DQN("MlpPolicy", "CartPole-v1", buffer_size=10, learning_starts=0, seed=0, policy_kwargs={"net_arch": [8]})
    model.save(tmp_path / "dqn")
    expert = DQNExpert.load(tmp_path / "dqn", default_threshold=0.0)
    assert expert.model.replay_buffer is None or expert.model.replay_buffer.buffer_size == 1
    obs = np.array([0.01, -0.02, 0.03, 0.04], dtype=np.float32)
    q = expert.q_values(obs)
    assert expert.act(obs) == int(np.argmax(q))
    assert expert.cost(obs, 0) == pytest.approx(-q[0])
    gap = DQNExpert(model, cost="advantage")
    assert gap.cost(obs, gap.act(obs)) == 0.0
    assert gap.cost(obs, 1 - gap.act(obs)) == pytest.approx(abs(q[0] - q[1]))
    with pytest.raises(ValueError, match="cost='q' is unknown"):
        DQNExpert(model, cost="q")


# -- bad input -------------------------------------------------------------------------------------


def test_expert_action_outside_space_is_named():
    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 7, name="seven"), mode="expert")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expert CallableExpert\(seven\) returned action 7.*Discrete\(3\)"):
        env.step(0)


def test_cost_gate_with_costless_expert_is_refused_at_construction():
    with pytest.raises(ValueError, match="needs the expert's cost.*has none"):
        InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0), ThresholdGate(1.0))


def test_gated_mode_without_any_gate_is_refused():
    with pytest.raises(ValueError, match=r"mode='gated' needs a gate.*HumanGate"):
        InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0), mode="gated")
    # fine in expert mode, refused when switched to gated mode
    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0), mode="expert")
    with pytest.raises(ValueError, match=r"mode='gated' needs a gate"):
        env.set_mode("gated")


def test_monitor_mode_is_the_default_and_needs_no_gate():
    # a cost-less expert (BC, DAgger) wraps in monitor mode: the learner acts, nothing is counted
    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 1))
    assert env.mode == "monitor" and env.gate is None
    infos = run(env)
    assert env.unwrapped.executed == [0] * 10
    assert not any(i["intervened"] or i["would_intervene"] for i in infos)
    assert env.counters() == {"total_steps": 10, "expert_samples": 0, "takeovers": 0, "would_takeovers": 0}
    # with a gate, monitor mode counts the takeovers it would make but never makes one
    gated = InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0, release=1.0))
    infos = run(gated)
    assert gated.unwrapped.executed == [0] * 10 and not any(i["intervened"] for i in infos)
    assert gated.would_takeovers > 0


def test_default_gate_from_expert_threshold():
    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0, lambda o, a: 0.0, default_threshold=1.5))
    assert isinstance(env.gate, ThresholdGate) and env.gate.threshold == 1.5


def test_unknown_mode_and_bad_beta():
    with pytest.raises(ValueError, match="mode='dagger' is unknown: use one of 'gated', 'label'"):
        InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(1.0), mode="dagger")
    with pytest.raises(ValueError, match=r"beta=1.5 is outside \[0, 1\]"):
        InterventionWrapper(CounterEnv(), scripted_expert(), mode="label", beta=1.5)
    env = InterventionWrapper(CounterEnv(), scripted_expert(), mode="label")
    with pytest.raises(ValueError, match=r"beta=-0.1 is outside \[0, 1\]"):
        env.set_beta(-0.1)


def test_not_an_expert_is_refused():
    with pytest.raises(TypeError, match="wrap functions with CallableExpert"):
        InterventionWrapper(CounterEnv(), lambda o: 0)


def test_step_before_reset():
    env = InterventionWrapper(CounterEnv(), scripted_expert(), mode="expert")
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(0)


def test_make_expert_unknown_env_lists_known():
    with pytest.raises(KeyError, match="no default expert for 'CartPole-v1'; known:"):
        make_expert("CartPole-v1")


def test_wrapper_on_gym_make_env():
    env = InterventionWrapper(
        gym.make("CartPole-v1"), CallableExpert(lambda o: int(o[2] + 0.5 * o[3] > 0)), mode="expert"
    )
    env.reset(seed=0)
    steps = 0
    while True:
        *_, terminated, truncated, _ = env.step(0)
        steps += 1
        if terminated or truncated:
            break
    assert steps == 500  # the hand-coded expert balances the pole for the whole episode
