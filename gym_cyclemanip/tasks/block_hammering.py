"""Block hammering: one arm grasps a hammer, strikes a block N times, puts the hammer back and withdraws.

Counted from contacts only: the hammer head touching the block, sampled at every physics substep,
through a hysteresis state machine (onset after 2 substeps in contact, release after 15 without; notes
A.3). A strike counts only while the hammer is held (a dropped hammer landing on the block is not a
strike), and the counter re-arms only after the head has risen REARM_HEIGHT above where it touched, so a
head resting and trembling on the block counts once.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.counting import ContactOnsetCounter
from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.scene import SUBSTEPS, TABLE_Z
from gym_cyclemanip.tasks.base import CyclicTask

HANDLE_HALF = 0.012  # half thickness of the square handle
GRASP_ABOVE_CENTRE = 0.022  # tcp above the handle's centre line, so the pads clear the table by ~4 mm
STRIKE_LIFT = 0.06  # the expert raises the head this far above the block between strikes
# ...and drives it this far "into" the block so that contact is certain. Deeper presses turn the hammer in the
# fingers, head end up, and later strikes then fall short: the handle's pitch after the first strike was a
# median 0.7 / 1.7 / 6.6 / 12.5 degrees at 5 / 8 / 12 / 20 mm (benchmarks/hammer_strike_depth.py --policy expert,
# 24 seeds); 5 mm keeps every strike in contact (rest_bench: 100% at 0 and 5 mrad, as with 8 mm).
STRIKE_PRESS = 0.005
HALF_STRIKE_STEPS = 6  # 0.3 s down, 0.3 s up
REARM_HEIGHT = 0.01
NEAR_MARGIN = 0.02  # closer than this (bounding spheres) to the block, contacts are sampled per substep
MAX_TILT_FLAT = np.deg2rad(20)


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


class BlockHammering(CyclicTask):
    name = "block_hammering"
    gym_id = "BlockHammering-v0"
    max_episode_steps = 380  # 1.5 x the expert's 254 steps at N = 8 (docs/benchmarks.md)
    object_body = "hammer"
    state_bodies = ("hammer", "block")  # the block is the target; it is free and may be shoved
    templates = (
        "hit the block with the hammer {count}",
        "pick up the hammer and strike the block {count}",
        "hammer the block {count}",
        "use the {arm} arm to grab the hammer and hit the block {count}, then put the hammer down",
        "strike the block {count} with the hammer and put it back",
    )
    counting_signal = "hammer-head/block contact onsets (hysteresis, every 2 ms substep, only while held)"
    end_condition_text = ("the hammer was lifted, is released, lies flat (< 20 deg) at rest on the table, "
                          "both arms are still and the gripper is above the hammer")

    def sample_layout(self, rng: np.random.Generator) -> None:
        self.handle_len = float(rng.uniform(0.18, 0.24))
        self.head_half = np.array([0.02, 0.03, float(rng.uniform(0.026, 0.032))])  # along, across, up
        self.handle_mass, self.head_mass = float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.25, 0.35))
        self.block_half = float(rng.uniform(0.022, 0.028))
        # The head points toward the table's centre line; the handle lies roughly along x.
        self.hammer_yaw = (0.0 if self.side == "left" else np.pi) + float(rng.uniform(-0.25, 0.25))
        self.hammer_xy = np.array([self.base_x + self.sign * rng.uniform(-0.04, 0.04),
                                   rng.uniform(-0.16, -0.10)])
        head_xy = self.hammer_xy + _yaw_matrix(self.hammer_yaw) @ [self.head_offset, 0]
        self.block_xy = head_xy + [rng.uniform(-0.02, 0.02), rng.uniform(0.10, 0.13)]
        self.block_yaw = float(rng.uniform(-0.4, 0.4))

    @property
    def head_offset(self) -> float:
        """Head centre along the handle axis, from the handle centre."""
        return self.handle_len / 2 + self.head_half[0]

    @property
    def grasp_offset(self) -> float:
        """Grasp point along the handle axis: just short of the hammer's centre of mass."""
        com = self.head_mass * self.head_offset / (self.head_mass + self.handle_mass)
        return min(com - 0.015, self.handle_len / 2 - 0.02)

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        hammer = spec.worldbody.add_body(name="hammer", pos=[0, 0, 1])
        hammer.add_freejoint(name="hammer_free")
        # Body origin = handle centre; x along the handle toward the head; bottoms of handle and head flush.
        hammer.add_geom(name="hammer_handle", type=mujoco.mjtGeom.mjGEOM_BOX,
                        size=[self.handle_len / 2, HANDLE_HALF, HANDLE_HALF], mass=self.handle_mass,
                        rgba=[0.55, 0.35, 0.2, 1], friction=[1.5, 0.02, 0.001], condim=4,
                        contype=1, conaffinity=3)
        hammer.add_geom(name="hammer_head", type=mujoco.mjtGeom.mjGEOM_BOX,
                        pos=[self.head_offset, 0, self.head_half[2] - HANDLE_HALF],
                        size=list(self.head_half), mass=self.head_mass, rgba=[0.3, 0.3, 0.35, 1],
                        condim=4, contype=1, conaffinity=3)
        block = spec.worldbody.add_body(name="block", pos=[0, 0, 1])
        block.add_freejoint(name="block_free")
        block.add_geom(name="block_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[self.block_half] * 3,
                       mass=0.2, rgba=[0.8, 0.2, 0.2, 1], friction=[1.0, 0.005, 0.0001], condim=4,
                       contype=1, conaffinity=3)

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        for joint, xy, z, yaw in (("hammer_free", self.hammer_xy, TABLE_Z + HANDLE_HALF, self.hammer_yaw),
                                  ("block_free", self.block_xy, TABLE_Z + self.block_half, self.block_yaw)):
            adr = m.jnt_qposadr[m.joint(joint).id]
            d.qpos[adr:adr + 3] = [*xy, z]
            d.qpos[adr + 3:adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self.head_geom = m.geom("hammer_head").id
        self.block_geom = m.geom("block_geom").id
        self.counter = ContactOnsetCounter(on_steps=2, off_steps=15, rearm_height=REARM_HEIGHT)
        self._substep = 0
        self._skip = False
        self._last_head = None  # set after the first control step

    # ---- detector ----------------------------------------------------------------------------
    def substep_hook(self):
        d = self.wc.data
        head = d.geom_xpos[self.head_geom]
        gap = (np.linalg.norm(head - d.geom_xpos[self.block_geom])
               - self.wc.model.geom_rbound[self.head_geom] - self.wc.model.geom_rbound[self.block_geom])
        # How far the head moved in the last control step (0 before the first: it starts at rest).
        travel = 0.0 if self._last_head is None else np.linalg.norm(head - self._last_head)
        if gap > NEAR_MARGIN + 3 * travel:
            # Out of reach of the block during the coming 50 ms: no contact is possible, skip the
            # per-substep checks (the head would need 3x its current speed to close the gap).
            self._skip = True
            return None
        self._skip = False
        return self._on_substep

    def _on_substep(self, _i: int) -> None:
        self._substep += 1
        d = self.wc.data
        head_bottom = d.geom_xpos[self.head_geom][2] - self.head_half[2]
        # The head's lowest corner above the block's highest one: contact is impossible, so the
        # (slower) contact query is skipped. A box's extent along z is sum_i |R[2, i]| * half_i.
        head_low = d.geom_xpos[self.head_geom][2] - np.abs(d.geom_xmat[self.head_geom][6:9]) @ self.head_half
        block_high = d.geom_xpos[self.block_geom][2] + np.abs(d.geom_xmat[self.block_geom][6:9]).sum() * self.block_half
        touching = head_low <= block_high and self.wc.touching_pair(self.head_geom, self.block_geom)
        # `held` is sampled once per control step by the monitor; a strike's contact lasts many substeps.
        self.counter.update(touching, self._substep, height=head_bottom, allowed=self.held)

    def detector_control_step(self, step: int) -> None:
        head = self.wc.data.geom_xpos[self.head_geom]
        if self._skip:
            self._substep += SUBSTEPS
            self.counter.idle(SUBSTEPS, height=head[2] - self.head_half[2])
        self._last_head = head.copy()

    @property
    def cycle_steps(self) -> list[int]:
        return [(s - 1) // SUBSTEPS + 1 for s in self.counter.onsets]

    def object_is_placed(self) -> tuple[bool, str]:
        axis_z = self.wc.data.xmat[self.object_id].reshape(3, 3)[2, 2]
        if axis_z < np.cos(MAX_TILT_FLAT):
            return False, "the hammer does not lie flat"
        return True, ""

    # ---- expert ------------------------------------------------------------------------------
    def solve_waypoints(self) -> dict[str, np.ndarray]:
        rot = _yaw_matrix(self.hammer_yaw)
        grasp_z = TABLE_Z + HANDLE_HALF + GRASP_ABOVE_CENTRE
        grasp = np.array([*(self.hammer_xy + rot @ [self.grasp_offset, 0]), grasp_z])
        head_from_grasp = rot @ [self.head_offset - self.grasp_offset, 0]
        block_top = TABLE_Z + 2 * self.block_half
        tcp_above_bottom = grasp_z - TABLE_Z  # the hammer's bottom is on the table at the grasp
        strike_xy = self.block_xy - head_from_grasp
        up = np.array([*strike_xy, block_top + STRIKE_LIFT + tcp_above_bottom])
        down = np.array([*strike_xy, block_top - STRIKE_PRESS + tcp_above_bottom])
        points = (("pre", grasp + [0, 0, 0.10]), ("grasp", grasp), ("lift", grasp + [0, 0, 0.10]),
                  ("up", up), ("down", down), ("place", grasp + [0, 0, 0.004]))
        # Fingers close across the handle; both gripper yaws are tried, the first fully reachable wins.
        return self.solve_first_reachable(
            [[(k, p, top_down_rotation(yaw)) for k, p in points]
             for yaw in (self.hammer_yaw + np.pi / 2, self.hammer_yaw - np.pi / 2)])

    def expert_segments(self, wp: dict[str, np.ndarray], target_cycles: int) -> list[Segment]:
        q, closed = self.joint_target, 0.0
        segs = self.pick_segments(wp) + [
            Segment(q(wp["lift"], closed), 12, "lift"),
            Segment(q(wp["up"], closed), 20, "carry"),
        ]
        for k in range(target_cycles):
            segs.append(Segment(q(wp["down"], closed), HALF_STRIKE_STEPS, f"strike {k + 1}"))
            segs.append(Segment(q(wp["up"], closed), HALF_STRIKE_STEPS, f"strike {k + 1}", ends_cycle=True))
        segs.append(Segment(q(wp["lift"], closed), 20, "carry back"))
        return segs + self.put_back_segments(wp, "place", 12)
