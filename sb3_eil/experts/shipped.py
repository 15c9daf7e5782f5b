"""The DQN experts shipped with the package: the default experts of their envs.

Each expert is a small SB3 DQN zip under ``sb3_eil/experts/zoo/``. A metadata file of the same
name (``.json``) records its training, its evaluation, the library versions and its default
gate threshold. For these ids, ``make_expert(env_id)`` calls :func:`load_shipped_expert`: a fresh
:class:`DQNExpert` (``cost = -Q(s, a)``) with that threshold.

``sb3_eil/HighwayPixels-v0`` and ``highway-fast-v0`` share the expert of
``sb3_eil/HighwayKinematics-v0``. It reads the preset's Kinematics observation. So the table of
default experts gives both ids :func:`sb3_eil.envs.highway.kinematics_observation` as its view.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_eil.safe_load import sha256

if TYPE_CHECKING:
    from sb3_eil.experts.dqn import DQNExpert

#: Where the shipped zips and their metadata live.
ZOO_DIR = Path(__file__).resolve().parent / "zoo"

#: The SHA-256 of each shipped file. A zip with one of these digests is a shipped expert, and
#: loads with no ``trust`` flag (:func:`is_shipped`); a retrained expert needs its new digests here
#: (``tests/test_dqn_experts.py`` checks them against the files).
SHA256: dict[str, str] = {
    "sb3_eil-CarRacingSteer-v0.zip": "343fc9d4fecabf714641534950b664600ad4b7308bc7099b6b0ed81aca38f791",
    "sb3_eil-CarRacingSteer-v0.json": "011d08d4f43f71619b30452856d14e3ef9c378711e90549c4ebdf85b58262c03",
    "sb3_eil-HighwayKinematics-v0.zip": "f3a01f09ab26396300a41991baf9aecb9011220ba590f8d3364328d6c512d6eb",
    "sb3_eil-HighwayKinematics-v0.json": "286f3aa88a341f57b3e13d43ec3251b86762c5de51777b72d9449b93f92b7d60",
}

#: env id -> the file stem of its shipped expert in :data:`ZOO_DIR`.
SHIPPED: dict[str, str] = {
    "sb3_eil/CarRacingSteer-v0": "sb3_eil-CarRacingSteer-v0",
    "sb3_eil/HighwayKinematics-v0": "sb3_eil-HighwayKinematics-v0",
    "sb3_eil/HighwayPixels-v0": "sb3_eil-HighwayKinematics-v0",
    "highway-fast-v0": "sb3_eil-HighwayKinematics-v0",
}


def _stem(env_id: str) -> str:
    if env_id not in SHIPPED:
        raise KeyError(f"no shipped DQN expert for {env_id!r}; shipped: {', '.join(sorted(SHIPPED))}")
    return SHIPPED[env_id]


def shipped_path(env_id: str) -> Path:
    """The zip of the DQN expert shipped for ``env_id``.

    :param env_id: one of :data:`SHIPPED`
    """
    return ZOO_DIR / f"{_stem(env_id)}.zip"


def shipped_metadata(env_id: str) -> dict[str, Any]:
    """The metadata of the DQN expert shipped for ``env_id`` (training, evaluation, threshold).

    :param env_id: one of :data:`SHIPPED`
    """
    return json.loads((ZOO_DIR / f"{_stem(env_id)}.json").read_text())


def is_shipped(path: str | os.PathLike) -> bool:
    """Whether a file holds the bytes of a shipped expert's zip (its SHA-256 is in :data:`SHA256`).

    :param path: a file
    """
    zips = {digest for name, digest in SHA256.items() if name.endswith(".zip")}
    return os.path.isfile(path) and sha256(path) in zips


def load_shipped_expert(env_id: str) -> DQNExpert:
    """The shipped DQN expert of ``env_id`` with its documented ``default_threshold``.

    :param env_id: one of :data:`SHIPPED`
    """
    from sb3_eil.experts.dqn import DQNExpert

    threshold = shipped_metadata(env_id)["default_threshold"]["value"]
    return DQNExpert.load(shipped_path(env_id), default_threshold=threshold)
