"""How a scene setting is declared once and read from TOML: msgspec types with ranges.

A field is declared once, with its type, its range and its default::

    hole_radius_mm: Annotated[float, number(3.0, 20.0)] = 8.0

`Settings` (a frozen msgspec Struct that refuses unknown keys) is the base of every
settings table; `read` parses a TOML file and converts it into one, turning msgspec's
refusals into `ConfigError`s that name the key's path, the value and what is allowed:
``scene.cameras[1].fovy_deg = 1 is not allowed: a number in [5, 90]``.

msgspec is imported only here, by the scene's configuration (extras ``scene``, ``cli``).
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, TypeVar

from ..errors import ConfigError, NotInstalledError

try:
    import msgspec
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise NotInstalledError("msgspec", "scene") from exc

__all__ = ["Settings", "convert", "integer", "number", "read"]

T = TypeVar("T")


class Settings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of the scene's settings: immutable, hashable, unknown keys refused."""


def number(lo: float, hi: float, *, above: bool = False) -> msgspec.Meta:
    """The range of a number field: [lo, hi], or (lo, hi] with `above` (finite)."""
    if above:
        return msgspec.Meta(gt=lo, le=hi, description=f"a number in ({lo:g}, {hi:g}]")
    return msgspec.Meta(ge=lo, le=hi, description=f"a number in [{lo:g}, {hi:g}]")


def integer(lo: int, hi: int) -> msgspec.Meta:
    """The range of an integer field: [lo, hi]."""
    return msgspec.Meta(ge=lo, le=hi, description=f"an integer in [{lo}, {hi}]")


Millimetres = Annotated[float, number(-1000.0, 1000.0)]
"""A task-frame coordinate, mm."""
Position = tuple[Millimetres, Millimetres, Millimetres]
"""(3,) a task-frame position, mm."""


def read(path: str | Path, tp: type[T]) -> T:
    """Parse the TOML file `path` and convert it into `tp`.

    Raises:
        ConfigError: the file is missing, not a file, not UTF-8 TOML, or holds an unknown
            key or a bad value (named by its path, e.g. ``scene.cameras[0].fovy_deg``).
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("config", str(path), "an existing TOML file") from None
    except IsADirectoryError:
        raise ConfigError("config", str(path), "a TOML file, not a directory") from None
    except PermissionError:
        raise ConfigError("config", str(path), "a readable TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError("config", str(path), "a UTF-8 text file (TOML)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", str(path), f"valid TOML ({exc})") from None
    return convert(data, tp)


def convert(data: Any, tp: type[T]) -> T:
    """Convert parsed TOML `data` into `tp`, refusing bad input as `ConfigError`."""
    _refuse_unknown_keys(data, tp, [])
    try:
        return msgspec.convert(data, tp)
    except msgspec.ValidationError as exc:
        if isinstance(exc.__cause__, ConfigError):  # a cross-field rule in __post_init__
            raise exc.__cause__ from None
        raise _config_error(str(exc), data, tp) from None


def _config_error(message: str, data: Any, tp: Any) -> ConfigError:
    """msgspec's `message` about `data` read as `tp`, as a ConfigError naming the key."""
    match = re.fullmatch(r"(.*?)(?: - at `\$(.*)`)?", message, re.DOTALL)
    assert match is not None  # the pattern matches every string
    what, where = match.group(1), match.group(2) or ""
    path: list[str | int] = [
        name or int(index) for name, index in re.findall(r"\.(\w+)|\[(\d+)\]", where)
    ]
    unknown = re.fullmatch(r"Object contains unknown field `(.*)`", what)
    missing = re.fullmatch(r"Object missing required field `(.*)`", what)
    types = _types_along(tp, path)
    found = unknown or missing
    if found:
        key = found.group(1)
        keys = ", ".join(_fields(types[-1]))
        allowed = f"a known key; allowed keys are {keys}" if unknown else "required"
        if missing:
            allowed += ": " + _describe(_types_along(types[-1], [key])[-1])
        return ConfigError(_key([*path, key]), _value(data, [*path, key]), allowed)
    if path and isinstance(path[-1], int) and _is_vector(types[-2]):
        path, types = path[:-1], types[:-1]  # an element of a position: name the position
    allowed = _describe(types[-1]) if types[-1] is not None else what
    return ConfigError(_key(path) or "config", _value(data, path), allowed)


def _refuse_unknown_keys(data: Any, tp: Any, path: list[str | int]) -> None:
    """Refuse unknown keys of plain dataclass tables (msgspec ignores them; Structs
    refuse their own), e.g. ``[tracking]`` read into `vision.TrackerConfig`."""
    inner, _ = _strip(tp)
    fields = _fields(inner)
    if not fields or not isinstance(data, dict):
        return
    if dataclasses.is_dataclass(inner):
        unknown = sorted(set(data) - set(fields))
        if unknown:
            allowed = "a known key; allowed keys are " + ", ".join(fields)
            raise ConfigError(_key([*path, unknown[0]]), data[unknown[0]], allowed)
        return
    hints = typing.get_type_hints(inner, include_extras=True)
    for key, value in data.items():
        if key in hints:
            _refuse_unknown_keys(value, hints[key], [*path, key])


def _key(path: list[str | int]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def _value(data: Any, path: list[str | int]) -> Any:
    for p in path:
        try:
            data = data[p]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _strip(tp: Any) -> tuple[Any, list[Any]]:
    """`tp` without Annotated, and its metadata."""
    if typing.get_origin(tp) is Annotated:
        inner, *meta = typing.get_args(tp)
        return inner, meta
    return tp, []


def _fields(tp: Any) -> list[str]:
    tp, _ = _strip(tp)
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return list(tp.__struct_fields__)
    if dataclasses.is_dataclass(tp):
        return [f.name for f in dataclasses.fields(tp)]
    return []


def _types_along(tp: Any, path: list[str | int]) -> list[Any]:
    """The declared type at each step of `path` (None past what can be resolved)."""
    types = [tp]
    for p in path:
        inner, _ = _strip(types[-1])
        nxt: Any = None
        if isinstance(p, str) and p in _fields(inner):
            nxt = typing.get_type_hints(inner, include_extras=True)[p]
        elif isinstance(p, int) and typing.get_origin(inner) is tuple:
            args = typing.get_args(inner)
            nxt = args[0] if len(args) == 2 and args[1] is Ellipsis else args[min(p, len(args) - 1)]
        types.append(nxt)
    return types


def _is_vector(tp: Any) -> bool:
    inner, _ = _strip(tp)
    args = typing.get_args(inner)
    return typing.get_origin(inner) is tuple and bool(args) and Ellipsis not in args


def _describe(tp: Any) -> str:
    """What a value of the declared type `tp` must be, in words."""
    inner, meta = _strip(tp)
    for m in meta:
        if isinstance(m, msgspec.Meta) and m.description:
            return m.description
    if _is_vector(inner):
        args = typing.get_args(inner)
        element = _describe(args[0]).removeprefix("a number ")
        return f"a list of {len(args)} numbers, each {element}"
    if typing.get_origin(inner) is tuple:
        lo = next((m.min_length for m in meta if isinstance(m, msgspec.Meta)), None)
        hi = next((m.max_length for m in meta if isinstance(m, msgspec.Meta)), None)
        return f"an array of {lo} to {hi} tables"
    if _fields(inner):
        return "a table with the keys " + ", ".join(_fields(inner))
    if typing.get_origin(inner) is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(inner))
    names = {str: "a string", int: "an integer", float: "a number", bool: "true or false"}
    return names.get(inner, str(inner))
