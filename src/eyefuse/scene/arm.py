"""Arm control on the MuJoCo model: inverse kinematics, joint servos, settling, guarded moves.

The controller commands Cartesian moves of the tool point; this module turns them into
joint set-points. Inverse kinematics is damped least squares on the site Jacobian,

    dq = J^T (J J^T + lambda^2 I)^-1 e,   e = (p* - p, rot(R* R^T)),

iterated on a scratch `MjData` (kinematics only), clamped to the joint limits, from the
caller's guess (the previous waypoint's joints: a move stays on its branch). Where that
ends in a local minimum, as it does from one fixed guess for many full poses, it starts
again from the PUMA's closed-form solutions (`puma.wrist_ik`), nearest to the guess
first. The tool's orientation is `Arm.orientation` (the peg vertical) unless a call
asks for another.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import EyefuseError
from .puma import PUMA560, DHTable, wrist_ik

__all__ = ["Q_SEED", "Arm", "GuardedMoveResult", "IKError"]

FloatArray = NDArray[np.float64]

Q_SEED = np.array([-0.16, 0.83, -3.07, 0.0, -0.9, 0.0])
"""An elbow-up, wrist-down seed for the first inverse kinematics, rad."""


class IKError(EyefuseError):
    """The inverse kinematics did not reach the pose (out of reach or at a joint limit).

    Attributes:
        remaining_mm: how far from the target the tool point stayed, mm.
    """

    def __init__(self, message: str, remaining_mm: float = float("nan")) -> None:
        super().__init__(message)
        self.remaining_mm = remaining_mm


@dataclass(frozen=True)
class GuardedMoveResult:
    """Outcome of a force-guarded straight move.

    Attributes:
        travel_m: distance the tool point's set-point travelled, m.
        force_n: filtered peg contact force when the move stopped, N.
        stopped_by_contact: True if the force threshold stopped the move.
    """

    travel_m: float
    force_n: float
    stopped_by_contact: bool


class Arm:
    """Joint-servoed arm whose tool point is moved in Cartesian space.

    Args:
        mujoco: the imported mujoco module.
        model: compiled scene model (joints j1..j6, actuators a1..a6, site tool_point,
            geoms peg and peg_shaft).
        data: its data.
        waypoint_m: spacing of IK waypoints along a Cartesian move, m.
        speed_m_s: set-point speed along a move, m/s (simulated time).
        table: the DH table `model` was built from (`mjcf.build_mjcf`), for the
            closed-form seeds of the inverse kinematics.
    """

    def __init__(
        self,
        mujoco: Any,
        model: Any,
        data: Any,
        waypoint_m: float = 0.01,
        speed_m_s: float = 0.5,
        table: DHTable = PUMA560,
    ) -> None:
        self._mj = mujoco
        self.model, self.data = model, data
        self._scratch = mujoco.MjData(model)
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool_point")
        self._peg = {
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            for name in ("peg", "peg_shaft")
        }
        self._lo = model.jnt_range[:, 0].copy()
        self._hi = model.jnt_range[:, 1].copy()
        self.waypoint_m, self.speed_m_s = waypoint_m, speed_m_s
        self.waypoint_rad, self.turn_rad_s = np.deg2rad(2.0), 1.0
        """A turning move's waypoint spacing and speed (`move_by` with an orientation)."""
        self.table = table
        self._flange_to_tool_m = model.site_pos[self._site].copy()  # in the flange's frame
        self.orientation: FloatArray = np.eye(3)
        self.interrupted: Callable[[], bool] = lambda: False
        """Asked between the physics steps of a move: True holds the arm where it is and
        ends the move early (a robot node's halt; `nodes.drivers.scene`)."""

    # --- kinematics -------------------------------------------------------------------

    def tool_point_m(self) -> FloatArray:
        """(3,) tool point in the world frame from the current joint angles, m."""
        self._mj.mj_kinematics(self.model, self._scratch_at(self.data.qpos))
        return self._scratch.site_xpos[self._site].copy()

    def tool_orientation(self) -> FloatArray:
        """(3, 3) the tool point site's axes in the world frame from the current joint
        angles (columns: its x, y, z)."""
        self._mj.mj_kinematics(self.model, self._scratch_at(self.data.qpos))
        return self._scratch.site_xmat[self._site].reshape(3, 3).copy()

    def _scratch_at(self, q: FloatArray) -> Any:
        self._scratch.qpos[:] = q
        return self._scratch

    def ik(
        self,
        target_m: FloatArray,
        q0: FloatArray,
        tol_m: float = 1e-7,
        max_iter: int = 200,
        orientation: FloatArray | None = None,
    ) -> FloatArray:
        """Joint angles that put the tool point at `target_m` with the tool's orientation.

        Args:
            target_m: (3,) world position, m.
            q0: (6,) starting guess, rad (the solution stays near it where it can).
            tol_m: stop when the 6D error norm (m and rad) falls below this.
            max_iter: iteration limit of each damped-least-squares solve.
            orientation: (3, 3) tool orientation in the world frame (columns: the tool
                point site's axes); None: `self.orientation`.

        Returns:
            (6,) joint angles within the limits, rad.

        Raises:
            IKError: the pose was not reached, from the guess nor from any closed-form
                solution (out of reach or outside the joint limits).
        """
        R = self.orientation if orientation is None else np.asarray(orientation, dtype=float)
        q, err = self._damped_least_squares(target_m, R, np.asarray(q0, float), tol_m, max_iter)
        if q is not None:
            return q
        for seed in self._closed_form(target_m, R, np.asarray(q0, float)):
            q, _ = self._damped_least_squares(target_m, R, seed, tol_m, max_iter)
            if q is not None:
                return q
        raise IKError(
            f"the arm cannot reach {np.round(target_m * 1000, 1).tolist()} mm (DH frame 0) "
            f"with the tool at that orientation (remaining error "
            f"{np.linalg.norm(err[:3]) * 1000:.1f} mm, "
            f"{np.rad2deg(np.linalg.norm(err[3:])):.1f} deg, and no closed-form solution "
            "within the joint limits): keep the start, the hole and the workspace box "
            "within the PUMA's reach",
            float(np.linalg.norm(err[:3]) * 1000),
        )

    def _closed_form(self, target_m: FloatArray, R: FloatArray, q0: FloatArray) -> FloatArray:
        """(K, 6) the closed-form solutions for the tool pose, nearest to `q0` first."""
        flange = np.eye(4)
        flange[:3, :3] = R
        flange[:3, 3] = np.asarray(target_m, dtype=float) - R @ self._flange_to_tool_m
        solutions = wrist_ik(self.table, flange)
        return solutions[np.argsort(np.max(np.abs(solutions - q0), axis=1), kind="stable")]

    def _damped_least_squares(
        self, target_m: FloatArray, R: FloatArray, q0: FloatArray, tol_m: float, max_iter: int
    ) -> tuple[FloatArray | None, FloatArray]:
        """(q, None-or-error): the joints that reach the pose from `q0`, or None and the
        6D error where the iteration stopped."""
        mj, m, d = self._mj, self.model, self._scratch
        q = np.array(q0, dtype=float)
        jac = np.zeros((6, m.nv))
        quat, quat_des, err, rot = np.zeros(4), np.zeros(4), np.zeros(6), np.zeros(3)
        mj.mju_mat2Quat(quat_des, np.ascontiguousarray(R).ravel())
        lam2 = 1e-4
        for _ in range(max_iter):
            d.qpos[:] = q
            mj.mj_kinematics(m, d)
            mj.mj_comPos(m, d)
            err[:3] = target_m - d.site_xpos[self._site]
            mj.mju_mat2Quat(quat, d.site_xmat[self._site])
            mj.mju_subQuat(rot, quat_des, quat)  # in the current site frame
            err[3:] = d.site_xmat[self._site].reshape(3, 3) @ rot
            if np.linalg.norm(err) < tol_m:
                return q, err
            mj.mj_jacSite(m, d, jac[:3], jac[3:], self._site)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
            step = np.max(np.abs(dq))
            if step > 0.2:  # keep each step in the region where J is a good model
                dq *= 0.2 / step
            q = np.clip(q + dq, self._lo, self._hi)
        return None, err

    # --- servoing ---------------------------------------------------------------------

    def reset(self, q: FloatArray) -> None:
        """Put the arm at rest at joint angles `q` (set-points equal to positions)."""
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = q
        self._mj.mj_forward(self.model, self.data)

    def settle(self, max_s: float = 2.0, qvel_tol: float = 1e-4, q_tol: float = 2e-6) -> float:
        """Step the physics until the joints are still at their set-points.

        Returns:
            Simulated seconds spent.
        """
        mj, m, d = self._mj, self.model, self.data
        steps = int(max_s / m.opt.timestep)
        for k in range(steps):
            mj.mj_step(m, d)
            if k % 10 == 9 and np.max(np.abs(d.qvel)) < qvel_tol:
                if np.max(np.abs(d.qpos - d.ctrl)) < q_tol or self.contact_force_n() > 0:
                    return (k + 1) * m.opt.timestep
        return steps * m.opt.timestep

    def move_by(self, delta_m: FloatArray, orientation: FloatArray | None = None) -> None:
        """Move the tool point's set-point by `delta_m` (3,) along a straight line, then settle.

        The path starts from the current set-point (not the measured pose), so contact
        deflections do not accumulate into the commanded path.

        Args:
            delta_m: (3,) world-frame translation of the tool point, m.
            orientation: (3, 3) the tool's orientation at the end of the move (world
                frame); the tool turns on the shortest path there, about the tool point
                as it moves, and `self.orientation` becomes it. None: unchanged.

        Raises:
            IKError: a waypoint is out of reach (`can_move_by` asks first, moving nothing).
        """
        waypoints, steps_per, end = self._path(np.asarray(delta_m, float), orientation)
        q = self.data.ctrl.copy()
        for target, R in waypoints:
            q_next = self.ik(target, q, orientation=R)
            if not self._step_to(q, q_next, steps_per):
                return
            q = q_next
        self.orientation = end
        self.settle()

    def can_move_by(self, delta_m: FloatArray, orientation: FloatArray | None = None) -> bool:
        """Whether `move_by(delta_m, orientation)` would reach every waypoint: the same
        inverse kinematics from the same set-points, nothing moved."""
        waypoints, _, _ = self._path(np.asarray(delta_m, float), orientation)
        q = self.data.ctrl.copy()
        try:
            for target, R in waypoints:
                q = self.ik(target, q, orientation=R)
        except IKError:
            return False
        return True

    def _path(
        self, delta_m: FloatArray, orientation: FloatArray | None
    ) -> tuple[list[tuple[FloatArray, FloatArray | None]], int, FloatArray]:
        """A move's waypoints (tool point, orientation or None for `self.orientation`),
        the physics steps between two, and the orientation at its end: every `waypoint_m`
        along the line and, with a turn, every `waypoint_rad` along the rotation's
        geodesic (scipy's Rotation)."""
        self._mj.mj_kinematics(self.model, self._scratch_at(self.data.ctrl.copy()))
        start = self._scratch.site_xpos[self._site].copy()
        length = float(np.linalg.norm(delta_m))
        if orientation is None:
            n = max(1, int(np.ceil(length / self.waypoint_m)))
            steps_per = max(1, round(length / n / self.speed_m_s / self.model.opt.timestep))
            points = [(start + delta_m * (i / n), None) for i in range(1, n + 1)]
            return points, steps_per, self.orientation  # type: ignore[return-value]
        from scipy.spatial.transform import Rotation

        R0 = np.asarray(self.orientation, dtype=float)
        turn = Rotation.from_matrix(R0.T @ np.asarray(orientation, float)).as_rotvec()
        angle = float(np.linalg.norm(turn))
        n = max(1, int(np.ceil(length / self.waypoint_m)), int(np.ceil(angle / self.waypoint_rad)))
        seconds = max(length / self.speed_m_s, angle / self.turn_rad_s) / n
        steps_per = max(1, round(seconds / self.model.opt.timestep))
        turned = [
            (start + delta_m * (i / n), R0 @ Rotation.from_rotvec(turn * (i / n)).as_matrix())
            for i in range(1, n + 1)
        ]
        return turned, steps_per, R0 @ Rotation.from_rotvec(turn).as_matrix()

    def _step_to(self, q: FloatArray, q_next: FloatArray, steps: int) -> bool:
        """Servo the joint targets from `q` to `q_next` over `steps` physics steps; False
        if a halt interrupted it (the arm then holds where it is)."""
        for s in range(1, steps + 1):
            if self.interrupted():
                self.hold()
                return False
            self.data.ctrl[:] = q + (q_next - q) * (s / steps)
            self._mj.mj_step(self.model, self.data)
        return True

    def hold(self) -> None:
        """Stop where the arm is: set-points to the measured joints, then settle briefly."""
        self.data.ctrl[:] = self.data.qpos
        self.settle(max_s=0.3)

    # --- contact ----------------------------------------------------------------------

    def contact_force_n(self) -> float:
        """Sum of the normal forces on the peg over all its contacts, N."""
        mj, m, d = self._mj, self.model, self.data
        total, f6 = 0.0, np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            if con.geom1 in self._peg or con.geom2 in self._peg:
                mj.mj_contactForce(m, d, i, f6)
                total += abs(f6[0])
        return total

    def guarded_move(
        self,
        direction: FloatArray,
        max_travel_m: float,
        force_n: float,
        step_m: float = 0.0005,
        speed_m_s: float = 0.02,
        filter_s: float = 0.02,
    ) -> GuardedMoveResult:
        """Move the tool point along `direction` until the peg's contact force exceeds `force_n`.

        The force is low-pass filtered (time constant `filter_s`), as a force sensor's
        signal would be, so the spike of a glancing touch on the rim does not stop the
        move while the peg is still sliding into the hole.

        Args:
            direction: (3,) world direction (normalised here).
            max_travel_m: give up after this distance, m.
            force_n: contact-force threshold, N.
            step_m: set-point increment, m.
            speed_m_s: set-point speed, m/s.
        """
        mj, m, d = self._mj, self.model, self.data
        u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
        q = d.ctrl.copy()
        mj.mj_kinematics(m, self._scratch_at(q))
        start = self._scratch.site_xpos[self._site].copy()
        steps_per = max(1, round(step_m / speed_m_s / m.opt.timestep))
        n = int(np.ceil(max_travel_m / step_m))
        alpha = min(1.0, m.opt.timestep / filter_s)
        force = 0.0
        for i in range(1, n + 1):
            q = self.ik(start + u * step_m * i, q)
            d.ctrl[:] = q
            for _ in range(steps_per):
                if self.interrupted():
                    self.hold()
                    return GuardedMoveResult(step_m * i, force, False)
                mj.mj_step(m, d)
                force += alpha * (self.contact_force_n() - force)
                if force > force_n:
                    stopped_at = force
                    d.ctrl[:] = d.qpos  # hold where the peg stopped instead of pressing on
                    self.settle(max_s=0.3)
                    return GuardedMoveResult(step_m * i, stopped_at, True)
        self.settle()
        return GuardedMoveResult(step_m * n, force, False)
