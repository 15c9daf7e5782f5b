"""``DataDir``: a folder of labelled episodes that survives crashes, concurrent runs and bad files.

Layout: ``manifest.json`` (format version, observation and action spaces, algorithm), one
``chunk_NNNNNNNN.npz`` per closed episode (or settled part of one), and ``.lock``.

Guarantees:

- a chunk is written to a temporary file and linked into place under a name that is not taken
  (``os.link`` never replaces a file; :mod:`sb3_eil.common.files`), so a crash leaves the old
  set of chunks or the new one, and nothing is ever overwritten: the next number is the
  highest there + 1, never the count;
- one writer at a time: an OS advisory lock (``fcntl.flock``) is taken when writing starts and
  released when ``learn()`` ends (or the process dies: the OS releases it, so a killed run never
  blocks the next); a second writer is refused with the holder's pid;
- temporary files of a killed writer are removed by the next writer, once it holds the lock;
- rows from another env (other spaces than the manifest's) are refused, naming both;
- a corrupt chunk is an error naming the file and what is wrong, unless ``skip_corrupt``.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_eil.common.files import atomic_write, is_temporary, write_new_file

#: version of the chunk format and manifest
FORMAT_VERSION = 1
CHUNK = re.compile(r"chunk_(\d+)\.npz")
_INT_FIELDS = {"actions": np.int64, "learner_actions": np.int64, "expert_actions": np.int64, "iterations": np.int32}


class DataDirError(ValueError):
    """A data folder that cannot be used as it is (another writer, another env, a corrupt file)."""


def describe_space(space: spaces.Space) -> dict[str, Any]:
    """What rows depend on in a space: its kind, shape and dtype (and ``n`` / sub-spaces)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: describe_space(sub) for key, sub in space.spaces.items()}}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    return {"type": type(space).__name__, "shape": list(space.shape or ()), "dtype": str(space.dtype)}


