"""Config safety: names resolve only to their key's kind, aliases cannot explode, errors say where."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_eil import EIL, cli
from sb3_eil.config import CONFIG_DIR, ConfigError, names, parse_overrides, prepare, read_entry
from sb3_eil.envs.highway import kinematics_observation
from sb3_eil.wrappers import DelayedGate, ThresholdGate, intervention_wrapper

HALLWAY = "sb3_eil/Hallway-v0"
WRAPPER = "sb3_eil.wrappers.intervention_wrapper"


def train_refused(tmp_path, capsys, text: str | None = None, params: tuple[str, ...] = ()) -> str:
    """``sb3-eil train`` on ``text`` (a config file) or the shipped one with ``-params``: its one-line
    error; it must exit with status 2 and create no log folder."""
    logs = tmp_path / "logs"
    argv = ["train", "--env", HALLWAY, "-f", str(logs), "--no-progress", "--verbose", "0"]
    if text is not None:
        (tmp_path / "bad.yml").write_text(text)
        argv += ["-conf", str(tmp_path / "bad.yml")]
    if params:
        argv += ["-params", *params]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    assert not logs.exists()  # refused before any run folder
    (line,) = capsys.readouterr().err.splitlines()
    return line.replace(str(tmp_path / "bad.yml"), "bad.yml").replace(str(tmp_path), "TMP")


# -- 1. names resolve only to the kind their key expects ----------------------------------------------
ATTACKS = {
    "callback os:system with kwargs": (
        "sb3_eil/Hallway-v0:\n  callback:\n    - os:system:\n        command: touch {marker}\n",
        "bad.yml:3:7: callback 'os:system' is the function posix.system, not an SB3 callback: callback takes a "
        "subclass of stable_baselines3.common.callbacks.BaseCallback",
    ),
    "expert os:system": (
        f"sb3_eil/Hallway-v0:\n  env_wrapper:\n    - {WRAPPER}:\n        expert: os:system\n"
        "        expert_kwargs: {{command: touch {marker}}}\n",
        "bad.yml:4:17: expert 'os:system' is the function posix.system, not an sb3_eil expert: expert takes a "
        "subclass of sb3_eil.experts.Expert or a factory registered for it (sb3_eil.experts:make_expert, "
        "sb3_eil.experts:DQNExpert.load, sb3_eil.envs.driving:default_expert, "
        "sb3_eil.envs.counter_example:counter_example_expert)",
    ),
    "gate subprocess:call": (
        f"sb3_eil/Hallway-v0:\n  env_wrapper:\n    - {WRAPPER}:\n        gate: subprocess:call\n"
        "        gate_kwargs: {{args: [touch, {marker}]}}\n",
        "bad.yml:4:15: gate 'subprocess:call' is the function subprocess.call, not an sb3_eil gate: gate takes a "
        "subclass of sb3_eil.wrappers.gates.Gate",
    ),
    "policy os:system": (
        "sb3_eil/Hallway-v0:\n  policy: os:system\n  policy_kwargs: {{command: touch {marker}}}\n",
        "bad.yml:2:11: policy 'os:system' is the function posix.system, not an SB3 policy: policy takes a "
        "subclass of stable_baselines3.common.policies.BasePolicy",
    ),
    "env_wrapper naming a function": (
        "sb3_eil/Hallway-v0:\n  env_wrapper:\n    - subprocess.call: {{args: [touch, {marker}]}}\n",
        "bad.yml:3:7: env_wrapper 'subprocess.call' is the function subprocess.call, not a Gymnasium wrapper: "
        "env_wrapper takes a subclass of gymnasium.Wrapper or a factory registered for it "
        "(sb3_eil.config.factory:intervention_wrapper)",
    ),
}


@pytest.mark.parametrize("name", ATTACKS)
def test_a_name_of_another_kind_is_refused_before_anything_is_called(name, tmp_path, capsys):
    text, message = ATTACKS[name]
    marker = tmp_path / "marker"
    assert train_refused(tmp_path, capsys, text.format(marker=marker)) == f"sb3-eil train: error: {message}"
    assert not marker.exists()


def test_a_params_override_is_refused_naming_the_flag(tmp_path, capsys):
    marker = tmp_path / "marker"
    item = f"callback:{{os:system: {{command: touch {marker}}}}}"
    assert train_refused(tmp_path, capsys, params=(item,)) == (
        f"sb3-eil train: error: -params {item.replace(str(tmp_path), 'TMP')}: callback 'os:system' is the function "
        "posix.system, not an SB3 callback: callback takes a subclass of stable_baselines3.common.callbacks.BaseCallback"
    )
    assert not marker.exists()


def test_the_zoo_reader_hands_the_factory_strings_it_refuses_as_well(tmp_path):
    # python -m sb3_eil.zoo: rl_zoo3 calls intervention_wrapper(env, **kwargs) with the file's strings
    marker = tmp_path / "marker"
    with pytest.raises(ConfigError, match=r"^expert 'os:system' is the function posix.system, not an sb3_eil expert"):
        intervention_wrapper(gym.make(HALLWAY), expert="os:system", expert_kwargs={"command": f"touch {marker}"})
    assert not marker.exists()


def test_nested_names_resolve_where_a_class_or_view_is_expected():
    entry = {
        "policy_kwargs": {
            "net_arch": [4],
            "activation_fn": "torch.nn:Tanh",
            "optimizer_class": "torch.optim.SGD",
            "features_extractor_class": "stable_baselines3.common.torch_layers:FlattenExtractor",
        },
        "env_wrapper": [{WRAPPER: {"expert_obs": "sb3_eil.envs.highway:kinematics_observation", "threshold": 1.0}}],
    }
    run = prepare(entry, EIL, "test")
    assert run.hyperparameters["policy_kwargs"] == {
        "net_arch": [4],
        "activation_fn": th.nn.Tanh,
        "optimizer_class": th.optim.SGD,
        "features_extractor_class": FlattenExtractor,
    }
    (wrapper,) = run.env_wrapper
    assert wrapper.target is intervention_wrapper
    assert wrapper.kwargs == {"expert_obs": kinematics_observation, "threshold": 1.0}


NESTED_REFUSALS = {
    "activation_fn os:system": (
        "  policy_kwargs:\n    activation_fn: os:system\n",
        "bad.yml:3:20: activation_fn 'os:system' is the function posix.system, not a torch module class: "
        "activation_fn takes a subclass of torch.nn.Module",
    ),
    "activation_fn not a name": (
        "  policy_kwargs: {activation_fn: Tanh}\n",
        "bad.yml:2:34: policy_kwargs.activation_fn must name a torch module class (a subclass of torch.nn.Module) "
        "as package.module:attr, got 'Tanh'",
    ),
    "optimizer_class of another kind": (
        "  policy_kwargs: {optimizer_class: torch.nn:Linear}\n",
        "bad.yml:2:36: optimizer_class 'torch.nn:Linear' is the class torch.nn.modules.linear.Linear, not a torch "
        "optimizer class: optimizer_class takes a subclass of torch.optim.Optimizer",
    ),
    "expert_obs outside sb3_eil": (
        f"  env_wrapper:\n    - {WRAPPER}: {{expert_obs: os.path:join}}\n",
        "bad.yml:3:59: expert_obs 'os.path:join' is not in sb3_eil: expert_obs takes a function defined in "
        "sb3_eil (e.g. sb3_eil.envs.highway:kinematics_observation)",
    ),
    "expert_obs not a function": (
        f"  env_wrapper:\n    - {WRAPPER}: {{expert_obs: sb3_eil.config:CONFIG_DIR}}\n",
        "bad.yml:3:59: expert_obs 'sb3_eil.config:CONFIG_DIR' is an object of type pathlib.PosixPath, not a "
        "function defined in sb3_eil",
    ),
    "a name where none is read": (
        "  env_kwargs:\n    render_mode: os:system\n",
        "bad.yml:3:18: env_kwargs.render_mode: 'os:system' looks like an object name, but names are read only "
        "for env_wrapper, callback, policy and at the keys expert, gate, expert_obs, activation_fn, optimizer_class, "
        "features_extractor_class; nothing is imported for any other key",
    ),
}


@pytest.mark.parametrize("name", NESTED_REFUSALS)
def test_nested_names_of_another_kind_or_elsewhere_are_refused(name, tmp_path, capsys):
    text, message = NESTED_REFUSALS[name]
    line = train_refused(tmp_path, capsys, "sb3_eil/Hallway-v0:\n" + text)
    assert line.startswith(f"sb3-eil train: error: {message}")


def composed_gate(threshold: float, delay: int) -> DelayedGate:
    """A factory of the kind a user registers: a gate YAML cannot compose."""
    return DelayedGate(ThresholdGate(threshold), delay)


def test_a_registered_factory_is_accepted_for_its_kind_only(monkeypatch):
    name = f"{__name__}:composed_gate"
    entry = {"env_wrapper": [{WRAPPER: {"gate": name, "gate_kwargs": {"threshold": 0.0, "delay": 2}}}]}
    with pytest.raises(ConfigError, match="is the function test_config_safety.composed_gate, not an sb3_eil gate"):
        prepare(entry, EIL, "test")
    monkeypatch.setitem(names.FACTORIES, "gate", [])
    names.register_factory("gate", name)
    (wrapper,) = prepare(entry, EIL, "test").env_wrapper
    env = wrapper.target(gym.make(HALLWAY), **wrapper.kwargs)
    assert isinstance(env.gate, DelayedGate) and env.gate.delay == 2
    with pytest.raises(ConfigError, match="not an sb3_eil expert"):
        prepare({"env_wrapper": [{WRAPPER: {"expert": name}}]}, EIL, "test")


# -- 2. aliases cannot explode ---------------------------------------------------------------------------
def alias_levels(levels: int, width: int = 10) -> str:
    """``levels`` anchored lists, each ``width`` aliases of the one before: ``width ** levels`` leaves."""
    lines = ["l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    lines += [f"l{n}: &l{n} [" + ", ".join([f"*l{n - 1}"] * width) + "]" for n in range(1, levels)]
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_before_anything_is_built(tmp_path, capsys):
    # six levels of ten: a million nodes once expanded, from under 400 bytes
    text = alias_levels(6) + "sb3_eil/Hallway-v0:\n  n_timesteps: 100\n  policy_kwargs: {net_arch: *l5}\n"
    assert len(text) < 1024
    assert train_refused(tmp_path, capsys, text) == (
        "sb3-eil train: error: bad.yml:4:5: the aliases expand this value to more than 10,000 nodes (a YAML alias "
        "bomb?); a config needs far fewer"
    )


def test_aliases_nested_too_deep_or_recursive_are_refused(tmp_path):
    path = tmp_path / "deep.yml"
    path.write_text(alias_levels(12, width=1))  # 12 nodes, aliases 11 deep
    with pytest.raises(ConfigError, match=r"deep.yml:12:6: aliases nest more than 10 deep here"):
        read_entry(path, HALLWAY)
    path.write_text(alias_levels(11, width=1) + "sb3_eil/Hallway-v0: {lam: 1.0}\n")  # 10 deep: fine
    assert read_entry(path, HALLWAY)[0] == {"lam": 1.0}
    path.write_text("a: &a [1, *a]\n")
    with pytest.raises(ConfigError, match=r"recursive.yml:1:4: an alias refers to itself"):
        read_entry(path.rename(tmp_path / "recursive.yml"), HALLWAY)
    with pytest.raises(ConfigError, match=r"^-params 'lam:&a \[\*a\]':1:1: an alias refers to itself"):
        parse_overrides(["lam:&a [*a]"])


def test_merge_keys_keep_where_each_value_was_written():
    path = CONFIG_DIR / "eil.yml"
    lines = path.read_text().splitlines()
    hallway = lines.index("sb3_eil/Hallway-v0: &driving")
    right_turn = lines.index("sb3_eil/RightTurn-v0:")

    def at(line: int, key: str) -> str:  # the position of key's value on the first such line from line
        number = next(n for n in range(line, len(lines)) if lines[n].startswith(f"  {key}:"))
        return f"{path}:{number + 1}:{len(key) + 5}"

    entry, origins = read_entry(path, "sb3_eil/RightTurn-v0")
    assert entry["n_timesteps"] == 1600 and origins[("n_timesteps",)] == at(right_turn, "n_timesteps")
    assert origins[("alpha_l",)] == at(hallway, "alpha_l")  # merged from the Hallway entry
