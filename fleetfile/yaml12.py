"""YAML as Crazyswarm2 reads it.

Crazyswarm2's launch file reads crazyflies.yaml with PyYAML (YAML 1.1), and launch_ros dumps the
result into a parameter file that ROS 2's parser (rcl_yaml_param_parser: strtoll, strtod) reads
again: a plain `1e-3`, a string to PyYAML, arrives as the double 0.001. Its chooser reads the file
with ruamel.yaml (YAML 1.2). We keep PyYAML's resolvers and add YAML 1.2's core-schema numbers
(YAML 1.2.2, 10.3.2) where YAML 1.1 leaves a string: an exponent without a dot or without a sign
(1e-3, 1.5e3), a signed leading dot (-.5), 0o octal, and decimals with a leading zero (09 = 9).
0x hex, +1 and .5 are numbers in both.

PyYAML comes with the ``deploy`` extra, so it is imported where a YAML file is read.
"""

from __future__ import annotations

import functools
import re
from typing import Any

_YAML12_INT = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_YAML12_FLOAT = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
_YAML12_INT_TAG = "tag:informed-br,2025:yaml12-int"


def _yaml12_int(value: str) -> int:
    if value.startswith("0o"):
        return int(value[2:], 8)
    if value.startswith("0x"):
        return int(value[2:], 16)
    return int(value, 10)


@functools.cache
def _loader() -> type:
    import yaml  # the deploy extra

    class Crazyswarm2Loader(yaml.SafeLoader):
        """PyYAML's SafeLoader with YAML 1.2 core-schema numbers added (see `load_yaml`)."""

    # Appended after PyYAML's own resolvers, so they only decide what YAML 1.1 leaves a string.
    Crazyswarm2Loader.add_implicit_resolver(_YAML12_INT_TAG, _YAML12_INT, list("-+0123456789"))
    Crazyswarm2Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+.0123456789")
    )
    Crazyswarm2Loader.add_constructor(
        _YAML12_INT_TAG, lambda loader, node: _yaml12_int(loader.construct_scalar(node))
    )
    return Crazyswarm2Loader


def load_yaml(text: str) -> Any:
    """Parse YAML with numbers as Crazyswarm2's tools end up reading them: PyYAML's safe YAML
    1.1, plus YAML 1.2 core-schema numbers where 1.1 gives a string (``1e-3``, ``1.5e3``, ``-.5``,
    ``0o17``). Booleans and everything else stay PyYAML's. Raises ``yaml.YAMLError``."""
    import yaml  # the deploy extra

    return yaml.load(text, Loader=_loader())  # a SafeLoader subclass: safe
