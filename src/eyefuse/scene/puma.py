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

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["PUMA560", "DHTable", "dh_fk", "dh_link", "wrist_ik"]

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


def _sinusoid(f: FloatArray) -> tuple[float, float, float]:
    """(A, B, C) of f(t) = A + B cos t + C sin t from f at t = 0, pi/2, pi."""
    return (f[0] + f[2]) / 2, (f[0] - f[2]) / 2, f[1] - (f[0] + f[2]) / 2


def _wrap(q: FloatArray, table: DHTable) -> FloatArray | None:
    """`q` with each angle moved by whole turns into its joint range (nearest to 0), or None."""
    out = np.empty_like(q)
    for i, (lo, hi) in enumerate(table.qlim):
        turns = np.arange(-2, 3) * 2 * np.pi + q[i]
        inside = turns[(turns >= lo - 1e-12) & (turns <= hi + 1e-12)]
        if inside.size == 0:
            return None
        out[i] = inside[np.argmin(np.abs(inside))]
    return out


def wrist_ik(table: DHTable, flange: FloatArray, tol: float = 1e-9) -> FloatArray:
    """Every joint solution in the limits that puts frame 6 at `flange`, in closed form.

    For an arm of the PUMA's kind: joint 1 vertical, joints 2 and 3 parallel, a spherical
    wrist (a4 = a5 = a6 = 0, d5 = d6 = 0, so frames 4-6 share the wrist centre, the
    flange's origin). Three steps, each exact: joint 1 from the wrist centre's fixed
    distance from the plane of joints 2-3 (two solutions, shoulder left or right); joint
    3 from the wrist centre's distance from joint 2, a sinusoid in q3 (two: elbow up or
    down); joint 2 from the wrist centre's direction in frame 1; joints 4-6 as ZYZ Euler
    angles of R_3^6 (scipy's `Rotation`; two: wrist flipped or not). Up to 8 solutions;
    each is checked by `dh_fk` and kept only if it reaches `flange` (to `tol`, m and rad)
    within the joint limits. This is the seed an iterative IK needs: started from one
    fixed guess, damped least squares ends in a local minimum for many full poses.

    Hand-written (not a toolbox call) because the scene needs no robotics toolbox and the
    closed form is a few lines of the DH table; checked against MuJoCo's kinematics in
    tests/scene/test_ik.py.

    Args:
        table: the arm (the structure above; PUMA560).
        flange: (4, 4) pose of frame 6 in frame 0, m.
        tol: largest position (m) and rotation (rad) error of a kept solution.

    Returns:
        (K, 6) joint angles, rad, K in 0..8 (0: out of reach or outside the limits).
    """
    from scipy.spatial.transform import Rotation  # on use: scipy.spatial costs 0.3-0.5 s

    T = np.asarray(flange, dtype=float)
    p, R06 = T[:3, 3], T[:3, :3]
    a, d, alpha = table.a, table.d, table.alpha
    # the wrist centre in frame 2, as a function of q3: Rz(q3) u
    link3 = dh_link(0.0, d[2], a[2], alpha[2])
    u = link3[:3, :3] @ np.array([0.0, 0.0, d[3]]) + link3[:3, 3]
    link2 = dh_link(0.0, d[1], a[1], alpha[1])

    def in_frame1(q3: float) -> FloatArray:  # wrist centre in frame 1 at q2 = 0
        c, s = np.cos(q3), np.sin(q3)
        w2 = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])
        return link2[:3, :3] @ w2 + link2[:3, 3]

    offset = in_frame1(0.0)[2]  # along z1 = the joint-2 axis: the same for every q2, q3
    link1 = dh_link(0.0, d[0], a[0], alpha[0])
    # z1 in frame 0 is Rz(q1) link1's z: (s1 k, -c1 k, .) for alpha1 = pi/2; in general
    # p . Rz(q1) z1' = offset + (origin of frame 1) . z1 gives B cos q1 + C sin q1 = E
    z1 = link1[:3, 2]
    e1 = offset + link1[:3, 3] @ z1
    b1, c1 = p[0] * z1[0] + p[1] * z1[1], p[1] * z1[0] - p[0] * z1[1]
    e1 -= p[2] * z1[2]
    solutions: list[FloatArray] = []
    for q1 in _angles(b1, c1, e1):
        T01 = dh_link(q1, d[0], a[0], alpha[0])
        p1 = T01[:3, :3].T @ (p - T01[:3, 3])
        f = np.array([np.sum(np.square(in_frame1(t))) for t in (0.0, np.pi / 2, np.pi)])
        A, B, C = _sinusoid(f)
        for q3 in _angles(B, C, float(p1 @ p1) - A):
            v = in_frame1(q3)
            q2 = np.arctan2(p1[1], p1[0]) - np.arctan2(v[1], v[0])
            T03 = T01 @ dh_link(q2, d[1], a[1], alpha[1]) @ dh_link(q3, d[2], a[2], alpha[2])
            solutions += _wrist(table, np.array([q1, q2, q3]), T03[:3, :3].T @ R06)
    kept = []
    for raw in solutions:
        q = _wrap(raw, table)
        if q is None:
            continue
        err = np.linalg.inv(dh_fk(table, q)) @ T
        rot = np.linalg.norm(Rotation.from_matrix(err[:3, :3]).as_rotvec())
        if np.linalg.norm(err[:3, 3]) <= tol and rot <= tol:
            kept.append(q)
    return np.array(kept).reshape(-1, 6)


def _angles(b: float, c: float, e: float) -> list[float]:
    """The t in (-pi, pi] with b cos t + c sin t = e (none, one or two)."""
    r = np.hypot(b, c)
    if r < 1e-12 or abs(e) > r * (1 + 1e-12):
        return []
    base, half = np.arctan2(c, b), np.arccos(np.clip(e / r, -1.0, 1.0))
    return [base + half] if half < 1e-12 else [base + half, base - half]


def _wrist(table: DHTable, q123: FloatArray, R36: FloatArray) -> list[FloatArray]:
    """Joints 4-6 for R_3^6, from the ZYZ Euler angles of R_3^6 rotated into the wrist's
    convention: with alpha4 = -alpha5 = +-pi/2, Rx(alpha4) Rz(q5) Rx(alpha5) is a turn
    about -+y, so R_3^6 = Rz(q4) Ry(-+q5) Rz(q6)."""
    from scipy.spatial.transform import Rotation

    sign = -np.sign(table.alpha[3])
    with warnings.catch_warnings():  # q5 = 0: q4 + q6 is what is determined; any split is one
        warnings.simplefilter("ignore", UserWarning)
        q4, q5, q6 = Rotation.from_matrix(R36).as_euler("ZYZ")
    return [
        np.array([*q123, q4, sign * q5, q6]),
        np.array([*q123, q4 + np.pi, -sign * q5, q6 + np.pi]),
    ]
