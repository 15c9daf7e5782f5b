"""``sb3-eil train`` inputs that went through silently or ended in a traceback: each is one line
naming the value, the rule and the fix (exit status 2), and no run folder is created."""

from __future__ import annotations

import pytest
from test_config_checks import refused

from sb3_eil.config import ConfigError, parse_yaml

HALLWAY = "sb3_eil/Hallway-v0"
WRAPPER = "sb3_eil.wrappers.intervention_wrapper"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["-n", "0"], "argument -n/--n-timesteps: expected an integer >= 1, got '0'"),
        (["-n", "-1"], "argument -n/--n-timesteps: expected an integer >= 1, got '-1'"),
        (["--eval-freq", "-5"], "argument --eval-freq: expected an integer >= -1, got '-5'"),
        (["--seed", "-5"], "argument --seed: expected a seed, an integer from 0 to 4294967295, got '-5'"),
    ],
)
def test_numbers_on_the_command_line_are_refused_by_the_parser(flags, message, tmp_path, capsys):
    assert refused(tmp_path, capsys, flags) == f"sb3-eil train: error: {message} (see sb3-eil train -h)"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--device", "bogus"], "--device 'bogus' is not a torch device (.*): use auto, cpu, cuda or cuda:N"),
        (
            ["--gym-packages", "nope"],
            "--gym-packages nope: cannot import it \\(No module named 'nope'\\); name a module",
        ),
    ],
)
def test_a_device_or_package_that_does_not_exist_is_one_line(flags, message, tmp_path, capsys):
    import re

    assert re.match(f"sb3-eil train: error: {message}", refused(tmp_path, capsys, flags))


def test_a_params_typo_is_named_with_its_flag(tmp_path, capsys):
    line = refused(tmp_path, capsys, ["-params", "lamm:1.0"])
    assert line.startswith(
        "sb3-eil train: error: -params lamm:1.0: unknown hyperparameter(s) for EIL: 'lamm' (did you mean 'lam'"
    )


def write(tmp_path, text: str | bytes):
    conf = tmp_path / "conf.yml"
    conf.write_bytes(text if isinstance(text, bytes) else text.encode())
    return ["-conf", str(conf)]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            f"{HALLWAY}:\n  batch_size: 64\n  lam: 1.0\n  batch_size: 32\n",
            "TMP/conf.yml:4:3: 'batch_size' is given twice in this mapping (first on line 2), and YAML would keep "
            "the last without a word: keep one",
        ),
        (
            b"\x89PNG\r\n\x1a\n\x00\xff\xfe",
            "TMP/conf.yml: not a text file (byte 0 is not UTF-8): pass a YAML hyperparameter file",
        ),
        (
            f"{HALLWAY}:\n  env_wrapper:\n    - {WRAPPER}:\n        treshold: 0.0\n",
            f"TMP/conf.yml:4:19: env_wrapper {WRAPPER}: unknown argument(s) 'treshold' (did you mean 'threshold'?); "
            "valid: expert, expert_kwargs, threshold, release, gate, gate_kwargs, expert_obs, mode, project_every",
        ),
        (
            f"{HALLWAY}:\n  callback:\n    - stable_baselines3.common.callbacks.ConvertCallback:\n        callback: os.system\n",
            "TMP/conf.yml:4:19: callback stable_baselines3.common.callbacks.ConvertCallback: 'callback' takes a "
            "Python object (a function, a callback or an env), which a config cannot give (names are not called "
            "there): build this callback in Python, or use another",
        ),
        (
            f"{HALLWAY}:\n  policy_kwargs:\n    net_arch: abc\n",
            "TMP/conf.yml:3:15: policy_kwargs.net_arch must be a list of hidden layer sizes (integers >= 1), e.g. "
            "[64, 64] ([]: a linear head), got 'abc'",
        ),
        (
            f"{HALLWAY}:\n  policy_kwargs: [1, 2]\n",
            "TMP/conf.yml:2:18: policy_kwargs must be a mapping of the policy's keyword arguments, got [1, 2]",
        ),
        (
            f"{HALLWAY}:\n  policy_kwargs:\n    activation_fn: torch.nn:Linear\n",
            "TMP/conf.yml:3:20: policy_kwargs.activation_fn must be an activation class, e.g. torch.nn.ReLU or "
            "torch.nn.Tanh, got <class 'torch.nn.modules.linear.Linear'>: it does not act on a tensor alone",
        ),
    ],
)
def test_config_files_that_went_through_or_crashed_are_one_line(text, message, tmp_path, capsys):
    line = refused(tmp_path, capsys, write(tmp_path, text))
    assert line.startswith(f"sb3-eil train: error: {message}")


def test_expert_kwargs_that_are_not_a_mapping_are_one_line(tmp_path, capsys):
    text = f"{HALLWAY}:\n  env_wrapper:\n    - {WRAPPER}:\n        expert_kwargs: 5\n"
    line = refused(tmp_path, capsys, write(tmp_path, text))
    assert (
        "expert_kwargs must be a mapping of the expert's keyword arguments (e.g. {name: value}) or null, got 5" in line
    )


def test_a_merge_key_may_be_overridden_and_a_repeated_key_in_another_mapping_is_no_repeat():
    text = "base: &base\n  batch_size: 64\n  lam: 1.0\nentry:\n  <<: *base\n  batch_size: 32\nother:\n  batch_size: 8\n"
    data, _ = parse_yaml(text, "conf.yml")
    assert data["entry"] == {"batch_size": 32, "lam": 1.0} and data["other"] == {"batch_size": 8}
    with pytest.raises(ConfigError, match=r"conf.yml:3:3: 'a' is given twice"):
        parse_yaml("x:\n  a: 1\n  a: 2\n", "conf.yml")


def test_the_zoo_refuses_an_env_id_that_is_not_registered_in_one_line(capsys):
    pytest.importorskip("rl_zoo3")
    from sb3_eil import zoo

    with pytest.raises(SystemExit) as exit_info:
        zoo.main(["train", "--algo", "eil", "--env", "bogus-v0"])
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("python -m sb3_eil.zoo train: error: 'bogus-v0' is not a registered env id")
