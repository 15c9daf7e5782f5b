"""Data that travels: a ``data_dir`` as a Minari dataset, and demonstrations read from one.

Export (:func:`export_minari`) writes one Minari episode per episode of the folder, with every
step, trained on or not. Minari's ``actions`` are the executed actions. The step infos hold what
the learning used (:data:`INFO_FIELDS`):

- ``label``: the step's label bits (GOOD=1, BAD=2, INTERVENTION=4; 0: not trained on);
- ``learner_action``, ``expert_action``: the learner's proposal and the expert's action (label);
- ``intervened``: the expert drove; ``takeover``: a takeover started;
- ``rejected``: the learner's proposal was also kept as a BAD row;
- ``iteration``: the refit the row first fed;
- ``action_mask``, when the env has masks.

As Minari has it, the infos have one entry more than the steps. Entry 0 is the reset: it holds
no step, only the defaults of :data:`INFO_FIELDS` and a mask all false. Minari's
``DataCollector`` is not used: filling its buffers step by step needs jax.

Import (:func:`demonstrations_of`) reads what ``demonstrations=`` accepts, checked against the
model's spaces. docs/data.md describes both.
"""

from __future__ import annotations

import os
import re
import shutil
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from sb3_eil.common.checks import check_finite
from sb3_eil.common.data_dir import (
    FINAL,
    Chunk,
    DataDir,
    DataDirError,
    describe_space,
    field_shape,
    join_observations,
    observation_fields,
    read_manifest,
    split_observations,
)
from sb3_eil.common.files import temporary_folder
from sb3_eil.common.labeling import INTERVENTION

if TYPE_CHECKING:
    from minari import MinariDataset

#: How to install what Minari datasets need.
MINARI_INSTALL = "pip install 'sb3-eil[minari]'"
#: the step-info fields of an export, and what the reset entry (no step) holds
INFO_FIELDS: dict[str, tuple[type[np.generic], Any]] = {
    "label": (np.uint8, 0),
    "learner_action": (np.int64, -1),
    "expert_action": (np.int64, -1),
    "intervened": (np.bool_, False),
    "takeover": (np.bool_, False),
    "rejected": (np.bool_, False),
    "iteration": (np.int32, -1),
}


