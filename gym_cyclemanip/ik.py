"""Damped-least-squares inverse kinematics for one arm's `tcp` site.

Why not mink: the experts solve a handful of waypoints per episode offline and interpolate in joint
space, so a 40-line DLS on MuJoCo's own site Jacobian (`mj_jacSite`) is enough and adds no dependency.

Update per iteration (e = [position error; orientation error as a rotation vector], J the 6x6 site
Jacobian of the arm's joints):  dq = J^T (J J^T + lambda^2 I)^-1 e,  with e clamped per iteration
(5 cm / 0.3 rad) so that far targets do not make the solution diverge (notes/mujoco-sim.md §4.3 item 4),
and q clipped to the joint range after every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gym_cyclemanip.scene import ArmIndex


@dataclass
class IKResult:
    q: np.ndarray
    pos_error: float  # metres
    rot_error: float  # radians

    @property
    def ok(self) -> bool:
        return self.pos_error < 1.5e-3 and self.rot_error < 0.01


def top_down_rotation(yaw: float) -> np.ndarray:
    """Gripper orientation with the approach axis pointing down and the fingers closing along `yaw`."""
    z = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def _rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation vector taking `current` to `target`, in the world frame."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).ravel())
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def solve_ik(model: mujoco.MjModel, data: mujoco.MjData, arm: ArmIndex, pos, rot: np.ndarray,
             q_init: np.ndarray, iterations: int = 200, damping: float = 0.03) -> IKResult:
    """Solve for the 6 arm joints so that the tcp reaches `pos` with orientation `rot` (3x3).

    `data` is a scratch MjData of `model`; only its qpos is written. Returns the best iterate.
    """
    pos = np.asarray(pos, dtype=float)
    lo = model.jnt_range[model.dof_jntid[arm.dof], 0]
    hi = model.jnt_range[model.dof_jntid[arm.dof], 1]
    q = np.clip(np.asarray(q_init, dtype=float).copy(), lo, hi)
    jac_p = np.zeros((3, model.nv))
    jac_r = np.zeros((3, model.nv))
    best = IKResult(q.copy(), np.inf, np.inf)
    for _ in range(iterations):
        data.qpos[arm.qpos] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err_p = pos - data.site_xpos[arm.tcp_site]
        err_r = _rotation_error(data.site_xmat[arm.tcp_site].reshape(3, 3), rot)
        ep, er = float(np.linalg.norm(err_p)), float(np.linalg.norm(err_r))
        if ep + 0.1 * er < best.pos_error + 0.1 * best.rot_error:
            best = IKResult(q.copy(), ep, er)
        if best.ok and ep < 5e-4 and er < 5e-3:
            break
        if ep > 0.05:
            err_p *= 0.05 / ep
        if er > 0.3:
            err_r *= 0.3 / er
        mujoco.mj_jacSite(model, data, jac_p, jac_r, arm.tcp_site)
        jac = np.vstack([jac_p[:, arm.dof], jac_r[:, arm.dof]])
        err = np.concatenate([err_p, err_r])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), err)
        q = np.clip(q + dq, lo, hi)
    return best
