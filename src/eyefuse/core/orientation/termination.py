"""The rotation termination criterion: d3 in degrees for the orientation stage."""

from __future__ import annotations

from dataclasses import dataclass

from ..termination import CartesianStep

__all__ = ["RotationStep"]


@dataclass(frozen=True)
class RotationStep(CartesianStep):
    """d3 for rotations: the last `count` correction turns were each smaller than `mm`
    degrees (the orientation stage's moves are rotation vectors in degrees, so its
    "mm" is a degree; the field keeps CartesianStep's name so that every check of d3,
    e.g. against `safety.max_step_mm`, applies unchanged)."""

    @property
    def label(self) -> str:
        return f"{self.mm:g}deg"

    @property
    def deg(self) -> float:
        """The threshold, degrees."""
        return self.mm
