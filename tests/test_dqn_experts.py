"""The shipped DQN experts: they load, are deterministic, beat a random policy; train-expert writes one."""

import json
import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" would render black frames

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DQN

import sb3_eil  # noqa: F401  (registers the envs and experts)
from sb3_eil import EIL
from sb3_eil.cli.train_expert import load_hyperparams
from sb3_eil.cli.train_expert import main as train_expert
from sb3_eil.common.evaluation import collect_validation_set, run_episodes
from sb3_eil.config import ConfigError
from sb3_eil.envs.highway import kinematics_observation
from sb3_eil.experts import DQNExpert, known_experts, make_expert, register_expert, registry
from sb3_eil.experts.shipped import SHIPPED, ZOO_DIR, shipped_metadata, shipped_path
from sb3_eil.experts.training import random_policy
from sb3_eil.wrappers import InterventionWrapper

METADATA_KEYS = {
    "env_id",
    "env_config",
    "algorithm",
    "hyperparameters",
    "timesteps",
    "seed",
    "training_wall_time_s",
    "eval",
    "default_threshold",
    "versions",
    "command",
}


@pytest.mark.parametrize("env_id", sorted(SHIPPED))
def test_make_expert_returns_the_shipped_dqn_with_its_threshold(env_id):
    assert env_id in known_experts()
    expert = make_expert(env_id)
    metadata = shipped_metadata(env_id)
    assert isinstance(expert, DQNExpert) and expert.cost_kind == "value"
    assert expert.default_threshold == metadata["default_threshold"]["value"]
    assert set(metadata) >= METADATA_KEYS
    evaluation = metadata["eval"]
    assert evaluation["episodes"] == len(evaluation["expert"]["returns"]) == 20
    assert evaluation["expert"]["mean"] > evaluation["random"]["mean"] + evaluation["random"]["std"]


def test_shipped_files_are_small():
    files = list(ZOO_DIR.iterdir())
    assert {path.stem for path in files} == set(SHIPPED.values())
    assert sum(path.stat().st_size for path in files) < 1_000_000


@pytest.mark.parametrize("env_id", ["sb3_eil/CarRacingSteer-v0", "sb3_eil/HighwayKinematics-v0"])
def test_shipped_experts_are_deterministic(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    first, second = make_expert(env_id), make_expert(env_id)
    np.testing.assert_array_equal(first.costs(obs), second.costs(obs))
    assert first.act(obs) == first.act(obs) == second.act(obs) == int(np.argmin(first.costs(obs)))
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("env_id", "seeds", "max_steps"),
    [("sb3_eil/CarRacingSteer-v0", [0, 1], 200), ("sb3_eil/HighwayKinematics-v0", [0, 1, 2], 30)],
)
def test_shipped_expert_beats_a_random_policy(env_id, seeds, max_steps):
    env = gym.make(env_id, max_episode_steps=max_steps)
    expert = make_expert(env_id)
    # as train-expert evaluated it: its own argmax (masks ignored; the env runs an unavailable
    # meta-action as IDLE)
    expert_returns = [e.total_reward for e in run_episodes(env, lambda obs, mask: expert.act(obs), seeds)]
    random_returns = [
        run_episodes(env, random_policy(env.action_space, seed), [seed])[0].total_reward for seed in seeds
    ]
    env.close()
    assert np.mean(expert_returns) > np.mean(random_returns)


def test_pixel_preset_gets_the_kinematics_expert():
    from sb3_eil.envs.highway import kinematics_observation

    assert shipped_path("sb3_eil/HighwayPixels-v0") == shipped_path("sb3_eil/HighwayKinematics-v0")
    env = InterventionWrapper(
        gym.make("sb3_eil/HighwayPixels-v0", config={"observation": {"stack_size": 1}}),
        make_expert("sb3_eil/HighwayPixels-v0"),
        mode="monitor",
        expert_obs=kinematics_observation,
    )
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    assert np.isfinite(info["expert_cost"]) and 0 <= info["expert_action"] < 5
    env.close()


def test_make_expert_names_the_known_experts_for_an_unknown_env():
    with pytest.raises(KeyError, match="no default expert for 'CartPole-v1'") as error:
        make_expert("CartPole-v1")
    for env_id in SHIPPED:
        assert env_id in str(error.value)


