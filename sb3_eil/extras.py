"""The optional dependencies (pyproject extras), and what a command says when one is missing.

The core (the algorithms, ``sb3-eil demo | train | enjoy``) needs none of them. The ``zoo`` extra
(rl_zoo3, with Optuna and ``huggingface_sb3``) serves ``python -m sb3_eil.zoo`` and
``sb3-eil train-expert``. Only these import rl_zoo3. It evaluates strings in the files it reads.
So they hand it only the files the package ships, unless given ``--trust-config``
(:func:`is_shipped_config`).
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from typing import NoReturn

#: How to install the zoo extra.
ZOO_INSTALL = "pip install 'sb3-eil[zoo]'"
#: What the zoo commands import: rl_zoo3's training entry pulls in Optuna and huggingface_sb3.
ZOO_MODULES = ("rl_zoo3.train", "huggingface_sb3")


def require_zoo(prog: str) -> None:
    """Exit with status 2 when the zoo extra is missing, naming the install command.

    :param prog: the command, as its messages start (e.g. ``sb3-eil train-expert``)
    """
    for name in ZOO_MODULES:
        try:
            importlib.import_module(name)
        except ImportError as error:
            sys.stderr.write(f"{prog}: error: {error}: this command runs rl_zoo3, the zoo extra: {ZOO_INSTALL}\n")
            raise SystemExit(2) from None


#: The flag that lets rl_zoo3 read a config file that is not one the package ships.
TRUST_CONFIG = "--trust-config"


def is_shipped_config(path: str | os.PathLike) -> bool:
    """Whether ``path`` is one of the hyperparameter files shipped in ``sb3_eil/zoo_configs``.

    :param path: a file name as given on a command line
    """
    from sb3_eil.config import CONFIG_DIR

    resolved = Path(path).resolve()
    return resolved.is_file() and resolved.parent == CONFIG_DIR.resolve()


def refuse_untrusted_config(prog: str, what: str, instead: str) -> NoReturn:
    """Exit with status 2 for a file the package does not ship: rl_zoo3 would evaluate its strings.

    :param prog: the command, as its messages start
    :param what: the file and what rl_zoo3 does with it
    :param instead: the safe command to use instead, for the message
    """
    sys.stderr.write(
        f"{prog}: error: {what}, so a file can run code: pass {TRUST_CONFIG} if you made it or trust who did "
        f"({instead})\n"
    )
    raise SystemExit(2)


def refuse_unshipped_config(prog: str, conf: str | os.PathLike) -> None:
    """Exit with status 2 unless ``conf`` is a hyperparameter file the package ships.

    :param prog: the command, as its messages start
    :param conf: the file given on the command line
    """
    if not is_shipped_config(conf):
        refuse_untrusted_config(prog, f"{conf} is not a file sb3_eil ships, and {ZOO_EVALUATES}", SAFE_TRAIN)


#: What rl_zoo3 does with a hyperparameter file, for :func:`refuse_untrusted_config`.
ZOO_EVALUATES = (
    "rl_zoo3 evaluates the strings of a hyperparameter file (policy_kwargs, replay_buffer_kwargs, "
    "monitor_kwargs, normalize, ...) as Python and runs a .py one"
)
#: What the message of :func:`refuse_untrusted_config` offers instead of a hyperparameter file.
SAFE_TRAIN = "sb3-eil train reads hyperparameter files safely"
