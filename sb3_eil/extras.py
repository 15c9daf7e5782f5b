"""The optional dependencies (pyproject extras) and what a command says when one is missing.

The core (the algorithms, ``sb3-eil demo | train | enjoy``) needs none of them. The ``zoo`` extra
(rl_zoo3, which brings Optuna and the Hugging Face integration ``huggingface_sb3``) serves
``python -m sb3_eil.zoo`` and ``sb3-eil train-expert``; rl_zoo3 is imported only inside those.
"""

from __future__ import annotations

import importlib
import sys

#: How to install the zoo extra.
ZOO_INSTALL = "pip install 'sb3-eil[zoo]'"
#: What the zoo commands import: rl_zoo3's training entry pulls in Optuna and huggingface_sb3.
ZOO_MODULES = ("rl_zoo3.train", "huggingface_sb3")


def require_zoo(prog: str) -> None:
    """Exit with status 2 and a one-line message naming the install command when the zoo extra is missing.

    :param prog: the command, as its messages start (e.g. ``sb3-eil train-expert``)
    """
    for name in ZOO_MODULES:
        try:
            importlib.import_module(name)
        except ImportError as error:
            sys.stderr.write(f"{prog}: error: {error}: this command runs rl_zoo3, the zoo extra: {ZOO_INSTALL}\n")
            raise SystemExit(2) from None
