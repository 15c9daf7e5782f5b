"""Unpickling through an allow-list: what Stable-Baselines3 and sb3_eil save, and nothing that runs code.

A model zip, a replay buffer ``.pkl`` and a policy ``.pth`` hold pickles. A pickle can call any
importable function when it is loaded, so a crafted file can run a shell command. Every load of
this package goes through :class:`RestrictedUnpickler`, whose ``find_class`` hands out only these:

- data types of the standard library (``int``, ``dict``, ``collections.OrderedDict``, ...) and
  the helpers pickle itself uses (``copyreg``'s reconstructors, ``_codecs.encode``);
- numpy arrays, dtypes and scalars, and numpy's random generators (a space's ``np_random``);
- torch tensors, devices and dtypes;
- the classes of the :data:`FAMILIES`: torch's layers and optimizers, Gymnasium's spaces, and
  the policies, features extractors and replay buffers of SB3, sb3-contrib and sb3_eil;
- SB3's schedules and ``TrainFreq``, and the sb3_eil records a buffer holds (:data:`ALLOWED`).

A module is imported only from one of :data:`PACKAGES`, so a pickle that names a module in the
working folder imports nothing. ``getattr``, which protocol 2 uses for a method of a class,
returns only attributes on the allow-list. Anything else raises :class:`UnsafePickleError`,
naming the object and the fix.

SB3's ``load`` and ``load_replay_buffer`` unpickle in ``stable_baselines3.common.save_util``.
Its ``cloudpickle`` and ``pickle`` are replaced there, once, by stand-ins that use the allow-list
only inside :func:`unpickling`. So a user's ``PPO.load`` behaves as SB3's own. ``QPolicy.load``
gives this module to ``th.load`` as its ``pickle_module``.

``trust=True`` (``--trust`` on the command line) loads a file with plain pickle, as SB3 does. It
is for files you made, or got from someone you trust. A load inside a trusted one is trusted too
(an expert zip that a model names). The DQN experts shipped with the package are pinned by their
SHA-256 and need no flag (:mod:`sb3_eil.experts.shipped`).

This module imports only the standard library. It names the families' base classes as strings,
and imports them when it checks an object of their packages.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
import importlib
import io
import os
import pickle
from collections.abc import Iterator
from typing import IO, Any

#: Top-level packages whose modules a pickle may name (installed libraries, never the working folder).
PACKAGES = (
    "builtins",
    "copyreg",
    "_codecs",
    "collections",
    "numpy",
    "torch",
    "gymnasium",
    "stable_baselines3",
    "sb3_contrib",
    "sb3_eil",
)

_NUMPY_CORE = ("numpy._core", "numpy.core")  # numpy 2's name, and numpy 1's (older files)

#: Objects allowed by name, ``(module, qualified name)``.
ALLOWED: frozenset[tuple[str, str]] = frozenset(
    {
        *(
            ("builtins", name)
            for name in (
                "bool", "int", "float", "complex", "str", "bytes", "bytearray", "list", "tuple", "dict",
                "set", "frozenset", "slice", "range", "object",
            )
        ),
        ("copyreg", "_reconstructor"),
        ("copyreg", "__newobj__"),
        ("copyreg", "__newobj_ex__"),
        ("_codecs", "encode"),  # bytes in protocol 2 pickles (torch's)
        ("collections", "OrderedDict"),
        ("collections", "deque"),
        ("collections", "defaultdict"),
        ("collections", "Counter"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        *((f"{core}.multiarray", name) for core in _NUMPY_CORE for name in ("_reconstruct", "scalar")),
        *((f"{core}.numeric", "_frombuffer") for core in _NUMPY_CORE),
        ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pickle", "__randomstate_ctor"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy.random._generator", "Generator"),
        ("numpy.random.mtrand", "RandomState"),
        *(
            (f"numpy.random.{module}", name)
            for module, name in (
                ("_pcg64", "PCG64"), ("_pcg64", "PCG64DXSM"), ("_mt19937", "MT19937"), ("_philox", "Philox"),
                ("_sfc64", "SFC64"),
            )
        ),
        ("torch", "device"),
        ("torch", "Size"),
        ("torch._utils", "_rebuild_tensor_v2"),
        ("torch._utils", "_rebuild_parameter"),
        ("torch._utils", "_rebuild_parameter_with_state"),
        ("stable_baselines3.common.utils", "FloatSchedule"),
        ("stable_baselines3.common.utils", "ConstantSchedule"),
        ("stable_baselines3.common.utils", "LinearSchedule"),
        ("stable_baselines3.common.type_aliases", "TrainFreq"),
        ("stable_baselines3.common.type_aliases", "TrainFrequencyUnit"),
        ("stable_baselines3.common.policies", "BasePolicy._dummy_schedule"),
        ("sb3_eil.common.buffers", "IterationStats"),
    }
)  # fmt: skip

_SB3_PACKAGES = ("stable_baselines3", "sb3_contrib", "sb3_eil")

#: Classes allowed by family: ``(base class as "module:attr", packages its subclasses may come from)``.
FAMILIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("stable_baselines3.common.policies:BasePolicy", _SB3_PACKAGES),
    ("stable_baselines3.common.torch_layers:BaseFeaturesExtractor", _SB3_PACKAGES),
    ("stable_baselines3.common.buffers:BaseBuffer", _SB3_PACKAGES),
    ("gymnasium.spaces:Space", ("gymnasium.spaces",)),
    ("torch.nn:Module", ("torch.nn.modules",)),
    ("torch.optim:Optimizer", ("torch.optim",)),
    ("numpy:generic", ("numpy",)),  # numpy's scalar types
    ("numpy:dtype", ("numpy",)),  # numpy 2's dtype classes (numpy.dtypes.Float32DType)
)

#: Objects of these types are allowed from the ``torch`` module itself (``torch.float32``, ...).
TORCH_CONSTANTS = ("dtype", "layout", "memory_format")


#: A file being loaded: a path, or a file object (SB3 accepts both).
Source = str | os.PathLike | IO[bytes] | io.IOBase | None


class UnsafePickleError(pickle.UnpicklingError):
    """A file holds a pickled object outside the allow-list (see the module docstring)."""


@dataclasses.dataclass(frozen=True)
class _Load:
    source: str
    trust: bool


_LOADING: contextvars.ContextVar[_Load | None] = contextvars.ContextVar("sb3_eil_loading", default=None)


def _within(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _resolve(module: str, qualname: str) -> Any:
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _named(name: str) -> Any:
    module, _, qualname = name.partition(":")
    return _resolve(module, qualname)


def is_allowed(module: str, qualname: str, obj: Any) -> bool:
    """Whether the object ``obj``, found as ``module.qualname``, is on the allow-list.

    :param module: the module a pickle names
    :param qualname: the (possibly dotted) name in it
    :param obj: the object found there
    """
    if (module, qualname) in ALLOWED:
        return True
    if module == "torch" and type(obj).__name__ in TORCH_CONSTANTS and type(obj).__module__ == "torch":
        return True
    if not isinstance(obj, type):
        return False
    return any(_within(obj.__module__, packages) and issubclass(obj, _named(base)) for base, packages in FAMILIES)


def _refusal(source: str, what: str) -> UnsafePickleError:
    by_value = (
        " (code pickled by value, such as a lambda learning_rate: SB3's custom_objects can replace it instead)"
        if what.startswith("cloudpickle.")
        else ""
    )
    return UnsafePickleError(
        f"{source} holds a pickled {what}{by_value}, outside the allow-list of the objects Stable-Baselines3 and "
        "sb3_eil save (sb3_eil.safe_load); a pickle in a file can run code when it is loaded, so none of it was "
        "run. If you made this file, or trust who did, load it with trust=True (on the command line: --trust)"
    )


def _source() -> str:
    load = _LOADING.get()
    return load.source if load is not None else "the file"


class RestrictedUnpickler(pickle.Unpickler):
    """A ``pickle.Unpickler`` whose ``find_class`` hands out only allowed objects (:func:`is_allowed`).

    It takes ``pickle.Unpickler``'s arguments, so ``th.load(..., pickle_module=sb3_eil.safe_load)``
    subclasses it as it does the ``pickle`` module's.
    """

    def find_class(self, module: str, name: str) -> Any:
        module = {"__builtin__": "builtins", "copy_reg": "copyreg"}.get(module, module)
        if module == "builtins" and name == "getattr":
            return _checked_getattr
        if not _within(module, PACKAGES):
            raise _refusal(_source(), f"{module}.{name}")
        obj = _resolve(module, name)
        if not is_allowed(module, name, obj):
            raise _refusal(_source(), f"{module}.{name}")
        return obj


def _checked_getattr(obj: Any, name: str) -> Any:
    """``getattr`` as protocol 2 pickles use it (a method of a class): only an allowed attribute."""
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str) or (module, f"{qualname}.{name}") not in ALLOWED:
        raise _refusal(_source(), f"getattr({obj!r}, {name!r})")
    return getattr(obj, name)


#: ``pickle_module`` protocol: what ``th.load`` calls on this module.
Unpickler = RestrictedUnpickler


def load(file: IO[bytes], **kwargs: Any) -> Any:
    """``pickle.load`` through the allow-list.

    :param file: a binary file
    :param kwargs: ``pickle.Unpickler``'s keyword arguments
    """
    return RestrictedUnpickler(file, **kwargs).load()


def loads(data: bytes, **kwargs: Any) -> Any:
    """``pickle.loads`` through the allow-list.

    :param data: the pickle
    :param kwargs: ``pickle.Unpickler``'s keyword arguments
    """
    return load(io.BytesIO(data), **kwargs)


class _Loader:
    """A stand-in for a pickle module (``pickle``, ``cloudpickle``) inside SB3's ``save_util``.

    Its loads go through the allow-list inside an untrusted :func:`unpickling`. Its other
    attributes (``dumps``, ``dump``) are the original's.

    :param original: the module it stands in for
    """

    def __init__(self, original: Any) -> None:
        self.original = original

    def __getattr__(self, name: str) -> Any:
        return getattr(self.original, name)

    def loads(self, data: bytes, **kwargs: Any) -> Any:
        current = _LOADING.get()
        return self.original.loads(data, **kwargs) if current is None or current.trust else loads(data, **kwargs)

    def load(self, file: IO[bytes], **kwargs: Any) -> Any:
        current = _LOADING.get()
        return self.original.load(file, **kwargs) if current is None or current.trust else load(file, **kwargs)


def _install() -> None:
    """Put the stand-ins into SB3's ``save_util``, once."""
    from stable_baselines3.common import save_util

    for name in ("cloudpickle", "pickle"):
        if not isinstance(getattr(save_util, name), _Loader):
            setattr(save_util, name, _Loader(getattr(save_util, name)))


