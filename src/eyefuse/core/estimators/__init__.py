"""Estimators of the fusion coefficients ξ; each is usable by the one servo loop."""

from .base import Estimate, Estimator, Frame
from .kalman import KalmanFilter, KalmanSettings
from .least_squares import LeastSquares

__all__ = ["Estimate", "Estimator", "Frame", "KalmanFilter", "KalmanSettings", "LeastSquares"]
