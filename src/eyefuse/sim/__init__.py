"""Batched simulated worlds: true pinhole cameras, a kinematic tool, pixel noise."""

from .camera import ParallelCamera, PinholeCamera, look_at
from .placements import PLACEMENTS, paper_cameras, random_cameras
from .scenario import Scenario, sample_scenario
from .world import SimWorld

__all__ = [
    "PLACEMENTS",
    "ParallelCamera",
    "PinholeCamera",
    "Scenario",
    "SimWorld",
    "look_at",
    "paper_cameras",
    "random_cameras",
    "sample_scenario",
]