def describe(source: Source) -> str:
    """How a message names a file: its path, or a file object's name.

    :param source: the file being loaded
    """
    if source is None:
        return "the file"
    if isinstance(source, str | os.PathLike):
        return os.fspath(source)
    return str(getattr(source, "name", "the file object"))


@contextlib.contextmanager
def unpickling(source: Source, trust: bool = False) -> Iterator[None]:
    """While active, SB3's loads in this context unpickle through the allow-list (unless trusted).

    A load inside a trusted one is trusted too (an expert zip that a trusted model names).

    :param source: the file being loaded, named in refusals
    :param trust: unpickle as SB3 does, with plain pickle (for files you made or trust)
    """
    _install()
    outer = _LOADING.get()
    token = _LOADING.set(_Load(describe(source), trust or (outer is not None and outer.trust)))
    try:
        yield
    finally:
        _LOADING.reset(token)


@contextlib.contextmanager
def trusting() -> Iterator[None]:
    """Every load of this package in this context is trusted (``--trust`` on the command line)."""
    with unpickling(None, trust=True):
        yield


def trusted() -> bool:
    """Whether loads in the current context are trusted (inside ``trusting()`` or a trusted load)."""
    current = _LOADING.get()
    return current is not None and current.trust


def sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, in hex.

    :param path: the file
    """
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 16), b""):
            digest.update(block)
    return digest.hexdigest()
