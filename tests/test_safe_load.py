"""Loading runs no code from a file: zips, buffers and policies unpickle through an allow-list.

A crafted file's payload writes a marker file: refused without ``trust`` (the marker is never
written), loaded with it; what SB3 and sb3_eil save loads with no flag, and so do the shipped experts.
"""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN

from sb3_eil import BC, EIL, cli
from sb3_eil.common.policies import LinearPolicy, MlpPolicy
from sb3_eil.experts import DQNExpert
from sb3_eil.experts.dqn import load_dqn
from sb3_eil.experts.shipped import SHA256, SHIPPED, ZOO_DIR, is_shipped, shipped_path
from sb3_eil.safe_load import UnsafePickleError, is_allowed, loads, sha256, trusting
from sb3_eil.wrappers import intervention_wrapper

COUNTER_EXAMPLE = "sb3_eil/CounterExample-v0"


class Payload:
    """Unpickling it writes ``marker``: what a crafted file does with a shell command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('ran')",))


def with_payload(zip_path: Path, marker: Path, out: Path) -> Path:
    """A copy of an SB3 zip with one more pickled attribute: the payload."""
    with zipfile.ZipFile(zip_path) as source, zipfile.ZipFile(out, "w") as target:
        for item in source.infolist():
            content = source.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                data["payload"] = {":serialized:": base64.b64encode(pickle.dumps(Payload(marker))).decode()}
                content = json.dumps(data).encode()
            target.writestr(item, content)
    return out


@pytest.fixture(scope="module")
def saved_bc(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bc")
    model = BC(COUNTER_EXAMPLE, seed=0)
    model.learn(n_iterations=1)
    model.save(folder / "bc.zip")
    model.save_replay_buffer(folder / "buffer.pkl")
    return folder


@pytest.fixture(scope="module")
def saved_dqn(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dqn")
    DQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [4]}, buffer_size=100, seed=0).save(folder / "dqn")
    return folder / "dqn.zip"


def test_a_crafted_model_zip_is_refused_and_its_payload_never_runs(saved_bc, tmp_path):
    marker = tmp_path / "marker"
    crafted = with_payload(saved_bc / "bc.zip", marker, tmp_path / "crafted.zip")
    with pytest.raises(UnsafePickleError) as error:
        BC.load(crafted)
    assert not marker.exists()
    message = str(error.value)
    assert str(crafted) in message and "builtins.exec" in message
    assert "can run code" in message and "trust=True" in message and "--trust" in message


def test_a_crafted_model_zip_loads_with_trust(saved_bc, tmp_path):
    marker = tmp_path / "marker"
    crafted = with_payload(saved_bc / "bc.zip", marker, tmp_path / "crafted.zip")
    BC.load(crafted, trust=True)
    assert marker.read_text() == "ran"


def test_a_crafted_dqn_expert_is_refused_unless_trusted(saved_dqn, tmp_path):
    marker = tmp_path / "marker"
    crafted = with_payload(saved_dqn, marker, tmp_path / "crafted.zip")
    for load in (DQNExpert.load, load_dqn):
        with pytest.raises(UnsafePickleError):
            load(crafted)
    assert not marker.exists()
    DQNExpert.load(crafted, trust=True)
    assert marker.exists()


def test_trusting_trusts_every_load_in_its_context(saved_dqn, tmp_path):
    marker = tmp_path / "marker"
    crafted = with_payload(saved_dqn, marker, tmp_path / "crafted.zip")
    with trusting():
        DQNExpert.load(crafted)
    assert marker.exists()


def test_a_crafted_replay_buffer_is_refused_unless_trusted(saved_bc, tmp_path):
    marker = tmp_path / "marker"
    crafted = tmp_path / "buffer.pkl"
    crafted.write_bytes(pickle.dumps(Payload(marker)))
    model = BC.load(saved_bc / "bc.zip", env=COUNTER_EXAMPLE)
    with pytest.raises(UnsafePickleError):
        model.load_replay_buffer(crafted)
    assert not marker.exists()
    with pytest.raises(AssertionError):  # SB3: the payload ran, and returned no buffer
        model.load_replay_buffer(crafted, trust=True)
    assert marker.exists()


def test_a_crafted_policy_file_is_refused_unless_trusted(tmp_path):
    marker = tmp_path / "marker"
    policy = LinearPolicy(spaces.Box(-1, 1, (3,)), spaces.Discrete(2), lambda _: 1e-3)
    data = {**policy._get_constructor_parameters(), "lr_schedule": Payload(marker)}
    th.save({"state_dict": policy.state_dict(), "data": data}, tmp_path / "policy.pth")
    with pytest.raises(UnsafePickleError):
        LinearPolicy.load(tmp_path / "policy.pth")
    assert not marker.exists()
    with pytest.raises(TypeError):  # the payload ran, and left no schedule
        LinearPolicy.load(tmp_path / "policy.pth", trust=True)
    assert marker.exists()


def test_what_sb3_and_sb3_eil_save_loads_with_no_flag(saved_bc, saved_dqn, tmp_path):
    model = BC.load(saved_bc / "bc.zip", env=COUNTER_EXAMPLE)
    model.load_replay_buffer(saved_bc / "buffer.pkl")
    assert model.replay_buffer.size() > 0
    model.policy.save(tmp_path / "policy.pth")
    assert isinstance(type(model.policy).load(tmp_path / "policy.pth"), type(model.policy))
    assert DQNExpert.load(saved_dqn).n_actions == 2
    eil = EIL("MlpPolicy", "sb3_eil/Hallway-v0", policy_kwargs={"net_arch": [8], "activation_fn": th.nn.Tanh})
    eil.save(tmp_path / "eil.zip")
    assert EIL.load(tmp_path / "eil.zip").policy.activation_fn is th.nn.Tanh


def test_the_shipped_experts_are_pinned_and_load_with_no_flag():
    for name, digest in SHA256.items():
        assert sha256(ZOO_DIR / name) == digest, f"{name} changed: put its new SHA-256 in sb3_eil.experts.shipped"
    assert {f"{stem}.{suffix}" for stem in SHIPPED.values() for suffix in ("zip", "json")} == set(SHA256)
    for env_id in SHIPPED:
        assert is_shipped(shipped_path(env_id))
        assert load_dqn(shipped_path(env_id)).policy is not None


def test_a_copy_of_a_shipped_expert_with_other_bytes_is_not_pinned(tmp_path):
    copy = tmp_path / "expert.zip"
    shutil.copy(shipped_path("sb3_eil/CarRacingSteer-v0"), copy)
    assert is_shipped(copy)
    with copy.open("ab") as file:
        file.write(b"\0")
    assert not is_shipped(copy)


def test_a_pickle_naming_a_module_of_the_working_folder_imports_nothing(tmp_path, monkeypatch):
    marker = tmp_path / "marker"
    (tmp_path / "localmod.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\nvalue = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(UnsafePickleError, match="localmod.value"):
        loads(b"clocalmod\nvalue\n.")
    assert not marker.exists()


def test_getattr_reaches_only_allowed_attributes():
    # protocol 2 pickles a class's method as getattr(cls, name): only an allowed one is handed out
    assert loads(pickle.dumps(MlpPolicy._dummy_schedule, protocol=2)) is MlpPolicy._dummy_schedule
    with pytest.raises(UnsafePickleError, match="getattr"):
        loads(b"c__builtin__\ngetattr\n(csb3_eil.common.policies\nMlpPolicy\nV__init__\ntR.")


@pytest.mark.parametrize(
    ("module", "name"),
    [("os", "system"), ("subprocess", "Popen"), ("builtins", "eval"), ("sb3_eil.cli.train_expert", "os.system")],
)
def test_functions_that_run_code_are_refused(module, name):
    with pytest.raises(UnsafePickleError):
        loads(f"c{module}\n{name}\n.".encode())


def test_a_class_reached_through_an_allowed_module_is_checked_where_it_is_defined():
    import sb3_eil.cli.train_expert as train_expert

    assert not is_allowed("sb3_eil.cli.train_expert", "mock.MagicMock", train_expert.mock.MagicMock)
    assert is_allowed("torch.nn.modules.activation", "Tanh", th.nn.Tanh)
    assert is_allowed("gymnasium.spaces.box", "Box", spaces.Box)


def test_outside_sb3_eil_loads_sb3_loads_as_its_own(tmp_path):
    # a lambda schedule is pickled by value (cloudpickle's code objects): SB3 loads it, we refuse it
    DQN("MlpPolicy", "CartPole-v1", learning_rate=lambda _: 1e-3, buffer_size=100).save(tmp_path / "dqn")
    DQNExpert.load(saved := tmp_path / "dqn.zip", trust=True)  # the stand-ins are in place from here
    assert DQN.load(saved).learning_rate(1.0) == 1e-3
    with pytest.raises(UnsafePickleError, match="cloudpickle"):
        DQNExpert.load(saved)


# -- the command line: --trust ------------------------------------------------------------------------
def test_enjoy_refuses_a_crafted_model_unless_trust(saved_bc, tmp_path, capsys):
    marker = tmp_path / "marker"
    crafted = with_payload(saved_bc / "bc.zip", marker, tmp_path / "crafted.zip")
    argv = ["enjoy", "--algo", "bc", "--env", COUNTER_EXAMPLE, "--model", str(crafted), "--n-episodes", "1"]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2 and not marker.exists()
    (line,) = capsys.readouterr().err.splitlines()
    assert f"cannot load {crafted} with BC.load" in line and "--trust" in line
    cli.main([*argv, "--trust"])
    assert marker.exists() and "BC alone on" in capsys.readouterr().out


def test_train_refuses_a_crafted_expert_zip_named_by_its_config_unless_trust(tmp_path, capsys):
    env = gym.make("sb3_eil/Hallway-v0")
    DQN("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, buffer_size=100).save(tmp_path / "dqn")
    marker = tmp_path / "marker"
    crafted = with_payload(tmp_path / "dqn.zip", marker, tmp_path / "crafted.zip")
    conf = tmp_path / "conf.yml"
    conf.write_text(
        "sb3_eil/Hallway-v0:\n  n_timesteps: 20\n  env_wrapper:\n    - sb3_eil.wrappers.intervention_wrapper:\n"
        f"        expert: {crafted}\n        threshold: 0.0\n"
    )
    logs = tmp_path / "logs"
    argv = ["train", "--env", "sb3_eil/Hallway-v0", "-conf", str(conf), "-f", str(logs), "--eval-freq", "-1"]
    argv += ["--no-progress", "--verbose", "0"]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2 and not marker.exists() and not logs.exists()
    (line,) = capsys.readouterr().err.splitlines()
    assert "cannot build the env" in line and "builtins.exec" in line and "--trust" in line
    cli.main([*argv, "--trust"])
    assert marker.exists() and (logs / "eil" / "sb3_eil-Hallway-v0_1" / "sb3_eil-Hallway-v0.zip").is_file()


def test_a_config_cannot_vouch_for_the_zip_it_names(saved_dqn):
    with pytest.raises(ValueError, match="cannot set trust"):
        intervention_wrapper(gym.make("CartPole-v1"), expert=str(saved_dqn), expert_kwargs={"trust": True})
