"""Which robot moves make the tool's positions determine a camera (`spread_moves`).

The three test moves d₁, d₂, d₃ (columns of D, made one after the other) visit four
corners of the parallelepiped {a d₁ + b d₂ + c d₃ : a, b, c ∈ {0, 1}}: 000, 100, 110 and
111. Four points never determine a 3×4 projection matrix (11 unknowns), and the correction
moves that follow run nearly along one line towards the target, adding points with little
depth off that line. Visiting the other four corners gives eight well spread points, a set
that determines P for any camera that sees them (the probes of `calibrate` sit inside the
parallelepiped's circumsphere). `spread_moves` is that tour: from corner 111, where the test
moves end, to 011, 010, 000, 001, 101 and back to 111, six moves of the test moves' own
length that end where they began, so the servo can make them right after the test moves
without changing anything else.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError

__all__ = ["spread_moves"]

FloatArray = NDArray[np.float64]

_TOUR = np.array([[-1, 0, 0], [0, 0, -1], [0, -1, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)
"""Steps in units of (d₁, d₂, d₃): 111 → 011 → 010 → 000 → 001 → 101 → 111."""


def spread_moves(D: FloatArray, signs: FloatArray | None = None) -> FloatArray:
    """The six moves (6, 3) mm that visit the corners the test moves left out.

    Args:
        D: (3, 3) the test moves, one per column, mm.
        signs: (3,) ±1, the direction each test move was made in (a move flipped to stay
            in the workspace went −d_i); None: all +1.

    Returns:
        (6, 3) moves, mm, to make one after the other from where the test moves ended;
        they sum to zero.
    """
    D = np.asarray(D, dtype=float)
    if D.shape != (3, 3) or not np.all(np.isfinite(D)):
        raise ConfigError("D", np.asarray(D).tolist(), "a finite 3x3 matrix of test moves, mm")
    s = np.ones(3) if signs is None else np.asarray(signs, dtype=float)
    if s.shape != (3,) or not np.all(np.abs(s) == 1):
        raise ConfigError("signs", np.asarray(signs).tolist(), "three values, each +1 or -1")
    return np.asarray(_TOUR @ (D * s[None, :]).T, dtype=float)
