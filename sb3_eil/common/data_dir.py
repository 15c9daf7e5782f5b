"""``DataDir``: a folder of labelled episodes that survives crashes, concurrent runs and bad files.

Layout: ``manifest.json`` (format, spaces, algorithm, env spec), one ``chunk_NNNNNNNN.npz`` per
closed episode or settled part of one, and ``.lock``. docs/data.md lists the fields.

A chunk of format 2 holds one episode's part: its steps, then the rejected proposals kept as BAD
rows. Steps the algorithm does not train on are there too, labelled 0. The fields are
:data:`ROW_DTYPES` and :data:`STEP_DTYPES` per row, and :data:`EPISODE_DTYPES` per chunk. A
closing chunk holds the final observation too. A chunk of format 1 holds the trained rows and
:data:`ROW_DTYPES` only. It is read with a warning, and the first writer moves the manifest on.

Guarantees:

- a chunk is linked into place under a free name (:mod:`sb3_eil.common.files`): a crash leaves
  the old chunks or the new ones, and nothing is overwritten;
- one writer at a time: ``learn()`` holds an OS lock (``fcntl.flock``) on ``.lock``, which the OS
  releases if the process dies. A second writer is refused with the holder's pid;
- before each chunk the writer checks that ``.lock`` is still the file it locked;
- the chunks another writer added are read when the lock is taken (:meth:`DataDir.read_new`),
  so episode ids, given under the lock, stay unique;
- the writer removes a killed writer's temporary files once it holds the lock;
- rows from another env, or a corrupt chunk, are refused, naming the file and the fault;
- :func:`repair_manifest` rebuilds a manifest that does not read (``sb3-eil data repair``).
"""

from __future__ import annotations

import fcntl
import itertools
import json
import os
import re
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple, TypeVar, cast

import numpy as np
from gymnasium import error as gym_error
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from stable_baselines3.common.preprocessing import get_obs_shape

from sb3_eil.common.files import remove_stale, write_json, write_new_file

T = TypeVar("T")
#: version of the chunk format and manifest
FORMAT_VERSION = 2
CHUNK = re.compile(r"chunk_(\d+)\.npz")
#: the labelled-row fields besides the observations (the rows an algorithm trains on), and their dtypes
ROW_DTYPES: dict[str, type[np.generic]] = {
    "actions": np.int64,
    "learner_actions": np.int64,
    "expert_actions": np.int64,
    "labels": np.uint8,
    "iterations": np.int32,
}
#: format 2: per row, what a dataset needs besides (the step's index in its episode, the env's
#: reward and end flags, who drove, and whether the row is a rejected proposal rather than a step)
STEP_DTYPES: dict[str, type[np.generic]] = {
    "steps": np.int64,
    "rewards": np.float64,
    "terminated": np.bool_,
    "truncated": np.bool_,
    "intervened": np.bool_,
    "takeover": np.bool_,
    "rejected": np.bool_,
}
#: format 2: per chunk (scalars), its episode's id (unique in the folder), whether the chunk closes
#: the episode, and whether the episode is an expert demonstration
EPISODE_DTYPES: dict[str, type[np.generic]] = {"episode": np.int64, "closed": np.bool_, "demonstration": np.bool_}
#: the prefix of a closing chunk's final observation fields (``final_observations``, ``final_obs:key``)
FINAL = "final_"


class DataDirError(ValueError):
    """A data folder that cannot be used as it is (another writer, another env, a corrupt file)."""


class Chunk(NamedTuple):
    """One chunk read back: its file, its format (1 or 2) and its fields."""

    path: Path
    version: int
    rows: dict[str, np.ndarray]


def split_observations(observations: T | dict[str, T]) -> dict[str, T]:
    """Observations by stored field: ``observations``, or ``obs:<key>`` per entry of a ``Dict`` space's dict.

    :func:`join_observations` undoes it.

    :param observations: an observation (or rows of them), or a dict of those
    """
    if isinstance(observations, dict):
        return {f"obs:{key}": value for key, value in observations.items()}
    return {"observations": observations}


