"""The Unimation PUMA 560 from its standard Denavit-Hartenberg table (Corke's model).

Standard DH: link i transforms frame i-1 into frame i by
``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. Frame 0 sits on the shoulder (d1 = 0),
z_0 up along joint 1. Values and joint limits are those of Corke's Robotics Toolbox
(`mdl_puma560`, standard DH), which this module restates so that the scene needs no
toolbox. The joint limits are those of Corke's MATLAB model (the Unimation ranges:
320, 250, 270, 280, 200 and 532 degrees); the Python toolbox narrows joints 2 and 3 to
+-110 and +-135 degrees, which excludes the elbow-up poses that reach down to a table.

Units: metres and radians here (MuJoCo's units); the rest of eyefuse uses mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["PUMA560", "DHTable", "dh_fk", "dh_link"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DHTable:
    """A serial arm in standard DH parameters.

    Attributes:
        a: (6,) link lengths a_i, m.
        d: (6,) link offsets d_i, m.
        alpha: (6,) link twists alpha_i, rad.
        qlim: (6, 2) joint limits [min, max], rad.
    """

    a: tuple[float, ...]
    d: tuple[float, ...]
    alpha: tuple[float, ...]
    qlim: tuple[tuple[float, float], ...]

    @property
    def n_joints(self) -> int:
        return len(self.a)


_DEG = np.pi / 180.0

PUMA560 = DHTable(
    a=(0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0),
    d=(0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0),
    alpha=(np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0),
    qlim=(
        (-160 * _DEG, 160 * _DEG),
        (-45 * _DEG, 225 * _DEG),
        (-225 * _DEG, 45 * _DEG),
        (-110 * _DEG, 170 * _DEG),
        (-100 * _DEG, 100 * _DEG),
        (-266 * _DEG, 266 * _DEG),
    ),
)
"""Corke's standard-DH PUMA 560 with the Unimation joint limits."""


def dh_link(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """(4, 4) homogeneous transform of one standard DH link, frame i-1 to frame i."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_fk(table: DHTable, q: FloatArray) -> FloatArray:
    """Forward kinematics: (4, 4) pose of frame n (the flange) in frame 0.

    Args:
        table: the arm.
        q: (n,) joint angles, rad.

    Returns:
        (4, 4) homogeneous transform, translation in m.
    """
    pose = np.eye(4)
    for i in range(table.n_joints):
        pose = pose @ dh_link(float(q[i]), table.d[i], table.a[i], table.alpha[i])
    return pose
