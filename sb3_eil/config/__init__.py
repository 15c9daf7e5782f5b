"""Configs: the YAML reader, its value rules, the allow-list of object names, the env factory.

- :mod:`~sb3_eil.config.reader` reads a hyperparameter file safely and checks an entry.
- :mod:`~sb3_eil.config.rules` holds the rules of the values, as YAML reads them.
- :mod:`~sb3_eil.config.names` says what a name may resolve to (standard library only).
- :mod:`~sb3_eil.config.factory` builds the ``InterventionWrapper`` a config names
  (``sb3_eil.wrappers.intervention_wrapper``).

The reader's names are imported on first access, so the tasks import the allow-list without
loading YAML or SB3.
"""

from typing import TYPE_CHECKING

from sb3_eil.config.names import (
    FACTORIES,
    KINDS,
    NESTED,
    ConfigError,
    import_object,
    register_factory,
    resolve_name,
)
from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.config.reader import (
        CONFIG_DIR,
        RUN_KEYS,
        Named,
        Origins,
        RunConfig,
        load_yaml,
        make_callbacks,
        named_objects,
        override,
        parse_overrides,
        parse_yaml,
        prepare,
        read_entry,
        read_yaml,
        valid_keys,
        wrapper_chain,
    )

__all__ = [
    "CONFIG_DIR",
    "FACTORIES",
    "KINDS",
    "NESTED",
    "RUN_KEYS",
    "ConfigError",
    "Named",
    "Origins",
    "RunConfig",
    "import_object",
    "load_yaml",
    "make_callbacks",
    "named_objects",
    "override",
    "parse_overrides",
    "parse_yaml",
    "prepare",
    "read_entry",
    "read_yaml",
    "register_factory",
    "resolve_name",
    "valid_keys",
    "wrapper_chain",
]

# the reader needs YAML and SB3: imported on first access of one of its names
_READER = (
    "CONFIG_DIR",
    "RUN_KEYS",
    "Named",
    "Origins",
    "RunConfig",
    "load_yaml",
    "make_callbacks",
    "named_objects",
    "override",
    "parse_overrides",
    "parse_yaml",
    "prepare",
    "read_entry",
    "read_yaml",
    "valid_keys",
    "wrapper_chain",
)
__getattr__, __dir__ = lazy_attributes(__name__, dict.fromkeys(_READER, "sb3_eil.config.reader"))