def join_observations(fields: Mapping[str, T]) -> T | dict[str, T]:
    """Stored fields as observations again: the ``observations`` field, or a dict by key.

    :param fields: values by stored field name (:func:`split_observations`)
    """
    if "observations" in fields:
        return fields["observations"]
    return {name.removeprefix("obs:"): value for name, value in fields.items()}


def observation_fields(space: spaces.Space) -> dict[str, spaces.Space]:
    """The stored observation fields: ``observations``, or ``obs:<key>`` per sub-space of a ``Dict``."""
    return split_observations(dict(space.spaces) if isinstance(space, spaces.Dict) else space)


def field_shape(space: spaces.Space) -> tuple[int, ...]:
    """SB3's ``get_obs_shape`` of one stored field's space.

    A ``Dict`` space's fields are its sub-spaces, never ``Dict`` themselves: SB3 refuses nested ones.
    """
    return cast("tuple[int, ...]", get_obs_shape(space))


def empty_field(space: spaces.Space) -> np.ndarray:
    """Zero rows of one stored field."""
    return np.zeros((0, *field_shape(space)), dtype=space.dtype)


def row_fields(observation_space: spaces.Space) -> dict[str, tuple[tuple[int, ...], Any]]:
    """The fields of every chunk, observations and :data:`ROW_DTYPES`: name -> (row shape, dtype)."""
    fields: dict[str, tuple[tuple[int, ...], Any]] = {
        name: (field_shape(space), space.dtype) for name, space in observation_fields(observation_space).items()
    }
    return fields | {name: ((), dtype) for name, dtype in ROW_DTYPES.items()}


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
    :param env_spec: the env's spec, recorded in a new manifest (an export names it, so the env
        can be made again); ``None`` when the env has none, or it is not JSON
    """

    def __init__(
        self,
        path: str | os.PathLike,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        algorithm: str,
        skip_corrupt: bool = False,
        env_spec: EnvSpec | None = None,
    ) -> None:
        self.path = Path(path)
        self.observation_space = observation_space
        self.action_space = action_space
        self.algorithm = algorithm
        self.skip_corrupt = skip_corrupt
        self.env_spec = env_spec
        self.skipped: list[Path] = []
        self._lock_fd: int | None = None
        #: the lock file's (device, inode) while it is held
        self._lock_id: tuple[int, int] | None = None
        self._next = 0
        #: the names of the chunks read or written by this object (:meth:`read_new` reads the others)
        self._known: set[str] = set()
        #: chunks numbered below this are of format 1 (all of them in a folder still of format 1)
        self.format_1_below: int | None = 0
        self.path.mkdir(parents=True, exist_ok=True)
        self.manifest = self._check_manifest()

    # -- manifest ----------------------------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def _spaces(self) -> dict[str, Any]:
        return {
            "observation_space": describe_space(self.observation_space),
            "action_space": describe_space(self.action_space),
        }

    def _new_manifest(self, format_1_below: int = 0) -> dict[str, Any]:
        manifest = {"format_version": FORMAT_VERSION, **self._spaces(), "algorithm": self.algorithm}
        manifest["env_spec"] = spec_json(self.env_spec)
        if format_1_below:
            manifest["format_1_chunks_below"] = format_1_below
        return manifest

    def _check_manifest(self) -> dict[str, Any]:
        expected = self._spaces()
        if not self.manifest_path.exists():
            manifest = self._new_manifest()
            write_json(self.manifest_path, manifest)
            return manifest
        manifest = read_manifest(self.path)
        for key in ("observation_space", "action_space"):
            if manifest.get(key) != expected[key]:
                raise DataDirError(
                    f"{self.path} holds rows of another env: its {key} is {manifest.get(key)}, this model's is "
                    f"{expected[key]}; use another data_dir for this env"
                )
        version_1 = manifest["format_version"] == 1
        self.format_1_below = None if version_1 else int(manifest.get("format_1_chunks_below", 0))
        return manifest

    # -- one writer --------------------------------------------------------------------------------
    @property
    def lock_path(self) -> Path:
        return self.path / ".lock"

    def lock(self) -> None:
        """Become the folder's only writer (idempotent); then clean a killed writer's temporary files."""
        if self._lock_fd is not None:
            return
        fd = take_lock(self.path)
        self._lock_fd = fd
        status = os.fstat(fd)
        self._lock_id = (status.st_dev, status.st_ino)
        remove_stale(self.path)
        self._next = self.next_number()
        if self.format_1_below is None:  # the first writer of format 2: the chunks there are of format 1
            self.format_1_below = self._next
            self.manifest = self._new_manifest(self._next) | {"algorithm": self.manifest.get("algorithm")}
            write_json(self.manifest_path, self.manifest)

    def unlock(self) -> None:
        """Stop being the writer (the OS also releases the lock when the process ends)."""
        if self._lock_fd is not None:
            release_lock(self._lock_fd)
            self._lock_fd = None
            self._lock_id = None

    def check_lock(self) -> None:
        """Check that the lock is held, on the file that ``.lock`` still is.

        If ``.lock`` was deleted or replaced, a second writer may hold a new one. Then the lock is
        let go and a ``DataDirError`` raised.
        """
        try:
            status = os.stat(self.lock_path)
            now: tuple[int, int] | None = (status.st_dev, status.st_ino)
        except FileNotFoundError:
            now = None
        if self._lock_id is not None and now == self._lock_id:
            return
        self.unlock()
        what = "was deleted" if now is None else "was replaced by another file"
        raise DataDirError(
            f"{self.lock_path} {what} while this process held it: a second writer may be writing {self.path} "
            "now, and the two would lose episodes. Stop the other writer; the next learn() locks the folder "
            "again (leave .lock in place: it is how writers find each other)"
        )

    @property
    def locked(self) -> bool:
        return self._lock_fd is not None

    # -- chunks ------------------------------------------------------------------------------------
    def _numbered(self) -> list[tuple[int, Path]]:
        """The chunks and their numbers, in the order they were written."""
        return sorted((chunk_number(p), p) for p in self.path.iterdir() if CHUNK.fullmatch(p.name))

    def chunk_paths(self) -> list[Path]:
        """The chunks, in the order they were written."""
        return [p for _, p in self._numbered()]

    def next_number(self) -> int:
        """The next chunk's number: the highest there + 1, never the count."""
        numbered = self._numbered()
        return numbered[-1][0] + 1 if numbered else 0

    def write(self, rows: dict[str, np.ndarray]) -> Path:
        """Write one chunk of rows under a new number, taking the lock first if needed.

        :raises DataDirError: when ``.lock`` is no longer the file this writer locked (:meth:`check_lock`)
        """
        self.lock()
        self.check_lock()
        start = self._next
        # numpy's stubs let **rows fill savez's allow_pickle flag; rows holds arrays only
        path = write_new_file(self.path, lambda k: f"chunk_{start + k:08d}.npz", lambda f: np.savez(f, **rows))  # type: ignore[arg-type]
        self._next = chunk_number(path) + 1  # the number write_new_file took
        self._known.add(path.name)
        return path

    def chunk_version(self, path: Path) -> int:
        """The format of a chunk of this folder (1 or 2), from its number and the manifest."""
        return 1 if self.format_1_below is None or chunk_number(path) < self.format_1_below else 2

    def read(self) -> list[Chunk]:
        """Every chunk, checked against the folder's spaces; chunks of format 1 are read with a warning.

        Chunks of format 2 hold every step written, those labelled 0 (not trained on) too. The
        rows to train on are those labelled non-zero.
        """
        return self._read(self.chunk_paths())

    def read_new(self) -> list[Chunk]:
        """The chunks this object has neither read nor written: another writer's, added since.

        They are read when the lock is taken.
        """
        return self._read([path for path in self.chunk_paths() if path.name not in self._known])

    def _read(self, paths: list[Path]) -> list[Chunk]:
        fields = row_fields(self.observation_space)
        n_actions = int(getattr(self.action_space, "n", 0))
        chunks = []
        for path in paths:
            try:
                version = self.chunk_version(path)
                chunks.append(Chunk(path, version, read_chunk(path, fields, n_actions, version)))
            except DataDirError as error:
                if not self.skip_corrupt:
                    raise DataDirError(f"{error}; delete or move the file, or pass skip_corrupt_data=True") from None
                warnings.warn(f"skipped a corrupt chunk: {error}")
                self.skipped.append(path)
        self._known.update(path.name for path in paths)  # all read (or skipped): none is read twice
        old = sum(chunk.version == 1 for chunk in chunks)
        if old:
            warnings.warn(
                f"{self.path}: {old} chunk(s) of format 1 (written by an sb3-eil before format 2): they load and "
                "export, but hold only the trained rows, with no episode ids, step indices, rewards, end flags "
                "or final observations (an export writes each as one episode, rewards NaN, its last "
                "observation repeated as the final one)"
            )
        return chunks


