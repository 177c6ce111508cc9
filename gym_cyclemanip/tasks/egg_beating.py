"""Egg beating: one arm holds a bowl steady on the table by its handle, the other picks up a whisk out of
its holder (a ring fixed on the table), circles it inside the bowl N times, stands it back in the holder,
and both arms withdraw.

One cycle is one revolution of the whisk head around the bowl's axis. It is counted from the poses
alone: the head's angle around the bowl's vertical axis (bowl centre to head centre, in the table
plane), unwrapped and summed once per control step, but only while the whisk is held, the bowl is held
by the other arm, and the head is inside the bowl (below the rim, inside the wall). Revolution k counts
once the summed angle reaches k turns less REV_TOLERANCE (45 degrees): the expert ends its last circle
where it began, and its tracking lag leaves it up to 15 degrees short (measured over 40 episodes), so the
allowance is three times that, while 3/4 of a circle (270 degrees) never counts. The sum is signed, so stirring back and forth cancels out and does not count; an increment
above MAX_STEP_ANGLE (90 degrees in one 50 ms step) means the head passed next to the axis (where the
angle is meaningless) and is dropped; so are samples within MIN_RADIUS of the axis.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import GRIPPER_MAX, WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import TABLE_Z, add_ring_stand
from gym_cyclemanip.tasks.base import WITHDRAW_STEPS, CyclicTask
from gym_cyclemanip.workcell import home_joint_vector

WALL_SEGMENTS = 16  # the bowl's wall is a ring of boxes
WALL_THICK = 0.006
FLOOR_HALF = 0.004
HANDLE_RADIUS = 0.009
GRASP_BELOW_TOP = 0.03  # the whisk is held this far below the top of its handle
TAB_LEN = 0.06  # the bowl's handle: a flat tab sticking out of the wall at rim height, gripped across
TAB_HALF_W = 0.011
TAB_HALF_T = 0.006
# Where the expert's hands go is fixed by what environment_state shows (the bowl's and the whisk's poses), not
# by the seed's unobserved sizes: a state policy can only aim at their average. So the handle sits at a fixed
# height above the bowl's floor (its origin) along the bowl's +x, and it is grasped at a fixed distance from
# the bowl's axis; the whisk has a fixed total height, its grasp a fixed height above its origin. (Before,
# the handle's direction was drawn apart from the bowl's yaw, +-25 degrees that nothing showed, 4.7 cm at
# the grasp, and its height and the whisk's grasp height varied +-5 and +-15 mm unobserved.)
TAB_HEIGHT = 0.035  # the tab's centre line above the bowl's floor (1.0-2.0 cm below the rim)
TAB_GRASP_ABOVE = 0.006  # the bowl arm's tcp sits this far above the tab's centre line
TAB_GRASP_R = 0.107  # ...grasped this far from the bowl's axis: 3.1-3.9 cm out from the wall (the palm
#                       stays outside the bowl)
WHISK_HEIGHT = 0.15
STIR_CLEARANCE = 0.01  # the head's bottom stays this far above the bowl's floor while stirring
RIM_CLEARANCE = 0.02  # ...and this far above the rim when carried in and out
STIR_RADIUS = 0.028  # the expert circles the head this far from the bowl's axis
STIR_POINTS = 12  # waypoints per circle: short hops keep the joint-space path on the circle
STIR_STEP = 2  # control steps between them: one circle in 1.2 s
REV_TOLERANCE = np.deg2rad(45)
MAX_STEP_ANGLE = np.deg2rad(90)
MIN_RADIUS = 0.006
MAX_TILT_UPRIGHT = np.deg2rad(15)
# Letting go of the whisk. It is 13.5-16.5 cm tall on a base of 1.2-1.5 cm radius and tips over past ~12
# degrees, and the fingers' position servo is barely damped (damping ratio ~0.04, ~17 Hz): a finger whose
# target jumps by d overshoots by about d and swings back. Opened along a smoothstep over 8 control steps
# (targets 4, 11, 20, 29, ... mm), the pads swung back to within 0.5-4 mm of the handle in the two steps
# after they left it and, with the arms' 5-7 mrad of jitter, slapped the whisk to 2-7 rad/s: tilted > 10
# degrees after the release in 23 of 48 episodes at 7 mrad (5 fell over; 3-4 of 48 at 5 mrad). So the grip
# is first eased off (LOOSEN_GRIP: each pad's squeeze drops from 6-10 N to ~2.5 N, the whisk still held,
# less friction to drag its top along with the jittering pads) and then opened in one jump, which leaves
# the handle at once and swings back no closer than ~13 mm of it: > 10 degrees in 4 of 48, 1 fell (7 mrad,
# same seeds).
# The whisk's holder: a tall ring around its head, fixed on the table. Standing free on its head, the whisk
# fell over whenever a policy's gripper brushed it a few mm off the expert's path (traced on unseen seeds: the
# largest single failure at 16.7% success). A ring leans it at most ~HOLDER_CLEAR / HOLDER_HEIGHT (9 degrees,
# inside the end condition's 15); with 4 mm of clearance (2.5 cm tall) the noise-injected expert put the
# whisk down on the ring's top in most attempts at 0.01 rad (it fell off), so the gap is wide and the ring tall.
HOLDER_CLEAR = 0.008  # gap between the head and the ring
HOLDER_HEIGHT = 0.05  # the head's bottom is carried 1.5-2.5 cm above it
HOLDER_WALL = 0.002  # half-thickness of the ring's boxes
HOLDER_SEGMENTS = 12
LOOSEN_GRIP = 0.006  # finger travel target while easing off (the pads touch the handle at 0.009)
LOOSEN_STEPS = 2


def _yaw_quat(yaw: float) -> list[float]:
    return [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]


def revolutions(angle_sum: float) -> int:
    """Completed revolutions for a summed (signed) angle, with the REV_TOLERANCE allowance."""
    return int(np.floor((abs(angle_sum) + REV_TOLERANCE) / (2 * np.pi)))


class EggBeating(CyclicTask):
    name = "egg_beating"
    gym_id = "EggBeating-v0"
    max_episode_steps = 550  # 1.48 x the expert's 371 steps at N = 8 (179 + 24 per circle; 203 at N = 1)
    object_body = "whisk"
    extra_held_bodies = ("bowl",)
    bimanual = True
    arms = "both (one holds the bowl, the other stirs with the whisk; which is which from the seed)"
    templates = (
        "beat the eggs in the bowl with the whisk {count}",
        "hold the bowl and stir the whisk around inside it {count}",
        "use the {arm} arm to whisk {count} around the bowl while the other arm holds it",
        "grab the whisk, circle it in the bowl {count}, then stand it back",
        "steady the bowl with one hand and beat {count} with the whisk in the other",
    )
    counting_signal = ("full revolutions of the whisk head's angle around the bowl's axis, summed while the "
                       "whisk is held inside the bowl and the bowl is held")
    end_condition_text = ("the whisk was lifted, is released and stands upright (< 15 deg) at rest on the "
                          "table, the bowl is released and at rest, both arms are still and both grippers "
                          "are above the objects")

    def sample_layout(self, rng: np.random.Generator) -> None:
        # self.side (from the base class) stirs; the other arm holds the bowl.
        self.bowl_side = "right" if self.side == "left" else "left"
        to_bowl_arm = 1.0 if self.bowl_side == "right" else -1.0  # +x toward the bowl arm's base
        self.bowl_radius = float(rng.uniform(0.062, 0.07))  # inside of the wall
        self.bowl_height = float(rng.uniform(0.045, 0.055))
        # A bowl with the eggs in it: at 0.12-0.2 kg, a policy's bowl arm pressing a few mm too low on the
        # handle tipped it 31 degrees (its rim up 3-4 cm), which the expert's never did.
        self.bowl_mass = float(rng.uniform(0.3, 0.45))
        self.bowl_xy = np.array([to_bowl_arm * rng.uniform(0.0, 0.05), rng.uniform(-0.1, -0.04)])
        rng.uniform(-np.pi, np.pi)  # was the bowl's yaw, now the handle's (grip_angle): the draw is kept
        self.head_radius = float(rng.uniform(0.012, 0.015))
        self.head_len = float(rng.uniform(0.045, 0.055))
        rng.uniform(0.09, 0.11)  # was the handle's length, now WHISK_HEIGHT - head_len
        self.handle_len = WHISK_HEIGHT - self.head_len
        self.whisk_xy = np.array([self.base_x + self.sign * rng.uniform(0.0, 0.06), rng.uniform(-0.17, -0.11)])
        # The handle points toward the bowl arm's side, within +-25 degrees of straight at its base.
        self.grip_angle = float((0.0 if to_bowl_arm > 0 else np.pi) + rng.uniform(-0.45, 0.45))
        rng.uniform(-np.pi, np.pi)  # was where on its circle the head goes in, drawn and unobserved
        # The head goes in on the whisk's side of the bowl.
        self.stir_start = float(np.arctan2(*(self.whisk_xy - self.bowl_xy)[::-1]))
        self.bowl_yaw = self.grip_angle  # the handle along the bowl's +x

    @property
    def whisk_height(self) -> float:
        return self.head_len + self.handle_len

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        bowl = spec.worldbody.add_body(name="bowl", pos=[0, 0, 1])
        bowl.add_freejoint(name="bowl_free")
        # Body origin: the floor's centre on the table; the floor sits inside the wall ring.
        bowl.add_geom(name="bowl_floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, FLOOR_HALF],
                      size=[self.bowl_radius + WALL_THICK, FLOOR_HALF, 0], mass=self.bowl_mass * 0.4,
                      rgba=[0.9, 0.88, 0.8, 1], friction=[1.0, 0.005, 0.0001], condim=4,
                      contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        r_mid = self.bowl_radius + WALL_THICK / 2
        half_w = r_mid * np.tan(np.pi / WALL_SEGMENTS) + 0.001  # overlap at the joints
        for k in range(WALL_SEGMENTS):
            a = 2 * np.pi * k / WALL_SEGMENTS
            # The wall stands on the floor disc (same body, so no contact) and never touches the table:
            # only the floor does, which keeps the contact count (and the step time) low.
            wall_half_h = (self.bowl_height - 2 * FLOOR_HALF) / 2
            bowl.add_geom(name=f"bowl_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          pos=[r_mid * np.cos(a), r_mid * np.sin(a), 2 * FLOOR_HALF + wall_half_h],
                          quat=_yaw_quat(a), size=[WALL_THICK / 2, half_w, wall_half_h],
                          mass=self.bowl_mass * 0.6 / WALL_SEGMENTS, rgba=[0.92, 0.9, 0.82, 1],
                          friction=[1.5, 0.02, 0.001], condim=4, contype=WORLD_CONTYPE,
                          conaffinity=WORLD_CONAFFINITY)
        r_tab = self.bowl_radius + WALL_THICK + TAB_LEN / 2 - 0.001
        bowl.add_geom(name="bowl_handle", type=mujoco.mjtGeom.mjGEOM_BOX,
                      pos=[r_tab, 0, TAB_HEIGHT], size=[TAB_LEN / 2, TAB_HALF_W, TAB_HALF_T], mass=0.02,
                      rgba=[0.3, 0.5, 0.7, 1], friction=[1.5, 0.02, 0.001], condim=4,
                      contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        add_ring_stand(spec, "whisk_holder", self.whisk_xy, self.head_radius + HOLDER_CLEAR + HOLDER_WALL,
                       HOLDER_HEIGHT, HOLDER_SEGMENTS, HOLDER_WALL)
        whisk = spec.worldbody.add_body(name="whisk", pos=[0, 0, 1])
        whisk.add_freejoint(name="whisk_free")
        # Body origin at the bottom of the head; the whisk stands on its head.
        whisk.add_geom(name="whisk_head", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, self.head_len / 2],
                       size=[self.head_radius, self.head_len / 2, 0], mass=0.04, rgba=[0.75, 0.75, 0.8, 1],
                       friction=[1.0, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE,
                       conaffinity=WORLD_CONAFFINITY)
        whisk.add_geom(name="whisk_handle", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       pos=[0, 0, self.head_len + self.handle_len / 2], size=[HANDLE_RADIUS, self.handle_len / 2, 0],
                       mass=0.03, rgba=[0.2, 0.45, 0.75, 1], friction=[1.5, 0.02, 0.001], condim=4,
                       contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        for k in range(3):  # visual wire loops, so the head reads as a whisk in the images
            a = np.pi * k / 3
            whisk.add_geom(type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, pos=[0, 0, self.head_len / 2],
                           quat=_yaw_quat(a), size=[self.head_radius * 1.05, 0.0015, self.head_len * 0.55],
                           rgba=[0.85, 0.85, 0.9, 1], contype=0, conaffinity=0, mass=0.001)

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        for joint, xy, z, yaw in (("bowl_free", self.bowl_xy, TABLE_Z, self.bowl_yaw),
                                  ("whisk_free", self.whisk_xy, TABLE_Z, 0.0)):
            adr = m.jnt_qposadr[m.joint(joint).id]
            d.qpos[adr:adr + 3] = [*xy, z]
            d.qpos[adr + 3:adr + 7] = _yaw_quat(yaw)
        self.bowl_id = m.body("bowl").id
        self.bowl_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == self.bowl_id]
        self.head_geom = m.geom("whisk_head").id
        self._angle_sum = 0.0
        self._last_angle: float | None = None
        self._cycle_steps: list[int] = []

    # ---- detector ----------------------------------------------------------------------------
    def head_in_bowl(self) -> tuple[bool, np.ndarray]:
        """Is the head inside the bowl, and its offset from the bowl's axis in the table plane."""
        d = self.wc.data
        head = d.geom_xpos[self.head_geom]
        offset = head[:2] - d.xpos[self.bowl_id][:2]
        head_bottom = head[2] - self.head_len / 2
        rim = d.xpos[self.bowl_id][2] + self.bowl_height
        inside = head_bottom < rim and np.linalg.norm(offset) < self.bowl_radius
        return bool(inside), offset

    def detector_control_step(self, step: int) -> None:
        inside, offset = self.head_in_bowl()
        bowl_held = self.extra_monitors[0].held
        if not (self.held and bowl_held and inside) or np.linalg.norm(offset) < MIN_RADIUS:
            self._last_angle = None  # the next valid sample starts a new stretch
            return
        angle = float(np.arctan2(offset[1], offset[0]))
        if self._last_angle is not None:
            delta = (angle - self._last_angle + np.pi) % (2 * np.pi) - np.pi
            if abs(delta) <= MAX_STEP_ANGLE:
                self._angle_sum += delta
        self._last_angle = angle
        while revolutions(self._angle_sum) > len(self._cycle_steps):
            self._cycle_steps.append(step)

    @property
    def cycle_steps(self) -> list[int]:
        return self._cycle_steps

    def object_is_placed(self) -> tuple[bool, str]:
        axis_z = self.wc.data.xmat[self.object_id].reshape(3, 3)[2, 2]
        if axis_z < np.cos(MAX_TILT_UPRIGHT):
            return False, "the whisk is not standing upright"
        return True, ""

    def extra_details(self) -> dict:
        return {"bowl_arm": self.bowl_side, "angle_sum_turns": round(self._angle_sum / (2 * np.pi), 3)}

    # ---- expert ------------------------------------------------------------------------------
    def solve_waypoints(self) -> dict[str, dict[str, np.ndarray]]:
        """Bowl arm: "pre", "grasp" on the handle. Whisk arm: "pre", "grasp", "lift", "above" (over the
        bowl at the circle's start), "c0".."c11" (the circle at stirring depth)."""
        u = np.array([np.cos(self.grip_angle), np.sin(self.grip_angle)])
        tab = np.array([*(self.bowl_xy + TAB_GRASP_R * u), TABLE_Z + TAB_HEIGHT + TAB_GRASP_ABOVE])
        # Fingers close across the handle (perpendicular to u); both yaws of the symmetric gripper.
        yaw = self.grip_angle + np.pi / 2
        wps = {self.bowl_side: self.solve_first_reachable(
            [[("pre", tab + [0, 0, 0.08], top_down_rotation(y)), ("grasp", tab, top_down_rotation(y))]
             for y in (yaw, yaw + np.pi)], side=self.bowl_side)}

        tcp_above_bottom = self.whisk_height - GRASP_BELOW_TOP  # tcp height over the head's bottom
        grasp = np.array([*self.whisk_xy, TABLE_Z + tcp_above_bottom])
        stir_z = TABLE_Z + 2 * FLOOR_HALF + STIR_CLEARANCE + tcp_above_bottom
        carry_z = TABLE_Z + self.bowl_height + RIM_CLEARANCE + tcp_above_bottom
        circle = [self.bowl_xy + STIR_RADIUS * np.array([np.cos(a), np.sin(a)])
                  for a in self.stir_start + 2 * np.pi * np.arange(STIR_POINTS) / STIR_POINTS]
        points = [("pre", grasp + [0, 0, 0.08]), ("grasp", grasp), ("lift", np.array([*self.whisk_xy, carry_z])),
                  ("above", np.array([*circle[0], carry_z]))]
        points += [(f"c{k}", np.array([*c, stir_z])) for k, c in enumerate(circle)]
        wps[self.side] = self.solve_first_reachable(
            [[(k, p, top_down_rotation(y)) for k, p in points] for y in (np.pi / 2, -np.pi / 2, 0.0, np.pi)],
            side=self.side)
        return wps

    def _target(self, wps, whisk_key: str, whisk_grip: float, bowl_key: str, bowl_grip: float) -> np.ndarray:
        poses = {self.side: (wps[self.side][whisk_key], whisk_grip),
                 self.bowl_side: (wps[self.bowl_side][bowl_key], bowl_grip)}
        return self.arms_target(poses["left"], poses["right"])

    def expert_segments(self, wps: dict[str, dict[str, np.ndarray]], target_cycles: int) -> list[Segment]:
        closed, open_ = 0.0, GRIPPER_MAX

        def q(whisk_key, bowl_key="grasp", whisk_grip=closed, bowl_grip=closed):
            return self._target(wps, whisk_key, whisk_grip, bowl_key, bowl_grip)

        segs = [Segment(q("pre", "pre", open_, open_), 24, "reach"),
                Segment(q("grasp", "grasp", open_, open_), 12, "descend"),
                Segment(q("grasp"), 10, "grasp"),
                Segment(q("lift"), 12, "lift"),
                Segment(q("above"), 16, "carry"),
                Segment(q("c0"), 10, "dip")]
        for k in range(target_cycles):
            for j in range(1, STIR_POINTS + 1):
                segs.append(Segment(q(f"c{j % STIR_POINTS}"), STIR_STEP, f"circle {k + 1}",
                                    ends_cycle=j == STIR_POINTS))
        segs += [Segment(q("above"), 10, "raise"),
                 Segment(q("lift"), 16, "carry back"),
                 Segment(q("grasp"), 14, "place"),
                 Segment(q("grasp", "grasp", LOOSEN_GRIP), LOOSEN_STEPS, "release"),  # the bowl stays held
                 Segment(q("grasp", "grasp", open_, open_), 1, "release"),
                 Segment(q("pre", "pre", open_, open_), WITHDRAW_STEPS, "withdraw"),
                 Segment(home_joint_vector(), 20, "return"),
                 Segment(home_joint_vector(), 12, "rest")]
        return segs

