"""Batched simulated worlds: true pinhole cameras, a kinematic tool, pixel noise."""

from .camera import ParallelCamera, PinholeCamera, look_at
from .faults import (
    FAULTS,
    Bumped,
    Dropout,
    Fault,
    Frozen,
    HugePixels,
    IntermittentDropout,
    NaNBurst,
    Noisy,
    RandomValidity,
    SameDifferentPoints,
    SamePoint,
    SwappedCameras,
    WrongMatches,
)
from .placements import PLACEMENTS, pair_apart, paper6_cameras, paper_cameras, random_cameras
from .scenario import Scenario, sample_scenario
from .world import SimWorld

__all__ = [
    "FAULTS",
    "PLACEMENTS",
    "Bumped",
    "Dropout",
    "Fault",
    "Frozen",
    "HugePixels",
    "IntermittentDropout",
    "NaNBurst",
    "Noisy",
    "ParallelCamera",
    "PinholeCamera",
    "RandomValidity",
    "SameDifferentPoints",
    "SamePoint",
    "Scenario",
    "SimWorld",
    "SwappedCameras",
    "WrongMatches",
    "look_at",
    "pair_apart",
    "paper6_cameras",
    "paper_cameras",
    "random_cameras",
    "sample_scenario",
]