def test_dqn_expert_loads_any_sb3_dqn(tmp_path):
    model = DQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [4]}, buffer_size=100, seed=0)
    model.save(tmp_path / "dqn")
    expert = DQNExpert.load(tmp_path / "dqn.zip", default_threshold=1.5)
    obs = np.array([0.01, -0.2, 0.03, 0.1], dtype=np.float32)
    q, _ = model.policy.obs_to_tensor(obs)
    np.testing.assert_allclose(expert.costs(obs), -model.q_net(q)[0].detach().numpy(), rtol=1e-6)
    assert expert.act(obs) == int(model.predict(obs, deterministic=True)[0]) and expert.default_threshold == 1.5


def evaluated_conf(tmp_path):
    """A conf whose policy_kwargs string, evaluated by rl_zoo3, writes a marker file."""
    marker = tmp_path / "marker"
    conf = tmp_path / "experts.yml"
    write = f"__import__('pathlib').Path({str(marker)!r}).write_text('ran')"
    conf.write_text(
        "CartPole-v1:\n  n_timesteps: 200\n  policy: MlpPolicy\n  learning_starts: 50\n"
        f'  policy_kwargs: "{write} and dict(net_arch=[8], activation_fn=nn.Tanh)"\n'
    )
    return conf, marker


def test_train_expert_refuses_a_conf_it_does_not_ship_unless_trusted(tmp_path, capsys):
    conf, marker = evaluated_conf(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        train_expert(["--env", "CartPole-v1", "--conf", str(conf), "--output-dir", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and not marker.exists() and not (tmp_path / "out").exists()
    err = capsys.readouterr().err
    assert "rl_zoo3 evaluates the strings of a hyperparameter file" in err and "--trust-config" in err


def test_train_expert_reads_its_conf_with_the_safe_reader(tmp_path):
    conf = tmp_path / "bomb.yml"
    levels = "".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]\n" for i in range(1, 6))
    conf.write_text("l0: &l0 [a]\n" + levels + "CartPole-v1:\n  n_timesteps: 100\n  policy_kwargs: {net_arch: *l5}\n")
    with pytest.raises(ConfigError, match="alias"):
        load_hyperparams(conf, "CartPole-v1")
    conf.write_text("CartPole-v1:\n  n_timesteps: !!python/object/apply:os.system [true]\n")
    with pytest.raises(ConfigError, match="Python tags are refused"):
        load_hyperparams(conf, "CartPole-v1")


def test_train_expert_writes_a_loadable_expert_and_its_metadata(tmp_path):
    conf, marker = evaluated_conf(tmp_path)
    out = tmp_path / "out"
    train_expert(
        [
            "--env",
            "CartPole-v1",
            "--conf",
            str(conf),
            "--trust-config",
            "--output-dir",
            str(out),
            "--eval-episodes",
            "2",
        ]
    )
    assert marker.read_text() == "ran"  # --trust-config: rl_zoo3 evaluated the file's string
    metadata = json.loads((out / "CartPole-v1.json").read_text())
    assert set(metadata) >= METADATA_KEYS and metadata["timesteps"] == 200
    assert metadata["eval"]["expert"]["seeds"] == metadata["eval"]["random"]["seeds"] == [1000, 1001]
    assert metadata["command"].startswith("sb3-eil train-expert --env CartPole-v1")
    expert = DQNExpert.load(out / "CartPole-v1.zip")
    assert expert.model.policy.q_net.q_net[1].__class__.__name__ == "Tanh"
    threshold = metadata["default_threshold"]
    assert threshold["quantile"] == 0.95 and threshold["fires_on_expert_action"] <= 0.5


def test_train_expert_refuses_an_env_without_hyperparameters(capsys):
    with pytest.raises(SystemExit):
        train_expert(["--env", "CartPole-v1"])
    err = capsys.readouterr().err
    assert "has no hyperparameters for 'CartPole-v1'" in err and "sb3_eil/CarRacingSteer-v0" in err


def test_env_id_of_the_pixel_preset_gives_its_expert_the_kinematics_view():
    from sb3_eil import EIL

    model = EIL("sb3_eil/HighwayPixels-v0", validation_set=None, seed=0)
    view = model.get_env().get_attr("expert_obs")[0]
    assert view is not None and view(model.get_env().envs[0]).shape == (5, 5)


def test_shipped_highway_expert_acts_among_the_available_meta_actions():
    env = InterventionWrapper(
        gym.make("sb3_eil/HighwayKinematics-v0"), make_expert("sb3_eil/HighwayKinematics-v0"), mode="expert"
    )
    obs, _ = env.reset(seed=0)
    unmasked, infos = [], []
    for _ in range(3):
        unmasked.append(int(np.argmax(env.expert.q_values(obs))))
        obs, _, _, _, info = env.step(1)
        infos.append(info)
    masks = [info["action_mask"] for info in infos]
    # in this episode the DQN's own argmax is an unavailable meta-action at steps 1 and 2 ...
    assert [bool(mask[a]) for a, mask in zip(unmasked, masks, strict=True)] == [True, False, False]
    # ... and the expert acts among the available ones
    assert all(info["intervened"] and mask[info["executed_action"]] for info, mask in zip(infos, masks, strict=True))


def test_validation_set_holds_available_expert_actions_on_highway():
    expert = make_expert("sb3_eil/HighwayKinematics-v0")
    validation = collect_validation_set(gym.make("sb3_eil/HighwayKinematics-v0"), expert, n_episodes=1, seed=0)
    rows = np.arange(len(validation.expert_actions))
    assert validation.action_masks[rows, validation.expert_actions].all()
    assert not validation.action_masks[rows, validation.costs.argmin(axis=1)].all()  # unmasked, some were not


def test_highway_fast_gets_the_kinematics_expert_and_eil_learns_on_it():
    expert = make_expert("highway-fast-v0")
    threshold = shipped_metadata("sb3_eil/HighwayKinematics-v0")["default_threshold"]["value"]
    assert isinstance(expert, DQNExpert) and expert.default_threshold == threshold

    model = EIL("highway-fast-v0", seed=0, n_demo_episodes=0, validation_set=None, gradient_steps=1)
    venv = model.get_env()
    assert venv.get_attr("spec")[0].id == "highway-fast-v0"
    obs = venv.reset()
    # the expert's view is the preset's Kinematics observation, here the learner's too
    np.testing.assert_allclose(venv.get_attr("expert_obs")[0](venv.envs[0]), obs[0])
    np.testing.assert_allclose(kinematics_observation(venv.envs[0]), obs[0])
    model.learn(total_timesteps=3)
    assert model.num_timesteps == 3


def test_make_env_imports_the_package_that_registers_an_id(tmp_path, monkeypatch):
    (tmp_path / "eil_test_envs.py").write_text(
        "import gymnasium as gym\n"
        'gym.register("EilTestCartPole-v0", entry_point="gymnasium.envs.classic_control:CartPoleEnv")\n'
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "_EXPERTS", dict(registry._EXPERTS))
    register_expert("EilTestCartPole-v0", lambda: None, gym_package="eil_test_envs")
    assert "EilTestCartPole-v0" not in gym.registry
    env = registry.make_env("EilTestCartPole-v0")
    assert env.spec.id == "EilTestCartPole-v0" and env.action_space == gym.spaces.Discrete(2)


def test_train_expert_refuses_the_package_expert_folder_without_force(monkeypatch, capsys):
    def trains(*args):
        raise AssertionError("it went on to train into the package's expert folder")

    monkeypatch.setattr("sb3_eil.cli.train_expert.train_with_zoo", trains)
    before = {path.name: path.read_bytes() for path in ZOO_DIR.iterdir()}
    monkeypatch.chdir(ZOO_DIR.parents[2])  # the folder above the package: docs/experts.md's relative path
    for output in (str(ZOO_DIR), "sb3_eil/experts/zoo"):
        with pytest.raises(SystemExit) as exit_info:
            train_expert(["--env", "sb3_eil/CarRacingSteer-v0", "--output-dir", output])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert f"--output-dir {output} is the package's own expert folder" in err and "--force" in err
    assert {path.name: path.read_bytes() for path in ZOO_DIR.iterdir()} == before