class DataDir:
    """The folder behind ``data_dir=``.

    :param path: the folder (created if missing)
    :param observation_space: the rows' observation space
    :param action_space: the rows' action space
    :param algorithm: the algorithm writing (recorded in a new manifest)
    :param skip_corrupt: skip corrupt chunks (with a warning and a count) instead of raising
    """

    def __init__(
        self,
        path: str | os.PathLike,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        algorithm: str,
        skip_corrupt: bool = False,
    ) -> None:
        self.path = Path(path)
        self.observation_space = observation_space
        self.action_space = action_space
        self.algorithm = algorithm
        self.skip_corrupt = skip_corrupt
        self.skipped: list[Path] = []
        self._lock_fd: int | None = None
        self._next = 0
        self.path.mkdir(parents=True, exist_ok=True)
        self._check_manifest()

    # -- manifest ----------------------------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def _spaces(self) -> dict[str, Any]:
        return {
            "observation_space": describe_space(self.observation_space),
            "action_space": describe_space(self.action_space),
        }

    def _check_manifest(self) -> None:
        expected = self._spaces()
        if not self.manifest_path.exists():
            manifest = {"format_version": FORMAT_VERSION, **expected, "algorithm": self.algorithm}
            write_json(self.manifest_path, manifest)
            return
        try:
            manifest = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError) as error:
            raise DataDirError(f"{self.manifest_path}: not a readable manifest ({error})") from error
        if manifest.get("format_version") != FORMAT_VERSION:
            raise DataDirError(
                f"{self.manifest_path}: format version {manifest.get('format_version')!r}, this sb3-eil reads "
                f"{FORMAT_VERSION}: use the sb3-eil version that wrote it, or another data_dir"
            )
        for key in ("observation_space", "action_space"):
            if manifest.get(key) != expected[key]:
                raise DataDirError(
                    f"{self.path} holds rows of another env: its {key} is {manifest.get(key)}, this model's is "
                    f"{expected[key]}; use another data_dir for this env"
                )

    # -- one writer --------------------------------------------------------------------------------
    def lock(self) -> None:
        """Become the folder's only writer (idempotent); then clean a killed writer's temporary files."""
        if self._lock_fd is not None:
            return
        fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise DataDirError(
                f"{self.path} is being written by another process (pid {holder}): two writers would lose "
                "episodes. Wait for it to finish, or give this run another data_dir"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock_fd = fd
        for path in self.path.iterdir():
            if is_temporary(path):
                path.unlink(missing_ok=True)
        self._next = self.next_number()

    def unlock(self) -> None:
        """Stop being the writer (the OS also releases the lock when the process ends)."""
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    @property
    def locked(self) -> bool:
        return self._lock_fd is not None

    # -- chunks ------------------------------------------------------------------------------------
    def chunk_paths(self) -> list[Path]:
        """The chunks, in the order they were written."""
        numbered = [(int(m.group(1)), p) for p in self.path.iterdir() if (m := CHUNK.fullmatch(p.name))]
        return [p for _, p in sorted(numbered)]

    def next_number(self) -> int:
        numbers = [int(m.group(1)) for p in self.path.iterdir() if (m := CHUNK.fullmatch(p.name))]
        return max(numbers, default=-1) + 1

    def write(self, rows: dict[str, np.ndarray]) -> Path:
        """Write one chunk of rows under a new number (taking the lock first if needed)."""
        self.lock()
        start = self._next
        # numpy's stubs let **rows fill savez's allow_pickle flag; rows holds arrays only
        path = write_new_file(self.path, lambda k: f"chunk_{start + k:08d}.npz", lambda f: np.savez(f, **rows))  # type: ignore[arg-type]
        self._next = int(path.stem.removeprefix("chunk_")) + 1  # the number write_new_file took
        return path

    def read(self, fields: dict[str, tuple[tuple[int, ...], Any]], n_actions: int) -> list[dict[str, np.ndarray]]:
        """Every chunk's rows, checked against ``fields`` (name -> (row shape, dtype)).

        :param fields: the expected fields (observations and the labelled-row fields)
        :param n_actions: actions are in ``[0, n_actions)``
        """
        chunks = []
        for path in self.chunk_paths():
            try:
                chunks.append(read_chunk(path, fields, n_actions))
            except DataDirError as error:
                if not self.skip_corrupt:
                    raise DataDirError(f"{error}; delete or move the file, or pass skip_corrupt_data=True") from None
                warnings.warn(f"skipped a corrupt chunk: {error}")
                self.skipped.append(path)
        return chunks


def read_chunk(path: Path, fields: dict[str, tuple[tuple[int, ...], Any]], n_actions: int) -> dict[str, np.ndarray]:
    """One chunk's rows, or a ``DataDirError`` naming the file and what is wrong with it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            rows = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise DataDirError(f"{path}: not a readable chunk ({type(error).__name__}: {error})") from None
    has_masks = "action_masks" in rows
    expected = dict(fields)
    if has_masks:
        expected["action_masks"] = ((n_actions,), np.bool_)
    missing = sorted(set(expected) - set(rows))
    if missing:
        raise DataDirError(f"{path}: missing field(s) {', '.join(missing)}")
    extra = sorted(set(rows) - set(expected))
    if extra:
        raise DataDirError(f"{path}: unknown field(s) {', '.join(extra)}")
    n = len(rows["labels"])
    if n == 0:
        raise DataDirError(f"{path}: no rows")
    for name, (shape, dtype) in expected.items():
        value = rows[name]
        if value.dtype != np.dtype(dtype):
            raise DataDirError(f"{path}: field {name} has dtype {value.dtype}, expected {np.dtype(dtype)}")
        if value.shape != (n, *shape):
            raise DataDirError(f"{path}: field {name} has shape {value.shape}, expected {(n, *shape)}")
    labels = rows["labels"]
    if np.any((labels == 0) | (labels > 7)):
        raise DataDirError(
            f"{path}: labels out of range (each is a non-zero combination of GOOD=1, BAD=2, INTERVENTION=4)"
        )
    for name in ("actions", "learner_actions", "expert_actions"):
        if np.any((rows[name] < 0) | (rows[name] >= n_actions)):
            raise DataDirError(f"{path}: field {name} holds actions outside [0, {n_actions})")
    if np.any(rows["iterations"] < 0):
        raise DataDirError(f"{path}: negative iteration numbers")
    return rows


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write a small JSON file atomically."""
    atomic_write(path, lambda f: f.write(json.dumps(data, indent=2).encode()))
