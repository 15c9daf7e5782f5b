"""Lazy module attributes (PEP 562): a package names what it offers, and imports it when first used.

So ``import sb3_eil`` costs only what it uses. The algorithms (torch, SB3), for example, are
imported on the first access of ``sb3_eil.EIL``. This module imports nothing of the package, so
any module of the package may use it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(
    package: str, attributes: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``, each of ``attributes`` imported on first access.

    Use as ``__getattr__, __dir__ = lazy_attributes(__name__, {"EIL": "sb3_eil.eil"})``. List the
    names in ``__all__``, and import them under ``if TYPE_CHECKING:`` for type checkers. A name,
    once imported, is set on the package, so later accesses are plain lookups.

    :param package: the module's ``__name__``
    :param attributes: attribute name -> the module that defines it, or ``"module:name"`` where
        the module calls it otherwise
    """

    def __getattr__(name: str) -> Any:
        if name not in attributes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, _, defined_as = attributes[name].partition(":")
        value = getattr(importlib.import_module(module), defined_as or name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *attributes})

    return __getattr__, __dir__
