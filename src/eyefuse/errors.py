"""Exceptions raised by eyefuse. Every message says what was wrong and what to do."""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "EyefuseError",
    "MeasurementError",
    "NotInstalledError",
    "RankDeficientError",
]


class EyefuseError(Exception):
    """Base class of every error eyefuse raises on purpose."""


class ConfigError(EyefuseError, ValueError):
    """A setting was refused: the message names the key, the value and what is allowed."""

    def __init__(self, key: str, value: object, allowed: str) -> None:
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r} is not allowed: {allowed}")


class MeasurementError(EyefuseError, ValueError):
    """Measurements handed to eyefuse have the wrong shape or non-finite values."""


class RankDeficientError(EyefuseError):
    """The cameras in use do not determine a 3D move (rank(H) < 3 or H ill-conditioned)."""


class NotInstalledError(EyefuseError, ImportError):
    """An optional dependency is missing; the message names the install command."""

    def __init__(self, package: str, extra: str) -> None:
        super().__init__(
            f"{package} is not installed; install the extra with: pip install 'eyefuse[{extra}]'"
        )
