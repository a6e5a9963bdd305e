"""Where a click in one view suggests the target in the others: the seam for one-view marking.

The operator clicks the target in each camera's image. The self-calibration issue's
one-view marking (an epipolar line, or a point, in every other view from a click in one)
plugs in here as a `Suggester`: the page asks `/api/suggest` after each click and draws
what comes back in the other tiles, for the operator to confirm with a click there. Until
it lands, `NoSuggestions` suggests nothing and every camera is clicked on its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

__all__ = ["NoSuggestions", "Suggester", "Suggestion"]


@dataclass(frozen=True)
class Suggestion:
    """Where the target may lie in one other view.

    Attributes:
        line: (a, b, c) the epipolar line a·u + b·v + c = 0 in px (None: none).
        point_px: (u, v) a suggested point, px (None: none).
    """

    line: tuple[float, float, float] | None = None
    point_px: tuple[float, float] | None = None


class Suggester(Protocol):
    def suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        """For a click at `px` in `camera`: the suggestion per other camera (by name)."""
        ...


class NoSuggestions:
    """Suggests nothing: each camera is clicked on its own."""

    def suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        return {}