@dataclass
class Demonstration:
    """One expert episode: the states the expert acted in and its actions (labelled INTERVENTION).

    :param observations: ``n`` observations (an array, or a dict of arrays for ``Dict`` spaces)
    :param actions: the expert's ``n`` actions
    :param rewards: the env's rewards (NaN when not given: they are kept for datasets only)
    :param terminated: per step, the episode terminated there (default: never)
    :param truncated: per step, the episode was truncated there (default: never)
    :param final_observation: the observation after the last step, when known
    :param action_masks: the available actions per step (needed when the env has masks)
    """

    observations: np.ndarray | dict[str, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray | None = None
    terminated: np.ndarray | None = None
    truncated: np.ndarray | None = None
    final_observation: Any = None
    action_masks: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(np.asarray(self.actions))
        self.rewards = np.full(n, np.nan) if self.rewards is None else np.asarray(self.rewards, dtype=np.float64)
        self.terminated = np.zeros(n, bool) if self.terminated is None else np.asarray(self.terminated, dtype=bool)
        self.truncated = np.zeros(n, bool) if self.truncated is None else np.asarray(self.truncated, dtype=bool)


def require_minari() -> Any:
    """The ``minari`` module, or an ``ImportError`` naming the install command."""
    try:
        import minari
    except ImportError as error:
        raise ImportError(f"{error}: Minari datasets need the minari extra: {MINARI_INSTALL}") from None
    return minari


# -- import: demonstrations ---------------------------------------------------------------------------
def demonstrations_of(source: Any, observation_space: spaces.Space, action_space: spaces.Space) -> list[Demonstration]:
    """Expert demonstration episodes, checked against a model's spaces.

    :param source: a ``minari.MinariDataset``, a Minari dataset id (loaded with
        ``minari.load_dataset``), a ``Demonstration``, a tuple ``(observations, expert_actions)``
        (one episode), or a list of ``Demonstration`` s or tuples
    :param observation_space: the model's observation space
    :param action_space: the model's (``Discrete``) action space
    :raises TypeError: a non-discrete action space, or an item that is no demonstration
    :raises ValueError: another env's spaces, observations of another shape, actions outside the space
    """
    if not isinstance(action_space, spaces.Discrete):
        raise TypeError(f"demonstrations are of discrete actions: the action space is {action_space}")
    if isinstance(source, str):
        source = require_minari().load_dataset(source)
    if hasattr(source, "iterate_episodes") and hasattr(source, "observation_space"):
        episodes = _minari_episodes(source, observation_space, action_space)
        where = f"the Minari dataset {source.spec.dataset_id!r}"
    elif isinstance(source, Demonstration | tuple):
        episodes, where = [_as_demonstration(source)], "the demonstration"
    elif isinstance(source, Sequence) and source:
        episodes, where = [_as_demonstration(item) for item in source], "the demonstrations"
    else:
        raise TypeError(
            f"demonstrations={source!r}: pass a Minari dataset (or its id), a Demonstration, a tuple "
            "(observations, expert_actions) of arrays, or a non-empty list of those"
        )
    for k, episode in enumerate(episodes):
        _check_episode(episode, observation_space, action_space, f"{where}, episode {k}")
    return episodes


def check_demonstration_masks(demonstrations: list[Demonstration], masked: bool) -> None:
    """Check that demonstrations have action masks exactly when the env has them.

    :param demonstrations: the episodes (:func:`demonstrations_of`)
    :param masked: the env has action masks (sb3-contrib's ``action_masks()``)
    :raises ValueError: masks missing on a masked env, or given for an env without masks
    """
    for k, demo in enumerate(demonstrations):
        if masked and demo.action_masks is None:
            raise ValueError(
                f"demonstration episode {k} has no action masks, and this env has them (action_masks()): give each "
                "episode's masks (Demonstration(action_masks=...), or infos['action_mask'] in a Minari dataset)"
            )
        if not masked and demo.action_masks is not None:
            raise ValueError(
                f"demonstration episode {k} has action masks, and this env has none: leave them out "
                "(action_masks=None), or demonstrate on the env the masks came from"
            )


def _as_demonstration(item: Any) -> Demonstration:
    if isinstance(item, Demonstration):
        return item
    if isinstance(item, tuple) and len(item) == 2:
        return Demonstration(item[0], np.asarray(item[1]))
    raise TypeError(f"a demonstration is a Demonstration or a tuple (observations, expert_actions), got {item!r}")


def _minari_episodes(
    dataset: MinariDataset, observation_space: spaces.Space, action_space: spaces.Space
) -> list[Demonstration]:
    name = dataset.spec.dataset_id
    for which, theirs, ours in (
        ("observation", dataset.observation_space, observation_space),
        ("action", dataset.action_space, action_space),
    ):
        if describe_space(theirs) != describe_space(ours):
            raise ValueError(
                f"the Minari dataset {name!r} has another {which} space than this model: {theirs} "
                f"({describe_space(theirs)}), this model's is {ours} ({describe_space(ours)}); demonstrate "
                "with a dataset of this env"
            )
    episodes = []
    for data in dataset.iterate_episodes():
        n = len(data.actions)
        obs = data.observations
        masks = (data.infos or {}).get("action_mask")
        episodes.append(
            Demonstration(
                observations=_take(obs, slice(0, n)),
                actions=np.asarray(data.actions),
                rewards=data.rewards,
                terminated=data.terminations,
                truncated=data.truncations,
                final_observation=_take(obs, n),
                # Minari's infos have one entry more than steps (the reset's first)
                action_masks=None if masks is None else np.asarray(masks, dtype=bool)[-n:],
            )
        )
    return episodes


def _take(observations: Any, index: int | slice) -> Any:
    if isinstance(observations, dict):
        return {key: np.asarray(value)[index] for key, value in observations.items()}
    return np.asarray(observations)[index]


def _check_episode(
    episode: Demonstration, observation_space: spaces.Space, action_space: spaces.Discrete, where: str
) -> None:
    actions = np.asarray(episode.actions)
    n = len(actions)
    if actions.ndim != 1 or n == 0 or not np.issubdtype(actions.dtype, np.integer):
        raise ValueError(
            f"{where}: expert actions must be a non-empty 1-D int array, got {actions.dtype} {actions.shape}"
        )
    if np.any((actions < 0) | (actions >= action_space.n)):
        raise ValueError(
            f"{where}: expert actions outside the action space {action_space}: {np.unique(actions).tolist()}"
        )
    fields = observation_fields(observation_space)
    obs = episode.observations
    given = split_observations(obs)
    if set(given) != set(fields):
        raise ValueError(f"{where}: observation fields {sorted(given)}, this model's are {sorted(fields)}")
    for name, space in fields.items():
        shape = np.shape(given[name])
        if shape != (n, *field_shape(space)):
            raise ValueError(
                f"{where}: {name} has shape {shape}, expected {(n, *field_shape(space))} "
                f"({n} actions, observations of {space})"
            )
    check_finite(given, f"{where}: the observations", "the learner's weights would become NaN; fix or drop those steps")
    if episode.action_masks is not None and np.shape(episode.action_masks) != (n, action_space.n):
        raise ValueError(
            f"{where}: action_masks has shape {np.shape(episode.action_masks)}, expected {(n, action_space.n)}"
        )
    for name in ("rewards", "terminated", "truncated"):
        if np.shape(getattr(episode, name)) != (n,):
            raise ValueError(f"{where}: {name} has shape {np.shape(getattr(episode, name))}, expected ({n},)")


# -- export: a data folder as a Minari dataset --------------------------------------------------------
def export_minari(
    data_dir: str | Path,
    dataset_id: str | None = None,
    env: str | None = None,
    author: str | None = None,
    author_email: str | None = None,
    description: str | None = None,
    code_permalink: str | None = None,
) -> MinariDataset:
    """Write a data folder's episodes as a Minari dataset (``sb3-eil export --format minari``).

    Its contents are those of the module docstring. It is built in a temporary folder beside
    Minari's, then renamed into place. So an export killed half way leaves no partial dataset
    under the id, and the next export removes its folder.

    :param data_dir: the folder (a run's ``data_dir``)
    :param dataset_id: the Minari id (default ``<folder name>-v0``)
    :param env: the env id, when the manifest records no env spec (a folder of format 1, or an env
        not made by ``gym.make``), or to record another (its spaces must be the folder's)
    :param author: recorded in the dataset's metadata
    :param author_email: recorded in the dataset's metadata
    :param description: recorded in the dataset's metadata (default: says where it came from)
    :param code_permalink: the versioned code that wrote the data, recorded in the dataset's
        metadata (``sb3-eil export`` gives ``sb3-eil==<version>``)
    :return: the dataset, as ``minari.load_dataset(dataset_id)`` also gives it
    :raises ValueError: the id is taken (a dataset that does not load there is named so)
    """
    minari = require_minari()
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces

    path = Path(data_dir)
    manifest = read_manifest(path)
    spec = _export_spec(path, manifest, env)
    made = gym.make(spec)
    observation_space, action_space = made.observation_space, made.action_space
    made.close()
    for key, space in (("observation_space", observation_space), ("action_space", action_space)):
        if manifest[key] != describe_space(space):
            raise DataDirError(
                f"{path} holds rows of another env than {spec.id!r}: its {key} is {manifest[key]}, the env's is "
                f"{describe_space(space)}; pass the env the rows came from (--env)"
            )
    data = DataDir(path, observation_space, action_space, manifest.get("algorithm", "unknown"))
    episodes = _episodes(data.read(), observation_space)
    if not episodes:
        raise DataDirError(f"{path} holds no chunk: nothing to export")
    buffers = [EpisodeBuffer(id=k, **episode) for k, episode in enumerate(episodes)]
    dataset_id = dataset_id or f"{re.sub(r'[^-_A-Za-z0-9]', '_', path.resolve().name)}-v0"
    final = minari_root() / dataset_id
    if final.exists():
        raise ValueError(_taken(minari, dataset_id))
    # built beside Minari's folder and renamed into place when complete (see the docstring)
    staging = temporary_folder(minari_root().parent)
    try:
        with _datasets_path(staging):
            minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=spec,
                eval_env=spec,  # the same env: said, not left for Minari to warn about
                algorithm_name=f"sb3-eil {manifest.get('algorithm')}",
                author=author,
                author_email=author_email,
                code_permalink=code_permalink,
                observation_space=observation_space,
                action_space=action_space,
                description=description or f"sb3-eil data_dir {path.resolve()}: labelled expert interventions",
                data_format="hdf5",
                jpeg_encoding=False,  # every row as it was: JPEG is lossy
            )
        namespace = parse_dataset_id(dataset_id)[0]
        if namespace is not None and namespace not in list_local_namespaces():
            create_namespace(namespace)
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(staging / dataset_id, final)
        except OSError:  # another export took the id meanwhile
            raise ValueError(_taken(minari, dataset_id)) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return minari.load_dataset(dataset_id)


