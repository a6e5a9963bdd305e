"""Termination criteria of the paper (Section 3) and their combinations.

- I_max: stop after `max_iterations` correction moves (status MAX_ITERATIONS).
- d2, `ImageStep`: stop when in every camera in use the tool image moved less than d2 px
  since the previous frame. What "moved" means is open in the paper: `OBSERVED` compares
  the two measured (noisy) tool images, `PREDICTED` projects the last commanded move
  through the affine model R̂^j = F^j D⁻¹ estimated from the test moves.
- d3, `CartesianStep`: stop when the last three correction moves were each shorter than
  d3 mm.
A `Termination` fires when any of its criteria does ("5p|5mm" is d2 = 5 px or d3 = 5 mm).
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from .estimators.base import Estimate
from .lastaxis import all_last, any_last, norm_last
from .status import Status

__all__ = [
    "MAX_ITERATIONS",
    "CartesianStep",
    "Criterion",
    "ImageStep",
    "Progress",
    "StepMeasure",
    "Termination",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Progress:
    """What a criterion may look at after an observation.

    Attributes:
        iteration: correction moves made so far.
        tool_px: (B, J, 2) this frame's tool image, px.
        previous_tool_px: (B, J, 2) the previous frame's tool image, px.
        in_use: (B, J) cameras usable in both frames.
        moves_mm: (iteration, B, 3) every correction move commanded so far, mm.
        affine: (B, J, 2, 3) R̂^j from the test moves, px/mm.
        estimate: the latest estimate, or None before the first one.
    """

    iteration: int
    tool_px: FloatArray
    previous_tool_px: FloatArray
    in_use: BoolArray
    moves_mm: FloatArray
    affine: FloatArray
    estimate: Estimate | None = None


class Criterion(ABC):
    """One stopping rule; `status` is what a run that it stops ends with."""

    status: Status

    @abstractmethod
    def fired(self, progress: Progress) -> BoolArray:
        """(B,) True for runs this criterion stops now."""

    @property
    @abstractmethod
    def label(self) -> str:
        """Short name as in the paper's tables, e.g. '5p' or '3mm'."""


class StepMeasure(Enum):
    """What the image-step criterion d2 measures."""

    OBSERVED = "observed"
    """The measured tool image displacement between consecutive frames (noise included)."""
    PREDICTED = "predicted"
    """The last commanded move projected through the test-move affine model."""


@dataclass(frozen=True)
class ImageStep(Criterion):
    """d2: in every camera in use, the tool's image step is below `px`."""

    px: float
    measure: StepMeasure = StepMeasure.OBSERVED
    status: Status = field(default=Status.IMAGE_STEP, init=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.px) and self.px > 0):
            raise ConfigError("termination.image_step_px", self.px, "a number of pixels > 0")

    @property
    def label(self) -> str:
        return f"{self.px:g}p"

    def fired(self, progress: Progress) -> BoolArray:
        if progress.iteration < 1:
            return np.zeros(progress.tool_px.shape[0], dtype=bool)
        if self.measure is StepMeasure.OBSERVED:
            step = progress.tool_px - progress.previous_tool_px
        else:
            last = progress.moves_mm[-1]
            step = np.einsum("bjuk,bk->bju", progress.affine, last)
        if not progress.in_use.all():
            step = np.where(progress.in_use[..., None], step, 0.0)
        length = norm_last(step)
        small = (length < self.px) | ~progress.in_use
        return all_last(small) & any_last(progress.in_use)


@dataclass(frozen=True)
class CartesianStep(Criterion):
    """d3: the last `count` correction moves were each shorter than `mm`."""

    mm: float
    count: int = 3
    status: Status = field(default=Status.CARTESIAN_STEP, init=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mm) and self.mm > 0):
            raise ConfigError("termination.cartesian_step_mm", self.mm, "a length in mm > 0")
        if isinstance(self.count, bool) or not (isinstance(self.count, int) and self.count >= 1):
            raise ConfigError("termination.cartesian_step_count", self.count, "an integer >= 1")

    @property
    def label(self) -> str:
        return f"{self.mm:g}mm"

    def fired(self, progress: Progress) -> BoolArray:
        if progress.iteration < self.count:
            return np.zeros(progress.tool_px.shape[0], dtype=bool)
        recent = norm_last(progress.moves_mm[-self.count :])
        return np.all(recent < self.mm, axis=0)


MAX_ITERATIONS = 1_000_000
"""The largest I_max accepted: a million correction moves is days of a real arm's time
and gigabytes of log per thousand runs; more is a typo (`servo.memory` judges what fits)."""

_TOKEN = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(p|px|mm)\s*$")


@dataclass(frozen=True)
class Termination:
    """Any of `criteria`, or `max_iterations` correction moves (the paper's I_max = 200)."""

    criteria: tuple[Criterion, ...] = ()
    max_iterations: int = 200

    def __post_init__(self) -> None:
        n = self.max_iterations
        if isinstance(n, bool) or not (isinstance(n, int) and 1 <= n <= MAX_ITERATIONS):
            raise ConfigError(
                "termination.max_iterations", n, f"an integer from 1 to {MAX_ITERATIONS}"
            )

    @classmethod
    def parse(
        cls,
        text: str,
        max_iterations: int = 200,
        measure: StepMeasure = StepMeasure.OBSERVED,
    ) -> Termination:
        """Read '2p', '5mm', '5p|5mm' (or '5p or 5mm'): px terms are d2, mm terms d3."""
        criteria: list[Criterion] = []
        for part in re.split(r"\||\bor\b", text):
            match = _TOKEN.match(part)
            if match is None:
                raise ConfigError(
                    "termination", text, "terms like '5p' (d2, px) or '3mm' (d3, mm) joined by '|'"
                )
            value, unit = float(match.group(1)), match.group(2)
            criteria.append(ImageStep(value, measure) if unit != "mm" else CartesianStep(value))
        return cls(tuple(criteria), max_iterations)

    @property
    def label(self) -> str:
        return "|".join(c.label for c in self.criteria) or f"I_max={self.max_iterations}"

    def check(self, progress: Progress) -> NDArray[np.int8]:
        """(B,) the Status each run stops with now, RUNNING where none fires."""
        return self.with_max_iterations(progress.iteration, self.check_criteria(progress))

    def check_criteria(self, progress: Progress) -> NDArray[np.int8]:
        """(B,) the Status of the first of `criteria` that fires, RUNNING where none
        does; I_max not included (see `with_max_iterations`)."""
        B = progress.tool_px.shape[0]
        status = np.full(B, int(Status.RUNNING), dtype=np.int8)  # ints: no enum look-ups
        for criterion in reversed(self.criteria):
            status[criterion.fired(progress)] = int(criterion.status)
        return status

    def with_max_iterations(self, iteration: int, status: NDArray[np.int8]) -> NDArray[np.int8]:
        """`status` (B,) with MAX_ITERATIONS where it is RUNNING after I_max iterations."""
        if iteration >= self.max_iterations:
            status = status.copy()
            status[status == int(Status.RUNNING)] = int(Status.MAX_ITERATIONS)
        return status
