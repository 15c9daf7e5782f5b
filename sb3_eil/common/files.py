"""Files that a crash never leaves half written.

``atomic_write`` replaces a file through a temporary file and a rename (models, saved buffers,
manifests); ``write_new_file`` links a temporary file into place under a name that is not taken
(the data folder's chunks: nothing is ever overwritten). Both give the file the folder's usual
permissions (``0o666`` less the umask) rather than ``mkstemp``'s private ``0o600``.
"""

from __future__ import annotations

import io
import os
import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_temporary(folder: Path, write: Callable[[io.BufferedWriter], Any]) -> str:
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".sb3_eil.", suffix=".tmp")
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
    """Whether ``path`` is one of these temporary files (left behind by a killed writer)."""
    return path.name.startswith(".sb3_eil.") and path.name.endswith(".tmp")


def atomic_write(path: str | os.PathLike, write: Callable[[io.BufferedWriter], Any]) -> Path:
    """Write ``path`` through a temporary file renamed over it: the old file or the new one, never half.

    :param path: the file
    :param write: writes the contents to a binary file object
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _write_temporary(target.parent, write)
    try:
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return target


def write_new_file(folder: Path, name_for: Callable[[int], str], write: Callable[[io.BufferedWriter], Any]) -> Path:
    """Write a new file named ``name_for(k)`` for the first ``k >= 0`` whose name is free.

    ``os.link`` never replaces a file, so two writers can never overwrite each other's file.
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
    """Pickle ``obj`` to ``path`` atomically (``.pkl`` added when it has no suffix, as SB3 does)."""
    target = Path(path)
    if not target.suffix:
        target = target.with_suffix(".pkl")
    return atomic_write(target, lambda f: pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL))
