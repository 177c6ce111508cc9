"""Chemical mixing: one arm takes a dropper out of its stand, adds DROPS drops to the flask standing on
the table and puts the dropper back; meanwhile the other arm comes to grasp the flask by its clamp, lifts
it, shakes it N times, sets it back down, and both arms withdraw.

The flask is held by a clamp tab on its neck (fingers across the tab, palm outside the flask), which
leaves its mouth open from above for the dropper.

One cycle is one shake: the flask tips sideways (a 20-degree roll about the clamp's axis) while
rising, then swings back upright while coming down, as in bottle shaking. It is counted the same way,
from the held flask's pose only: the horizontal part of its axis, projected on its principal
direction, gives a signed tilt whose peaks with prominence >= SHAKE_PROMINENCE (about 7 degrees of
swing) are the shakes (`bottle_shaking.HeldTiltShakes`); the drops never tilt it.

A drop is a dip of the held dropper's tip to within DROP_LOW above the flask's mouth, over the mouth
(within its radius), re-armed only once the tip has risen above DROP_REARM; the counter is a hysteresis
on the tip's height, sampled each control step (a dip lasts several). The end condition includes the
recipe: exactly DROPS drops, besides both objects released and at rest (the flask upright on the table,
the dropper back in its stand) and both grippers withdrawn.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from gym_cyclemanip.expert import ExpertPlanningError, Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import GRIPPER_MAX, WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import SUBSTEPS, TABLE_Z, add_ring_stand
from gym_cyclemanip.tasks.base import WITHDRAW_STEPS, CyclicTask
from gym_cyclemanip.tasks.bottle_shaking import HeldTiltShakes
from gym_cyclemanip.workcell import home_joint_vector

DROPS = 3  # the recipe: every episode adds exactly three drops
NECK_RADIUS = 0.012
NECK_LEN = 0.05
TAB_LEN = 0.075  # the clamp tab, from the neck's surface outward
TAB_HALF_W = 0.01
TAB_HALF_T = 0.006
TAB_GRASP_OUT = 0.055  # the flask arm's tcp is this far from the flask's axis, on the tab
TAB_GRASP_ABOVE = 0.006
TUBE_RADIUS = 0.004
TUBE_LEN = 0.08
BULB_RADIUS = 0.009
BULB_LEN = 0.035
BULB_GRASP_BELOW = 0.012  # the dropper is held this far below the bulb's top
STAND_CLEAR = 0.004  # gap between the dropper's tube and its stand's ring
STAND_HEIGHT = 0.03
DROP_HOVER = 0.03  # the expert's dropper tip waits this far above the mouth (at 2.5 cm, 5 mrad of
#                    joint jitter on both arms dipped a waiting tip below DROP_LOW, an extra drop, in 5
#                    of 48 episodes; 1 at 3 cm)...
HOVER_APPROACH = 0.015  # ...which it reaches from this much higher: carried straight to the hover point
#                         from the stand (5 cm lower), the tip came in from below and 5 mrad of jitter
#                         dipped it under DROP_LOW over the mouth on arrival, an extra drop (1 of 48)
DROP_DIP = 0.006  # ...and dips to this far above it for each drop,
DIP_DWELL = 3  # ...staying there this many control steps: 5 mrad of jitter on both arms moves the tip and
#                the mouth (the flask arm rocks the held flask on the table, up to 5 degrees) by several mm,
#                and dips that only touched bottom (4 mm above the mouth) passed 15-21 mm from its axis
#                in one episode of 48 (1 drop of 3; the mouth's radius is 12 mm)
MAX_REAIM = 0.03  # the expert re-aims the dropper at the mouth by at most this much (see `_reaimed_dropper_q`)
DROPPER_SETTLE_STEPS = 36  # control steps before the dropper arm closes on the dropper (reach, descend)
MIN_LEAN = np.deg2rad(2)  # a settled dropper leaning less than this is taken as upright
DROP_LOW = 0.012  # a drop: the tip comes within this height above the mouth, over it
DROP_REARM = 0.02  # the next drop needs the tip back above this height first
SHAKE_LIFT = 0.08  # the flask is lifted this far before shaking
SHAKE_TILT = np.deg2rad(20)
SHAKE_RISE = 0.04
HALF_SHAKE_STEPS = 8
MAX_TILT_UPRIGHT = np.deg2rad(15)


def _yaw_quat(yaw: float) -> list[float]:
    return [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


class ChemicalMixing(CyclicTask):
    name = "chemical_mixing"
    gym_id = "ChemicalMixing-v0"
    max_episode_steps = 540  # 1.37 x the expert's 395 steps at N = 8 (267 + 16 per shake; 283 at N = 1)
    object_body = "flask"
    extra_held_bodies = ("dropper",)
    bimanual = True
    arms = ("both (one adds the drops to the flask standing on the table, the other then grasps the flask and "
            "shakes it; which is which from the seed)")
    templates = (
        "add three drops to the flask with the dropper, then shake the flask {count}",
        "use the dropper to put three drops in the flask and shake it {count}",
        "hold the flask, add three drops, then shake the flask {count} and set it down",
        "with the {arm} arm hold the flask while the other adds three drops; then shake it {count}",
        "make three precise drops into the flask, then shake the flask {count}",
    )
    counting_signal = ("peaks of the held flask's signed tilt (its axis' horizontal part, projected on its "
                       "principal direction); drops counted from the dropper tip's dips over the mouth")
    end_condition_text = (f"exactly {DROPS} drops were added; the flask was lifted, is released and stands "
                          "upright (< 15 deg) at rest on the table; the dropper is released, back in its "
                          "stand and at rest; both arms are still and both grippers are above the objects")

    def sample_layout(self, rng: np.random.Generator) -> None:
        # self.side (from the base class) holds and shakes the flask; the other arm handles the dropper.
        self.dropper_side = "right" if self.side == "left" else "left"
        to_flask_arm = 1.0 if self.side == "right" else -1.0  # +x toward the flask arm's base
        self.body_radius = float(rng.uniform(0.028, 0.033))
        self.body_height = float(rng.uniform(0.05, 0.065))
        self.flask_mass = float(rng.uniform(0.08, 0.13))
        # Near the centre line: the dropper arm must reach over the mouth from the other side.
        self.flask_xy = np.array([to_flask_arm * rng.uniform(0.0, 0.05), rng.uniform(-0.1, -0.04)])
        # The clamp tab points toward the flask arm's side, within +-25 degrees.
        self.tab_angle = float((0.0 if to_flask_arm > 0 else np.pi) + rng.uniform(-0.45, 0.45))
        self.stand_xy = np.array([-to_flask_arm * rng.uniform(0.12, 0.2), rng.uniform(-0.14, -0.06)])

    @property
    def mouth_z_rest(self) -> float:
        return TABLE_Z + self.body_height + NECK_LEN

    @property
    def dropper_height(self) -> float:
        return TUBE_LEN + BULB_LEN

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        flask = spec.worldbody.add_body(name="flask", pos=[0, 0, 1])
        flask.add_freejoint(name="flask_free")
        # Body origin at the mouth (the top of the neck, on its axis), +x along the clamp tab: the flask's pose
        # in environment_state then says where the dips go and where the tab is, whatever the seed drew for
        # its height and the tab's direction. (With the origin at the bottom and the tab at a random angle in
        # an unrotated frame, neither was observable: a state policy could only aim at their average, the
        # mouth +-7.5 mm in height against a 6 mm margin, the tab grasp +-2.3 cm sideways.)
        # Body, neck and the clamp tab are one rigid body.
        bottom = -(self.body_height + NECK_LEN)
        glass = dict(friction=[1.0, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        flask.add_geom(name="flask_body", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, bottom + self.body_height / 2],
                       size=[self.body_radius, self.body_height / 2, 0], mass=self.flask_mass * 0.75,
                       rgba=[0.7, 0.85, 0.95, 1], **glass)
        flask.add_geom(name="flask_neck", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       pos=[0, 0, -NECK_LEN / 2], size=[NECK_RADIUS, NECK_LEN / 2, 0],
                       mass=self.flask_mass * 0.15, rgba=[0.7, 0.85, 0.95, 1], **glass)
        flask.add_geom(name="flask_liquid", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       pos=[0, 0, bottom + self.body_height * 0.35], size=[self.body_radius * 1.01, self.body_height * 0.3, 0],
                       rgba=[0.3, 0.7, 0.4, 1], contype=0, conaffinity=0, mass=0.001)  # visual only
        r_tab = NECK_RADIUS + TAB_LEN / 2 - 0.001
        flask.add_geom(name="flask_clamp", type=mujoco.mjtGeom.mjGEOM_BOX,
                       pos=[r_tab, 0, -NECK_LEN / 2],
                       size=[TAB_LEN / 2, TAB_HALF_W, TAB_HALF_T], mass=self.flask_mass * 0.1,
                       rgba=[0.25, 0.25, 0.3, 1], friction=[1.5, 0.02, 0.001], condim=4,
                       contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)

        # The dropper's stand: a fixed ring on the table (boxes around the tube, no joint).
        add_ring_stand(spec, "dropper_stand", self.stand_xy, TUBE_RADIUS + STAND_CLEAR + 0.002, STAND_HEIGHT, 8)
        dropper = spec.worldbody.add_body(name="dropper", pos=[0, 0, 1])
        dropper.add_freejoint(name="dropper_free")
        # Body origin at the tube's tip.
        dropper.add_geom(name="dropper_tube", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, TUBE_LEN / 2],
                         size=[TUBE_RADIUS, TUBE_LEN / 2, 0], mass=0.006, rgba=[0.85, 0.9, 0.95, 1],
                         friction=[1.0, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE,
                         conaffinity=WORLD_CONAFFINITY)
        dropper.add_geom(name="dropper_bulb", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                         pos=[0, 0, TUBE_LEN + BULB_LEN / 2], size=[BULB_RADIUS, BULB_LEN / 2, 0], mass=0.008,
                         rgba=[0.8, 0.2, 0.2, 1], friction=[1.5, 0.02, 0.001], condim=4,
                         contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        for joint, xy, z, yaw in (("flask_free", self.flask_xy, self.mouth_z_rest, self.tab_angle),
                                  ("dropper_free", self.stand_xy, TABLE_Z, 0.0)):
            adr = m.jnt_qposadr[m.joint(joint).id]
            d.qpos[adr:adr + 3] = [*xy, z]
            d.qpos[adr + 3:adr + 7] = _yaw_quat(yaw)
        self.dropper_id = m.body("dropper").id
        self.shakes = HeldTiltShakes()
        self.drop_steps: list[int] = []
        self._drop_armed = True

    # ---- detector ----------------------------------------------------------------------------
    def tip_above_mouth(self) -> tuple[float, float]:
        """Dropper tip's height above the flask's mouth, and its horizontal distance from the mouth."""
        d = self.wc.data
        mouth = d.xpos[self.object_id]  # the flask's origin
        tip = d.xpos[self.dropper_id]
        return float(tip[2] - mouth[2]), float(np.linalg.norm(tip[:2] - mouth[:2]))

    def detector_control_step(self, step: int) -> None:
        dropper = self.extra_monitors[0]
        height, off = self.tip_above_mouth()
        # Re-armed by height only: a tip trembling across the rim while low is still the same dip
        # (re-armed also on leaving the mouth sideways, it counted 4 to 6 drops in 21 of 48 episodes
        # with 5 mrad of joint jitter).
        if height > DROP_REARM:
            self._drop_armed = True
        elif self._drop_armed and dropper.held and height < DROP_LOW and off <= NECK_RADIUS:
            self.drop_steps.append(step)
            self._drop_armed = False
        # Shakes: only while the flask is held (as for the bottle: what follows a release is not shaking).
        if self.held:
            self.shakes.add(self.wc.data.xmat[self.object_id].reshape(3, 3)[:, 2], step)

    @property
    def cycle_steps(self) -> list[int]:
        return self.shakes.cycle_steps

    def object_is_placed(self) -> tuple[bool, str]:
        if len(self.drop_steps) != DROPS:
            return False, f"{len(self.drop_steps)} drops were added, the recipe needs {DROPS}"
        axis_z = self.wc.data.xmat[self.object_id].reshape(3, 3)[2, 2]
        if axis_z < np.cos(MAX_TILT_UPRIGHT):
            return False, "the flask is not upright"
        return True, ""

    def extra_details(self) -> dict:
        return {"dropper_arm": self.dropper_side, "drops": len(self.drop_steps),
                "drop_steps": [int(s) for s in self.drop_steps]}

    # ---- expert ------------------------------------------------------------------------------
    def settled_dropper(self) -> tuple[np.ndarray, np.ndarray]:
        """The dropper's axis (unit, tip to bulb) and tip position once it has settled in its stand,
        simulated forward DROPPER_SETTLE_STEPS control steps from the current state with the arms held
        where they are (on a copy of the state; the expert's arms do not touch it before the grasp)."""
        d = copy.copy(self.wc.data)
        mujoco.mj_step(self.wc.model, d, nstep=DROPPER_SETTLE_STEPS * SUBSTEPS)
        return d.xmat[self.dropper_id].reshape(3, 3)[:, 2].copy(), d.xpos[self.dropper_id].copy()

    def solve_waypoints(self) -> dict[str, dict[str, np.ndarray]]:
        """Flask arm: "pre", "grasp" (on the clamp), "lift", "swing". Dropper arm: "pre", "grasp",
        "lift", "approach" (above "hover"), "hover" (tip over the mouth), "dip"."""
        u = np.array([np.cos(self.tab_angle), np.sin(self.tab_angle)])
        tab = np.array([*(self.flask_xy + TAB_GRASP_OUT * u),
                        TABLE_Z + self.body_height + NECK_LEN / 2 + TAB_GRASP_ABOVE])
        lift = tab + [0, 0, SHAKE_LIFT]
        candidates = []
        # Fingers close across the tab (two yaws of the symmetric gripper); the shake rolls the gripper
        # about the clamp's axis, so the flask swings sideways, to whichever side the wrist reaches.
        for yaw, tilt in ((self.tab_angle + np.pi / 2, SHAKE_TILT), (self.tab_angle - np.pi / 2, SHAKE_TILT),
                          (self.tab_angle + np.pi / 2, -SHAKE_TILT), (self.tab_angle - np.pi / 2, -SHAKE_TILT)):
            upright = top_down_rotation(yaw)
            swing = _axis_angle(np.array([*u, 0.0]), tilt) @ upright
            candidates.append([("pre", tab + [0, 0, 0.08], upright), ("grasp", tab, upright),
                               ("lift", lift, upright), ("swing", lift + [0, 0, SHAKE_RISE], swing)])
        wps = {self.side: self.solve_first_reachable(candidates, side=self.side)}
        # The dropper stands on its 4 mm tube tip and leans against its stand's ring (8-9 degrees) within
        # the first second, before the gripper gets there. Grasped at the stand's axis, its bulb was 1.5 cm
        # off the grasp point (0.6-0.8 cm of it along the pads' 2.4 cm width, where they cannot centre it), and
        # with 5 mrad of jitter the closing pads pushed it out sideways (3 of 48 episodes: no drop) or held
        # it off-centre and tilted, its tip then caught the stand's ring when put back and it fell out
        # (4 of 48). Closing slowly does not help: pushed upright slowly, it swivels round the ring to the
        # pads' open side. So the expert grasps the dropper where it will be: the settled pose is simulated
        # forward (nothing touches the dropper before the grasp), the fingers close across the lean (the
        # leaning bulb lies along both pads, nothing pushes it over) and every later waypoint carries the
        # held dropper's tip offset, so that the tip goes where an upright one would.
        axis, tip = self.settled_dropper()
        held = (self.dropper_height - BULB_GRASP_BELOW) * axis  # tcp minus the dropper's tip, while held
        lean = float(np.arctan2(axis[1], axis[0]))
        if np.linalg.norm(axis[:2]) < np.sin(MIN_LEAN):
            held, tip, lean = np.array([0.0, 0.0, held @ axis]), np.array([*self.stand_xy, TABLE_Z]), 0.0
        grasp = tip + held
        mouth = np.array([*self.flask_xy, self.mouth_z_rest])
        self._planned_mouth, self._planned_held = mouth, held
        hover = mouth + [0, 0, DROP_HOVER] + held
        points = [("pre", grasp + [0, 0, 0.06]), ("grasp", grasp),
                  ("lift", grasp + [0, 0, STAND_HEIGHT + 0.05]),
                  ("approach", hover + [0, 0, HOVER_APPROACH]), ("hover", hover),
                  ("dip", mouth + [0, 0, DROP_DIP] + held)]
        candidates = [[(k, p, top_down_rotation(y)) for k, p in points]
                      for y in lean + np.array([0.5, -0.5, 0.0, 1.0]) * np.pi]
        try:
            wps[self.dropper_side] = self.solve_first_reachable(candidates, side=self.dropper_side)
        except ExpertPlanningError:  # "approach" out of reach: carry the dropper straight to "hover"
            wps[self.dropper_side] = self.solve_first_reachable(
                [[c for c in cand if c[0] != "approach"] for cand in candidates], side=self.dropper_side)
            wps[self.dropper_side]["approach"] = wps[self.dropper_side]["hover"]
        return wps

    def _target(self, wps, flask_key: str | None, flask_grip: float, dropper_key: str | None,
                dropper_grip: float, reaim: bool = False) -> np.ndarray:
        """Both arms' target; an arm whose key is None waits at home, open."""
        dropper_q = None if dropper_key is None else (
            self._reaimed_dropper_q(wps, dropper_key) if reaim else wps[self.dropper_side][dropper_key])
        poses = {self.side: None if flask_key is None else (wps[self.side][flask_key], flask_grip),
                 self.dropper_side: None if dropper_q is None else (dropper_q, dropper_grip)}
        return self.arms_target(poses["left"], poses["right"])

    def _reaimed_dropper_q(self, wps, key: str) -> np.ndarray:
        """The dropper arm's joints for waypoint `key`, moved by where the mouth and the held dropper's tip
        are now against where the plan put them (at most MAX_REAIM).

        Planned once at reset, the dips went where the mouth had been: 5 mrad of joint noise on the flask
        arm rocks the held flask by several mm, and a policy's slightly off grasp tilts it by 5 degrees
        (the mouth 1-3 cm away), so the expert's noise-injected episodes missed the mouth (45% of them
        kept at 0.02 rad) and its data never showed a dip that follows the mouth; the policy's dips then
        landed 1.5-2.5 cm off in most unseen episodes. Re-aimed when each carry, hover and dip starts,
        the demonstrations correct for what moved."""
        side, planned = self.dropper_side, wps[self.dropper_side][key]
        if not self.extra_monitors[0].held:
            return planned
        d = self.wc.data
        mouth = d.xpos[self.object_id].copy()  # the flask's origin
        held = self.wc.tcp(side) - d.xpos[self.dropper_id]
        shift = (mouth - self._planned_mouth) + (held - self._planned_held)
        shift *= min(1.0, MAX_REAIM / max(float(np.linalg.norm(shift)), 1e-9))
        return self.shifted_q(side, planned, shift)

    def expert_segments(self, wps: dict[str, dict[str, np.ndarray]], target_cycles: int) -> list[Segment]:
        closed, open_ = 0.0, GRIPPER_MAX

        def q(flask_key, dropper_key, flask_grip=closed, dropper_grip=closed):
            return self._target(wps, flask_key, flask_grip, dropper_key, dropper_grip)

        def aimed(dropper_key):  # the dropper over the mouth: re-aimed when the segment starts
            return lambda: self._target(wps, None, open_, dropper_key, closed, reaim=True)

        # The flask stands free on the table while the drops go in; the flask arm waits at home and
        # grasps the clamp only once the dropper is on its way back. Held during the drops (as first
        # built), a policy's flask arm drifted 2-3 cm while the other arm took the dropper and dragged
        # the flask 1-6 cm off where the dips went (traced on unseen seeds: 12.5% success).
        segs = [Segment(q(None, "pre", open_, open_), 24, "reach"),
                Segment(q(None, "grasp", open_, open_), 12, "descend"),
                Segment(q(None, "grasp", open_, closed), 10, "grasp"),
                Segment(q(None, "lift", open_, closed), 12, "take dropper"),
                Segment(aimed("approach"), 14, "carry dropper"),
                Segment(aimed("hover"), 6, "carry dropper")]
        for k in range(DROPS):
            segs += [Segment(aimed("dip"), 5, f"drop {k + 1}"),
                     Segment(aimed("dip"), DIP_DWELL, f"drop {k + 1}"),
                     Segment(aimed("hover"), 5, f"drop {k + 1}")]
        segs += [Segment(q("pre", "lift", open_, closed), 20, "return dropper"),
                 Segment(q("pre", "grasp", open_, closed), 14, "stand dropper"),
                 Segment(q("grasp", "grasp", open_, open_), 12, "release dropper"),
                 Segment(q("grasp", "pre", closed, open_), WITHDRAW_STEPS, "grasp flask"),
                 Segment(q("lift", None), 16, "lift flask")]  # the dropper arm goes home meanwhile
        for k in range(target_cycles):
            segs.append(Segment(q("swing", None), HALF_SHAKE_STEPS, f"shake {k + 1}"))
            segs.append(Segment(q("lift", None), HALF_SHAKE_STEPS, f"shake {k + 1}", ends_cycle=True))
        segs += [Segment(q("grasp", None), 16, "place"),
                 Segment(q("grasp", None, open_), 8, "release"),
                 Segment(q("pre", None, open_), WITHDRAW_STEPS, "withdraw"),
                 Segment(home_joint_vector(), 20, "return"),
                 Segment(home_joint_vector(), 12, "rest")]
        return segs
