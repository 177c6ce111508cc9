"""A compiled scene plus the accessors every task needs: the 14-D joint vector, end-effector poses,
stepping at control rate with a per-substep hook, and contact queries."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import mujoco
import numpy as np

from gym_cyclemanip.ik import IKResult, solve_ik, top_down_rotation
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.scene import ARM_X, ARMS, SUBSTEPS, TABLE_Z, arm_index

# Both arms start and end here: tcp 25 cm above the table, 20 cm in front of the base, pointing down
# (the IK solution of that pose; tests/test_scene.py checks it).
HOME_ARM_Q = np.array([-0.007, 1.37, -0.762, 0.0, 1.05, 1.564])
HOME_TCP_OFFSET = np.array([0.0, -0.1, TABLE_Z + 0.25])  # x is the arm's base x
# Extra seeds for the IK: from home, from a reach-forward pose and from a reach-down pose.
IK_SEEDS = (HOME_ARM_Q, np.array([0.0, 1.5, -1.5, 0.0, 0.8, 1.57]), np.array([0.0, 2.0, -1.2, 0.0, 1.0, 1.57]))

JOINT_NAMES = tuple(f"{side}_{j}" for side in ARMS for j in (*(f"joint{i}" for i in range(1, 7)), "gripper"))
EE_NAMES = tuple(f"{side}_{c}" for side in ARMS for c in ("x", "y", "z", "qw", "qx", "qy", "qz", "gripper"))


def home_tcp(side: str) -> np.ndarray:
    x = -ARM_X if side == "left" else ARM_X
    return np.array([x, HOME_TCP_OFFSET[1], HOME_TCP_OFFSET[2]])


def home_joint_vector(gripper: float = GRIPPER_MAX) -> np.ndarray:
    return np.concatenate([HOME_ARM_Q, [gripper], HOME_ARM_Q, [gripper]]).astype(np.float64)


class Workcell:
    """Owns one MjData of a compiled scene and knows where each arm lives in it."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self._scratch = mujoco.MjData(model)  # for IK; never stepped
        self.arms = {side: arm_index(model, side) for side in ARMS}
        self._act = np.concatenate([np.r_[a.ctrl, a.finger_ctrl] for a in self.arms.values()])
        ranges = model.actuator_ctrlrange[self._act]
        self.ctrl_low, self.ctrl_high = ranges[:, 0], ranges[:, 1]

    # ---- state -------------------------------------------------------------------------------
    def set_joint_vector(self, q14: np.ndarray) -> None:
        """Teleport both arms (and their actuator targets) to a 14-D joint vector."""
        for i, arm in enumerate(self.arms.values()):
            seg = q14[7 * i: 7 * i + 7]
            self.data.qpos[arm.qpos] = seg[:6]
            self.data.qpos[arm.finger_qpos] = seg[6]
        self.apply_action(q14)

    def joint_vector(self) -> np.ndarray:
        """[left joint1..6, left gripper, right joint1..6, right gripper]; gripper = finger travel (m)."""
        parts = []
        for arm in self.arms.values():
            parts += [self.data.qpos[arm.qpos], [self.data.qpos[arm.finger_qpos].mean()]]
        return np.concatenate(parts)

    def ee_pose(self) -> np.ndarray:
        """Per arm: tcp position (3), orientation quaternion wxyz (4), gripper travel (1)."""
        parts = []
        quat = np.empty(4)
        for arm in self.arms.values():
            mujoco.mju_mat2Quat(quat, self.data.site_xmat[arm.tcp_site])
            if quat[0] < 0:  # one hemisphere, so that a pose difference is small for a small motion
                quat = -quat
            parts += [self.data.site_xpos[arm.tcp_site], quat.copy(), [self.data.qpos[arm.finger_qpos].mean()]]
        return np.concatenate(parts)

    def tcp(self, side: str) -> np.ndarray:
        return self.data.site_xpos[self.arms[side].tcp_site].copy()

    def tcp_pose_at(self, side: str, arm_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tcp's position and 3x3 rotation with the arm at `arm_q` (forward kinematics on the IK's
        scratch data; the simulation is untouched)."""
        arm = self.arms[side]
        self._scratch.qpos[arm.qpos] = arm_q
        mujoco.mj_kinematics(self.model, self._scratch)
        return (self._scratch.site_xpos[arm.tcp_site].copy(),
                self._scratch.site_xmat[arm.tcp_site].reshape(3, 3).copy())

    def arm_speed(self, side: str) -> float:
        return float(np.abs(self.data.qvel[self.arms[side].dof]).max())

    # ---- acting ------------------------------------------------------------------------------
    def apply_action(self, q14: np.ndarray) -> None:
        """Send a 14-D absolute joint target; each gripper value drives both finger slides."""
        target = []
        for i in range(2):
            seg = q14[7 * i: 7 * i + 7]
            target += [*seg[:6], seg[6], seg[6]]
        self.data.ctrl[self._act] = np.clip(target, self.ctrl_low, self.ctrl_high)

    def step(self, q14: np.ndarray, on_substep: Callable[[int], None] | None = None) -> None:
        """Advance one control step (SUBSTEPS physics steps), calling `on_substep(i)` after each.
        Without a hook the substeps run inside MuJoCo in one call, several times faster."""
        self.apply_action(q14)
        if on_substep is None:
            mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
            return
        for i in range(SUBSTEPS):
            mujoco.mj_step(self.model, self.data)
            on_substep(i)

    # ---- geometry queries --------------------------------------------------------------------
    def touching_pair(self, geom_a: int, geom_b: int) -> bool:
        """True if the two geoms penetrate right now (cheap enough to call every substep)."""
        n = self.data.ncon
        if n == 0:
            return False
        con = self.data.contact
        g1, g2 = con.geom1[:n], con.geom2[:n]
        hit = ((g1 == geom_a) & (g2 == geom_b)) | ((g1 == geom_b) & (g2 == geom_a))
        return bool(np.any(hit & (con.dist[:n] < 0)))

    def contact_pairs(self) -> set[tuple[int, int]]:
        """All penetrating geom pairs, each as (smaller id, larger id)."""
        n = self.data.ncon
        if n == 0:
            return set()
        con = self.data.contact
        g1, g2, dist = con.geom1[:n], con.geom2[:n], con.dist[:n]
        return {(min(a, b), max(a, b)) for a, b, dd in zip(g1.tolist(), g2.tolist(), dist.tolist()) if dd < 0}

    def held_by(self, side: str, object_geoms: Iterable[int], pairs: set | None = None) -> bool:
        """An object is held when both finger pads of the arm touch it."""
        pairs = self.contact_pairs() if pairs is None else pairs
        geoms = list(object_geoms)

        def touches(pad):
            return any((min(pad, g), max(pad, g)) in pairs for g in geoms)

        pad0, pad1 = self.arms[side].pad_geoms
        return touches(pad0) and touches(pad1)

    def held_by_any(self, object_geoms: Iterable[int]) -> bool:
        pairs = self.contact_pairs()
        return any(self.held_by(side, object_geoms, pairs) for side in ARMS)

    # ---- planning ----------------------------------------------------------------------------
    def ik(self, side: str, pos, rot: np.ndarray, seed: np.ndarray | None = None) -> IKResult:
        """Solve the arm's IK from several seeds and return the best solution."""
        seeds = ([seed] if seed is not None else []) + list(IK_SEEDS)
        best = None
        for s in seeds:
            res = solve_ik(self.model, self._scratch, self.arms[side], pos, rot, s)
            if best is None or res.pos_error + 0.1 * res.rot_error < best.pos_error + 0.1 * best.rot_error:
                best = res
            if best.ok:
                break
        return best

    def ik_top_down(self, side: str, pos, yaw: float, seed: np.ndarray | None = None) -> IKResult:
        """Top-down IK; the gripper is symmetric, so yaw and yaw + pi are both tried."""
        a = self.ik(side, pos, top_down_rotation(yaw), seed)
        if a.ok:
            return a
        b = self.ik(side, pos, top_down_rotation(yaw + np.pi), seed)
        return b if b.pos_error + 0.1 * b.rot_error < a.pos_error + 0.1 * a.rot_error else a