def minari_root() -> Path:
    """Minari's datasets folder (``MINARI_DATASETS_PATH``, default ``~/.minari/datasets``)."""
    from minari.storage.datasets_root_dir import get_dataset_path

    return Path(get_dataset_path())


@contextmanager
def _datasets_path(folder: Path) -> Iterator[None]:
    """Minari writes its datasets under ``folder`` while in the block.

    :param folder: the datasets folder to use
    """
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(folder)
    try:
        yield
    finally:
        if before is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def _taken(minari: Any, dataset_id: str) -> str:
    """Minari's refusal of a taken id, saying whether the dataset there loads.

    A partial dataset does not load.
    """
    try:
        minari.load_dataset(dataset_id)
    except Exception as error:  # Minari raises what its files' readers raise
        return (
            f"a Minari dataset with ID {dataset_id} already exists, and does not load ({type(error).__name__}: "
            f"{error}): an export killed half way by an older sb3-eil? Remove it (minari delete {dataset_id})"
        )
    return f"a Minari dataset with ID {dataset_id} already exists"


def _export_spec(path: Path, manifest: dict[str, Any], env: str | None) -> EnvSpec:
    if env is not None:
        return gym.spec(env)
    if manifest.get("env_spec"):
        return EnvSpec.from_json(manifest["env_spec"])
    raise DataDirError(
        f"{path}/manifest.json records no env spec (a folder of format 1, or an env not made by gym.make): "
        "pass the env id the rows came from (--env ENV_ID)"
    )


