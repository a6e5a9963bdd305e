"""Validated reading of TOML tables: every refusal names the key, the value and the rule.

`Table` wraps one parsed TOML table with its dotted name, so errors read
``cameras[1].fovy_deg = -5 is not allowed: a number in [5, 120]``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from eyefuse.errors import ConfigError

__all__ = ["Table", "read_toml"]


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file.

    Raises:
        ConfigError: the file is missing or not valid TOML.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError("config", str(path), "an existing TOML file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", str(path), f"valid TOML ({exc})") from exc


class Table:
    """One TOML table, read key by key with checks.

    Args:
        name: dotted name used in messages ("" for the top level).
        data: the parsed table.
        allowed: the keys this table may hold; any other key is refused at once.
    """

    def __init__(self, name: str, data: object, allowed: Sequence[str]) -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(name or "config", data, "a TOML table")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ConfigError(
                self._join(name, unknown[0]),
                data[unknown[0]],
                f"a known key; allowed keys are {', '.join(sorted(allowed))}",
            )
        self.name = name
        self.data: Mapping[str, Any] = data

    @staticmethod
    def _join(name: str, key: str) -> str:
        return f"{name}.{key}" if name else key

    def key(self, key: str) -> str:
        """The dotted name of `key` in this table."""
        return self._join(self.name, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def number(self, key: str, default: float, lo: float, hi: float) -> float:
        """A finite number in [lo, hi]."""
        value = self.data.get(key, default)
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or not lo <= value <= hi:
            raise ConfigError(self.key(key), value, f"a number in [{lo:g}, {hi:g}]")
        return float(value)

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        """An integer in [lo, hi]."""
        value = self.data.get(key, default)
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ConfigError(self.key(key), value, f"an integer in [{lo}, {hi}]")
        return int(value)

    def vector(
        self, key: str, default: Sequence[float], lo: float, hi: float
    ) -> tuple[float, float, float]:
        """Three finite numbers, each in [lo, hi]."""
        value = self.data.get(key, default)
        rule = f"a list of 3 numbers, each in [{lo:g}, {hi:g}]"
        if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
            raise ConfigError(self.key(key), value, rule)
        for v in value:
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            if not ok or not math.isfinite(v) or not lo <= v <= hi:
                raise ConfigError(self.key(key), value, rule)
        return (float(value[0]), float(value[1]), float(value[2]))

    def choice(self, key: str, default: str, allowed: Sequence[str]) -> str:
        """One of the strings in `allowed`."""
        value = self.data.get(key, default)
        if value not in allowed:
            raise ConfigError(self.key(key), value, f"one of {', '.join(allowed)}")
        return str(value)

    def string(self, key: str, default: str) -> str:
        """Any string."""
        value = self.data.get(key, default)
        if not isinstance(value, str):
            raise ConfigError(self.key(key), value, "a string")
        return value

    def table(self, key: str, allowed: Sequence[str]) -> Table:
        """A sub-table (empty if absent)."""
        return Table(self.key(key), self.data.get(key, {}), allowed)

    def tables(self, key: str, allowed: Sequence[str], lo: int, hi: int) -> list[Table]:
        """An array of tables with between lo and hi entries (empty list if absent)."""
        if key not in self.data:
            return []
        value = self.data[key]
        if not isinstance(value, list) or not lo <= len(value) <= hi:
            raise ConfigError(self.key(key), value, f"an array of {lo} to {hi} tables")
        return [Table(f"{self.key(key)}[{i}]", v, allowed) for i, v in enumerate(value)]
