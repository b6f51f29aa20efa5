"""The checks every Crazyswarm2 file shares: a table where one belongs, the shape of a section
we accept without using, and a number that is one (not a bool)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

ANY = "*"  # in a shape: any key name


def is_number(x: Any) -> bool:
    """An int or a float, not a bool (YAML's and TOML's ``true`` is an int to Python)."""
    return isinstance(x, int | float) and not isinstance(x, bool)


def is_finite(x: Any) -> bool:
    """A number (`is_number`) that is neither infinite nor NaN."""
    return is_number(x) and math.isfinite(x)


@dataclass(frozen=True)
class Checker:
    """Raises ``error`` naming ``source`` and the dotted key, for one file.

    ``note`` goes before the list of expected keys of an unknown key's message (a fleet file
    says there that neither Crazyswarm2 nor we define the key).
    """

    source: str
    error: type[ValueError]
    note: str = ""

    def fail(self, where: str, what: str) -> ValueError:
        """The error for ``where`` (a dotted key), saying ``what``."""
        return self.error(f"{self.source}: {where}: {what}")

    def unknown(self, where: str, known: Iterable[str]) -> ValueError:
        """The error for an unknown key ``where``, listing the ``known`` ones."""
        return self.fail(where, f"unknown key ({self.note}expected one of {', '.join(known)})")

    def table(self, where: str, value: Any) -> dict[str, Any]:
        """``value`` as a table (None: an empty one)."""
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {value!r}")
        return value

    def shape(self, where: str, value: Any, shape: dict | None) -> None:
        """Check that ``value`` has ``shape``: a dict of the keys allowed below it (`ANY`: any
        name) with their own shapes, or None (any value)."""
        if shape is None or value is None:
            return
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {value!r}")
        for key, sub in value.items():
            if key in shape or ANY in shape:
                self.shape(f"{where}.{key}", sub, shape.get(key, shape.get(ANY)))
            else:
                raise self.unknown(f"{where}.{key}", [k for k in shape if k != ANY])