def _episodes(chunks: list[Chunk], observation_space: spaces.Space) -> list[dict[str, Any]]:
    """The folder's episodes as Minari ``EpisodeBuffer`` fields, in the order they started."""
    grouped: dict[Any, list[Chunk]] = {}
    for chunk in chunks:  # a chunk of format 1 is an episode of its own
        key = int(chunk.rows["episode"]) if chunk.version >= 2 else ("format 1", chunk.path)
        grouped.setdefault(key, []).append(chunk)
    fields = observation_fields(observation_space)
    episodes: list[dict[str, Any]] = []
    unfinished = gaps = 0
    for parts in grouped.values():
        version = parts[0].version
        rows = {
            name: np.concatenate([part.rows[name] for part in parts])
            for name, value in parts[0].rows.items()
            if value.ndim and not name.startswith(FINAL)  # per row: not the episode's scalars
        }
        n_rows = len(rows["labels"])
        if version >= 2:
            step_rows = np.flatnonzero(~rows["rejected"])
            step_rows = step_rows[np.argsort(rows["steps"][step_rows], kind="stable")]
            rejected = np.isin(rows["steps"][step_rows], rows["steps"][rows["rejected"]])
            gaps += int(not np.array_equal(rows["steps"][step_rows], np.arange(len(step_rows))))
        else:  # only the trained rows are there, and no step fields
            step_rows, rejected = np.arange(n_rows), np.zeros(n_rows, bool)
            nothing = np.zeros(n_rows, bool)
            rows |= {"rewards": np.full(n_rows, np.nan), "terminated": nothing, "truncated": nothing.copy()}
            rows |= {"intervened": (rows["labels"] & INTERVENTION) != 0, "takeover": nothing}
        if len(step_rows) == 0:
            continue
        closing = parts[-1].rows if version >= 2 and bool(parts[-1].rows["closed"]) else None
        if closing is not None and all(len(closing[FINAL + name]) for name in fields):
            final = {name: closing[FINAL + name] for name in fields}
        else:  # unknown: the last observation repeated
            final = {name: rows[name][step_rows[-1:]] for name in fields}
            unfinished += version >= 2
        terminated, truncated = rows["terminated"][step_rows], rows["truncated"][step_rows]
        # never closed (a killed run), or of format 1: it ends here, for a reason outside the env
        truncated[-1] |= not terminated[-1]
        observations = {name: np.concatenate([rows[name][step_rows], final[name]]) for name in fields}
        step_infos = {
            "label": rows["labels"],
            "learner_action": rows["learner_actions"],
            "expert_action": rows["expert_actions"],
            "intervened": rows["intervened"],
            "takeover": rows["takeover"],
            "iteration": rows["iterations"],
        }
        step_infos = {name: value[step_rows] for name, value in step_infos.items()} | {"rejected": rejected}
        infos = {
            name: np.concatenate([[INFO_FIELDS[name][1]], step_infos[name]]).astype(dtype)
            for name, (dtype, _) in INFO_FIELDS.items()
        }
        if "action_masks" in rows:
            masks = rows["action_masks"][step_rows]
            infos["action_mask"] = np.concatenate([np.zeros_like(masks[:1]), masks])
        episodes.append(
            {
                "observations": join_observations(observations),
                "actions": rows["actions"][step_rows],
                "rewards": rows["rewards"][step_rows],
                "terminations": terminated,
                "truncations": truncated,
                "infos": infos,
            }
        )
    if unfinished:
        warnings.warn(
            f"{unfinished} episode(s) were never closed (a run killed while they ran) or lack their final "
            "observation: each ends with its last written step, marked truncated, its last observation repeated"
        )
    if gaps:
        warnings.warn(
            f"{gaps} episode(s) miss steps (a chunk deleted or skipped): their steps are exported as they are"
        )
    return episodes
