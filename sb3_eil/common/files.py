"""Files that a crash never leaves half written.

:func:`atomic_write` replaces a file through a temporary file and a rename. Models, saved
buffers and manifests use it. :func:`write_new_file` links a temporary file into place under a
name that is not taken. The data folder's chunks use it, so nothing is ever overwritten. Both
give the file the folder's usual permissions (``0o666`` less the umask), not ``mkstemp``'s
private ``0o600``.

A temporary file is named ``.sb3_eil.<pid>.<host>.<random>.tmp``. So a killed writer's file can
be told from one being written. :func:`is_stale` is true only when its process is gone (on this
host) or it is older than :data:`STALE_AFTER`. ``atomic_write`` removes the stale files of its
folder before writing, since a killed save leaves a file as large as the model. The data
folder's writer removes those of its own folder.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: A temporary file older than this (seconds since it was last written) is stale whoever wrote it.
STALE_AFTER = 3600.0
PREFIX, SUFFIX = ".sb3_eil.", ".tmp"


def host_tag() -> str:
    """This host's name as temporary file names hold it: letters, digits and ``-``."""
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_temporary(folder: Path, write: Callable[[io.BufferedWriter], Any]) -> str:
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f"{PREFIX}{os.getpid()}.{host_tag()}.", suffix=SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return tmp


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is one of these temporary files: being written, or left by a killed writer.

    :param path: a file
    """
    return path.name.startswith(PREFIX) and path.name.endswith(SUFFIX)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def is_stale(path: Path, now: float | None = None) -> bool:
    """Whether ``path`` is a temporary file left by a killed writer.

    That is, its pid (written on this host) is not running, or it was last written more than
    :data:`STALE_AFTER` seconds ago. A name without pid and host, an older sb3-eil's, is stale
    only by age.

    :param path: a file
    :param now: the current time (default: ``time.time()``)
    """
    if not is_temporary(path):
        return False
    try:
        age = (time.time() if now is None else now) - path.stat().st_mtime
    except FileNotFoundError:
        return False
    if age > STALE_AFTER:
        return True
    pid, _, rest = path.name[len(PREFIX) : -len(SUFFIX)].partition(".")
    host = rest.rpartition(".")[0]
    return pid.isdigit() and host == host_tag() and not _alive(int(pid))


def remove_stale(folder: Path) -> None:
    """Remove the stale temporary files and folders of ``folder`` (:func:`is_stale`).

    :param folder: the folder
    """
    try:
        paths = list(folder.iterdir())
    except OSError:
        return
    for path in paths:
        if is_stale(path):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)


def temporary_folder(parent: Path) -> Path:
    """A new temporary folder in ``parent``, where a result is built before it is renamed into place.

    It is named as the temporary files are, so :func:`is_stale` knows it.

    :param parent: the folder to make it in
    """
    parent.mkdir(parents=True, exist_ok=True)
    remove_stale(parent)
    return Path(tempfile.mkdtemp(dir=parent, prefix=f"{PREFIX}{os.getpid()}.{host_tag()}.", suffix=SUFFIX))


def atomic_write(path: str | os.PathLike, write: Callable[[io.BufferedWriter], Any]) -> Path:
    """Write ``path`` through a temporary file renamed over it: the old file or the new one, never half.

    Stale temporary files in the folder (:func:`is_stale`: a killed save's) are removed first.

    :param path: the file
    :param write: writes the contents to a binary file object
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target.parent)
    tmp = _write_temporary(target.parent, write)
    try:
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return target


def write_json(path: str | os.PathLike, data: Any, indent: int | None = 2, sort_keys: bool = False) -> Path:
    """Write ``data`` as JSON through :func:`atomic_write`.

    :param path: the file
    :param data: the JSON-able data (NaN and infinities as Python's ``json`` writes them)
    :param indent: spaces per level (``None``: all on one line)
    :param sort_keys: sort the keys of every object
    """
    text = json.dumps(data, indent=indent, sort_keys=sort_keys).encode()
    return atomic_write(path, lambda f: f.write(text))


def write_new_file(folder: Path, name_for: Callable[[int], str], write: Callable[[io.BufferedWriter], Any]) -> Path:
    """Write a new file named ``name_for(k)`` for the first ``k >= 0`` whose name is free.

    ``os.link`` never replaces a file, so two writers can never overwrite each other's file.

    :param folder: the folder
    :param name_for: the file name of each ``k``
    :param write: writes the contents to a binary file object
    """
    tmp = _write_temporary(folder, write)
    try:
        k = 0
        while True:
            target = folder / name_for(k)
            try:
                os.link(tmp, target)
                return target
            except FileExistsError:
                k += 1
    finally:
        Path(tmp).unlink(missing_ok=True)


def atomic_pickle(obj: Any, path: str | os.PathLike) -> Path:
    """Pickle ``obj`` to ``path`` atomically, adding ``.pkl`` when it has no suffix (as SB3 does).

    :param obj: the object
    :param path: the file
    """
    target = Path(path)
    if not target.suffix:
        target = target.with_suffix(".pkl")
    return atomic_write(target, lambda f: pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL))