def take_lock(path: Path) -> int:
    """Lock a data folder's ``.lock`` (``fcntl.flock``, not blocking) and write this pid in it.

    :param path: the folder
    :return: the lock file's descriptor (closing it releases the lock)
    :raises DataDirError: another process holds it, naming its pid
    """
    fd = os.open(path / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise DataDirError(
            f"{path} is being written by another process (pid {holder}): two writers would lose "
            "episodes. Wait for it to finish, or give this run another data_dir"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    return fd


def release_lock(fd: int) -> None:
    """Release and close a lock :func:`take_lock` took.

    :param fd: the lock file's descriptor
    """
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


def chunk_number(path: Path) -> int:
    """A chunk's number, from its name."""
    return int(path.stem.removeprefix("chunk_"))


def repair_command(path: Path) -> str:
    """The command that rebuilds a data folder's manifest, for messages."""
    return f"sb3-eil data repair {path} --env ENV_ID (the env the rows came from)"


def read_manifest(path: Path) -> dict[str, Any]:
    """A data folder's manifest (format 1 or 2), or a ``DataDirError`` saying what is wrong.

    The error for a manifest that does not read, or for chunks without one, names the repair
    (:func:`repair_manifest`).
    """
    manifest_path = path / "manifest.json"
    if not manifest_path.exists():
        if path.is_dir() and any(CHUNK.fullmatch(p.name) for p in path.iterdir()):
            raise DataDirError(f"{path} holds chunks but no manifest.json: rebuild it with {repair_command(path)}")
        raise DataDirError(f"{path} is not a data folder (no manifest.json): pass the data_dir of a run")
    try:
        manifest = json.loads(manifest_path.read_text())
        if not isinstance(manifest, dict):
            raise ValueError(f"a JSON {type(manifest).__name__}, not an object")
        for key in ("observation_space", "action_space"):
            if key not in manifest:
                raise ValueError(f"no {key}")
    except (OSError, ValueError) as error:
        raise DataDirError(
            f"{manifest_path}: not a readable manifest ({error}); the chunks are not touched: rebuild it from "
            f"them with {repair_command(path)}"
        ) from error
    if manifest.get("format_version") not in (1, FORMAT_VERSION):
        raise DataDirError(
            f"{manifest_path}: format version {manifest.get('format_version')!r}, this sb3-eil reads 1 and "
            f"{FORMAT_VERSION}: use the sb3-eil version that wrote it, or another data_dir"
        )
    return cast("dict[str, Any]", manifest)


def spec_json(spec: EnvSpec | None) -> str | None:
    """An env spec as Gymnasium's JSON, or ``None`` when there is none or it is not JSON.

    A spec is not JSON when its kwargs are objects, or a wrapper has no recorded arguments.
    """
    if spec is None:
        return None
    try:
        return spec.to_json()
    except (ValueError, TypeError, gym_error.Error):
        return None


def read_chunk(
    path: Path, fields: dict[str, tuple[tuple[int, ...], Any]], n_actions: int, version: int = FORMAT_VERSION
) -> dict[str, np.ndarray]:
    """One chunk's rows, or a ``DataDirError`` naming the file and what is wrong with it.

    :param path: the chunk
    :param fields: the fields every chunk has (:func:`row_fields`)
    :param n_actions: actions are in ``[0, n_actions)``
    :param version: the chunk's format: 2 adds the step, episode and final-observation fields
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            rows = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise DataDirError(f"{path}: not a readable chunk ({type(error).__name__}: {error})") from None
    has_masks = "action_masks" in rows
    expected = dict(fields)
    if has_masks:
        expected["action_masks"] = ((n_actions,), np.bool_)
    scalars: dict[str, Any] = {}
    finals: dict[str, tuple[tuple[int, ...], Any]] = {}
    if version >= 2:
        expected |= {name: ((), dtype) for name, dtype in STEP_DTYPES.items()}
        scalars = dict(EPISODE_DTYPES)
        finals = {FINAL + name: fields[name] for name in fields if name not in ROW_DTYPES}
    missing = sorted(set(expected).union(scalars, finals) - set(rows))
    if missing:
        raise DataDirError(f"{path}: missing field(s) {', '.join(missing)}")
    extra = sorted(set(rows) - set(expected).union(scalars, finals))
    if extra:
        raise DataDirError(f"{path}: unknown field(s) {', '.join(extra)}")
    n = len(rows["labels"])
    for name, dtype in scalars.items():
        if rows[name].dtype != np.dtype(dtype) or rows[name].shape != ():
            raise DataDirError(
                f"{path}: field {name} is {rows[name].dtype} {rows[name].shape}, expected one {np.dtype(dtype)}"
            )
    closes = version >= 2 and bool(rows["closed"])
    if n == 0 and not closes:  # a closing chunk may hold no step: all were written before
        raise DataDirError(f"{path}: no rows")
    for name, (shape, dtype) in {**expected, **finals}.items():
        value = rows[name]
        if value.dtype != np.dtype(dtype):
            raise DataDirError(f"{path}: field {name} has dtype {value.dtype}, expected {np.dtype(dtype)}")
        if name in finals:
            if value.shape[1:] != shape or len(value) > int(closes):
                raise DataDirError(
                    f"{path}: field {name} has shape {value.shape}, expected ({int(closes)}, *{shape}) at most"
                )
        elif value.shape != (n, *shape):
            raise DataDirError(f"{path}: field {name} has shape {value.shape}, expected {(n, *shape)}")
    labels = rows["labels"]
    if np.any(labels > 7) or (version == 1 and np.any(labels == 0)):
        which = "a non-zero" if version == 1 else "0 (not trained on) or a"
        raise DataDirError(
            f"{path}: labels out of range (each is {which} combination of GOOD=1, BAD=2, INTERVENTION=4)"
        )
    for name in ("actions", "learner_actions", "expert_actions"):
        if np.any((rows[name] < 0) | (rows[name] >= n_actions)):
            raise DataDirError(f"{path}: field {name} holds actions outside [0, {n_actions})")
    if np.any(rows["iterations"] < 0):
        raise DataDirError(f"{path}: negative iteration numbers")
    if version >= 2 and (np.any(rows["steps"] < 0) or rows["episode"] < 0):
        raise DataDirError(f"{path}: negative step or episode numbers")
    return rows


class Repair(NamedTuple):
    """What :func:`repair_manifest` did.

    It gives the chunks that read, those that do not, and where the unreadable manifest was kept
    (``None`` when there was none).
    """

    chunks: int
    corrupt: list[str]
    kept: Path | None


def repair_manifest(
    path: str | os.PathLike,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    env_spec: EnvSpec | None = None,
    algorithm: str = "unknown",
) -> Repair:
    """Rebuild a data folder's manifest from its chunks and its env's spaces, holding the folder's lock.

    ``sb3-eil data repair DIR --env ID`` calls it. The chunks cannot give the spaces: they come
    from the env, and every chunk is checked against them. When none reads, nothing is written:
    the spaces are another env's. Chunks of format 1 (no episode fields) must all be numbered
    below those of format 2, as in a folder moved on from format 1. The manifest that does not
    read is kept beside, as ``manifest.json.garbled`` (``.1``, ``.2``, ... when taken).

    :param path: the data folder
    :param observation_space: the env's observation space (the rows')
    :param action_space: the env's action space
    :param env_spec: the env's spec, recorded (an export names it)
    :param algorithm: recorded as the algorithm that wrote the folder
    :raises DataDirError: the manifest reads (nothing to repair), another process writes the
        folder, or no chunk is of these spaces
    """
    folder = Path(path)
    manifest_path = folder / "manifest.json"
    if not folder.is_dir():
        raise DataDirError(f"{folder} is not a folder: pass the data_dir of a run")
    fd = take_lock(folder)
    try:
        if manifest_path.exists():
            try:
                read_manifest(folder)
            except DataDirError:
                pass
            else:
                raise DataDirError(f"{manifest_path} reads: nothing to repair")
        numbered = sorted((chunk_number(p), p) for p in folder.iterdir() if CHUNK.fullmatch(p.name))
        names = {number: _fields_of(chunk) for number, chunk in numbered}  # None: does not read
        format_1 = [number for number, found in names.items() if found is not None and "episode" not in found]
        format_2 = [number for number, found in names.items() if found is not None and "episode" in found]
        below = max(format_1) + 1 if format_1 else 0
        if format_2 and format_1 and min(format_2) < below:
            raise DataDirError(
                f"{folder}: chunks of format 1 (chunk {max(format_1)}) come after chunks of format 2 (chunk "
                f"{min(format_2)}): no sb3-eil writes them so; move the later ones out, then repair"
            )
        fields, n_actions = row_fields(observation_space), int(getattr(action_space, "n", 0))
        corrupt = {}
        for number, chunk in numbered:
            try:
                read_chunk(chunk, fields, n_actions, 1 if number < below else FORMAT_VERSION)
            except DataDirError as error:
                corrupt[chunk.name] = str(error)
        if numbered and len(corrupt) == len(numbered):
            first = next(iter(corrupt.values()))
            raise DataDirError(
                f"{folder}: no chunk is of these spaces (observations {observation_space}, actions {action_space}), "
                f"e.g. {first}: pass the env the rows came from"
            )
        described = {
            "observation_space": describe_space(observation_space),
            "action_space": describe_space(action_space),
        }
        manifest: dict[str, Any] = {"format_version": FORMAT_VERSION, **described, "algorithm": algorithm}
        manifest["env_spec"] = spec_json(env_spec)
        if below:
            manifest["format_1_chunks_below"] = below
        kept = None
        if manifest_path.exists():
            kept = next(
                candidate
                for k in itertools.count()
                if not (candidate := folder / ("manifest.json.garbled" + (f".{k}" if k else ""))).exists()
            )
            os.rename(manifest_path, kept)
        write_json(manifest_path, manifest)
        return Repair(len(numbered) - len(corrupt), sorted(corrupt.values()), kept)
    finally:
        release_lock(fd)


def _fields_of(path: Path) -> list[str] | None:
    """The field names of an ``.npz`` chunk (``None`` when it does not read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return list(data.files)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None
