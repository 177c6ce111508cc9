"""Carrot cutting: one arm holds a carrot down on a board while the other takes a knife from its stand
and cuts the carrot N times, moving along it between cuts; then the knife goes back on its stand, the
carrot is let go and both arms withdraw.

Which arm cuts is drawn from the seed (its knife lies on its side of the table); the other arm grips the
carrot's far end on the board (fixed to the table). One cycle = one cut: the blade, held across the
carrot, comes down onto it and rises again; the expert starts near the carrot's tip and moves CUT_STEP
toward the holding hand after each cut, as one slices a carrot. A rigid simulated carrot cannot be
severed, so a cut is the blade pressing onto it from above. Moving along the carrot is the expert's
style, not a success criterion: the count is what is checked.

Counted from contacts only: the blade touching the carrot, sampled every physics substep while the
blade is within reach, through a hysteresis state machine (onset after 2 substeps in contact, release
after 15 without; notes A.3), cross-checked by the knife's height: after a cut the blade must rise 1 cm
above where it touched before the next contact can count, so a blade resting, sawing or trembling on
the carrot counts once. A cut counts only while the knife is held and the carrot is held down by the
other arm (a knife dropped on the carrot, or a cut on a loose carrot, is not a cut). The report's details
also give `height_dips`, the held blade's dips of >= 2 cm over the carrot counted from its height alone,
so that a count can be checked against the knife's motion (they agree on expert cuts; strokes that stop
short of the carrot dip without counting). The expert lifts
the blade 5 cm above the carrot between cuts and presses the middle of its edge 4 mm "into" it so that
contact is certain, the depth measured from the held blade when each cut starts (the knife pitches in the
grasp, and the blade's middle, over the carrot, then rides higher than its ends: with 0.01 rad of joint
noise the plan made once at reset kept 3 of 16 attempts at N = 8, aimed per cut 16).
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.expert import ExpertPlanningError, Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import SUBSTEPS, TABLE_Z
from gym_cyclemanip.tasks.base import CyclicTask
from gym_cyclemanip.tasks.knife import (
    GRASP_ABOVE_CENTRE,
    KNIFE_Y_RANGE,
    KnifeShape,
    StrokeCounter,
    add_knife,
    add_stand,
    edge_middle_z,
    height_dips,
    knife_axis,
    place_knife,
    stroke_depth_correction,
)

BOARD_HALF = (0.15, 0.06, 0.01)
CUT_LIFT = 0.05  # the blade's edge rises this far above the carrot between cuts
CUT_PRESS = 0.008  # the expert's blade target lies this far "into" the carrot; at 4 mm the bench's policy
#                   made first cuts that stopped at the carrot's top (0.2-0.4 mm below it, no contact), as
#                   dual-knife chopping's did on the board at 4 mm
CUT_HOLD_STEPS = 2  # ...held there 0.1 s: a cut that stays down a moment is a target the policy reaches, where
#                     one that turns straight back is rounded off short of it (dual-knife chopping's lesson)
CUT_STEP = 0.01  # the knife moves this far along the carrot between cuts
FIRST_CUT = 0.02  # the first cut is this far from the carrot's tip
MAX_CUTS = 8  # the expert plans this many cut positions (N = 1..8)
HALF_CUT_STEPS = 7  # 0.35 s down, 0.35 s up
SHIFT_STEPS = 4
HOLD_ABOVE_BOARD = 0.034  # holder tcp above the board: its pads (3 cm below the tcp) clear the board
HOLD_FROM_END = 0.025  # the holder grips the carrot this far from its end
MAX_TILT_UPRIGHT = np.deg2rad(20)
ON_STAND = 0.025


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


class CarrotCutting(CyclicTask):
    name = "carrot_cutting"
    gym_id = "CarrotCutting-v0"
    max_episode_steps = 460  # 1.38 x the expert's 333 steps at N = 8 (measured: 193 at N = 1, +20 per cut)
    max_cycles = MAX_CUTS
    max_cycles_reason = f"the carrot has room for {MAX_CUTS} cuts {CUT_STEP * 100:g} cm apart"
    object_body = "knife"
    extra_held_bodies = ("carrot",)
    bimanual = True
    arms = "both (the knife arm, drawn from the seed, cuts; the other holds the carrot down)"
    templates = (
        "cut the carrot {count} while holding it with the other hand",
        "hold the carrot down and slice it {count} with the knife",
        "use the {arm} arm to cut the carrot {count}, moving along it between cuts",
        "take the knife, cut the carrot {count} and put the knife back",
        "slice the carrot {count} with the knife in the {arm} hand, then return the knife to its stand",
    )
    counting_signal = ("blade/carrot contact onsets (hysteresis, every 2 ms substep, re-armed after a 1 cm rise "
                       "of the blade), only while the knife is held and the carrot is held down")
    end_condition_text = ("the knife was lifted, is released and stands upright (< 20 deg) on its stand at rest, "
                          "the carrot is released and at rest on the board, both arms are still and both "
                          "grippers are above the knife and the carrot")

    @property
    def holder(self) -> str:
        return _other(self.side)

    def sample_layout(self, rng: np.random.Generator) -> None:
        # self.side (drawn by the base class) is the knife arm; tip_dir points from the carrot's held
        # end toward its tip, i.e. toward the knife arm.
        self.tip_dir = 1.0 if self.side == "right" else -1.0
        self.knife_shape = KnifeShape.sample(rng)
        self.carrot_radius = float(rng.uniform(0.014, 0.018))
        self.carrot_half = float(rng.uniform(0.075, 0.09))  # half length of the capsule's straight part
        self.carrot_mass = float(rng.uniform(0.06, 0.1))
        self.carrot_xy = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.04, -0.01)])
        self.carrot_yaw = float(rng.uniform(-0.1, 0.1))  # of its axis from world x
        self.board_xy = self.carrot_xy + [rng.uniform(-0.02, 0.02), rng.uniform(-0.01, 0.01)]
        self.knife_xy = np.array([self.tip_dir * 0.30 + rng.uniform(-0.02, 0.02), rng.uniform(*KNIFE_Y_RANGE)])
        # Blade toward the centre line, its tip turned (if at all) away from the board (>= 3 cm behind).
        self.knife_yaw = (np.pi if self.side == "right" else 0.0) + self.tip_dir * float(rng.uniform(0.0, 0.15))

    @property
    def carrot_axis(self) -> np.ndarray:
        """Horizontal unit vector along the carrot, from its held end toward its tip."""
        return self.tip_dir * np.array([np.cos(self.carrot_yaw), np.sin(self.carrot_yaw)])

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        # The board is fixed to the table (as on a non-slip mat); a static geom adds no board/table
        # contacts to the physics (the speed target).
        spec.worldbody.add_geom(name="board_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOARD_HALF),
                                pos=[*self.board_xy, TABLE_Z + BOARD_HALF[2]], rgba=[0.72, 0.55, 0.35, 1],
                                friction=[1.0, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE,
                                conaffinity=WORLD_CONAFFINITY)
        carrot = spec.worldbody.add_body(name="carrot", pos=[0, 0, 1])
        carrot.add_freejoint(name="carrot_free")
        # Capsule along the body's z axis; placed lying along the carrot axis. condim 6 for rolling
        # resistance (1 mm: a nudge of 10 cm/s rolls ~1 cm): a real carrot is tapered and uneven, and a
        # perfect capsule without any kept rolling at the few cm/s a jittering hand's release gave it,
        # off the board and the table (26 of 48 episodes with 5 mrad of joint noise).
        carrot.add_geom(name="carrot_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                        size=[self.carrot_radius, self.carrot_half, 0], mass=self.carrot_mass,
                        rgba=[0.93, 0.5, 0.12, 1], friction=[1.5, 0.02, 0.001], condim=6,
                        contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        add_knife(spec, "knife", self.knife_shape)
        add_stand(spec, "knife_stand", self.knife_xy, self.knife_yaw, self.knife_shape)

    @property
    def board_top(self) -> float:
        return TABLE_Z + 2 * BOARD_HALF[2]

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        adr = m.jnt_qposadr[m.joint("carrot_free").id]
        d.qpos[adr:adr + 3] = [*self.carrot_xy, self.board_top + self.carrot_radius]
        # Capsule z -> world (cos yaw, sin yaw, 0): a quarter turn about y, then the yaw about z.
        q_yaw = np.array([np.cos(self.carrot_yaw / 2), 0, 0, np.sin(self.carrot_yaw / 2)])
        q_lay = np.array([np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, q_yaw, q_lay)
        d.qpos[adr + 3:adr + 7] = quat
        place_knife(m, d, "knife", self.knife_xy, self.knife_yaw, self.knife_shape)
        self.carrot_geom = m.geom("carrot_geom").id
        self.counter = StrokeCounter(self.wc, m.geom("knife_blade").id, self.knife_shape.blade_half,
                                     self.carrot_geom, self.carrot_aabb)
        self._blade_heights: list[float] = []  # the blade's lowest point while held over the carrot

    def carrot_aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """The carrot's world bounding box: the capsule's axis extent plus its radius on every axis."""
        d = self.wc.data
        axis = d.geom_xmat[self.carrot_geom].reshape(3, 3)[:, 2]
        return d.geom_xpos[self.carrot_geom].copy(), np.abs(axis) * self.carrot_half + self.carrot_radius

    def carrot_top(self) -> float:
        centre, half = self.carrot_aabb()
        return float(centre[2] + half[2])

    # ---- detector ----------------------------------------------------------------------------
    def substep_hook(self):
        # The blade cannot reach the carrot in the coming 50 ms: the substeps run inside MuJoCo.
        return self._on_substep if self.counter.begin_control_step() else None

    def _on_substep(self, i: int) -> None:
        # Both holds are sampled once per control step by the monitors; a cut's contact lasts many substeps.
        self.counter.substep(self.step_count * SUBSTEPS + i + 1, allowed=self.held and self.extra_monitors[0].held)

    def detector_control_step(self, step: int) -> None:
        self.counter.end_control_step(SUBSTEPS)
        if self.held and self.counter.over_target():
            self._blade_heights.append(self.counter.blade_low())


    @property
    def cycle_steps(self) -> list[int]:
        return [(s - 1) // SUBSTEPS + 1 for s in self.counter.onsets]

    def extra_details(self) -> dict:
        return {"knife_arm": self.side, "holder_arm": self.holder, "height_dips": height_dips(self._blade_heights)}

    def object_is_placed(self) -> tuple[bool, str]:
        d = self.wc.data
        if d.xmat[self.object_id].reshape(3, 3)[2, 2] < np.cos(MAX_TILT_UPRIGHT):
            return False, "the knife does not stand upright"
        if np.linalg.norm(d.xpos[self.object_id][:2] - self.knife_xy) > ON_STAND:
            return False, "the knife is not back on its stand"
        return True, ""

    # ---- expert ------------------------------------------------------------------------------
    def cut_point(self, k: int) -> np.ndarray:
        """Where cut k meets the carrot's axis (xy): FIRST_CUT from the tip, then CUT_STEP toward the hand."""
        tip = self.carrot_xy + (self.carrot_half + self.carrot_radius) * self.carrot_axis
        return tip - (FIRST_CUT + k * CUT_STEP) * self.carrot_axis

    def solve_waypoints(self) -> dict[str, dict[str, np.ndarray]]:
        shape, yaw = self.knife_shape, self.knife_yaw
        # Knife arm: the knife's own waypoints, then the cuts with the knife across the carrot, pointing
        # away from the robot, the carrot's axis under the middle of the blade.
        grasp = np.array([*(self.knife_xy + shape.grasp_offset * knife_axis(yaw)),
                          shape.rest_centre_z + GRASP_ABOVE_CENTRE])
        blade_mid = shape.handle_half_len + shape.blade_len / 2 - shape.grasp_offset
        cut_yaw = self.carrot_yaw + np.pi / 2
        cut_dir = knife_axis(cut_yaw)  # across the carrot, pointing away from the robot (+y)
        carrot_top = self.board_top + 2 * self.carrot_radius
        down_z = carrot_top - CUT_PRESS + shape.tcp_above_edge
        points = [("pre", grasp + [0, 0, 0.10], 0.0), ("grasp", grasp, 0.0), ("lift", grasp + [0, 0, 0.10], 0.0)]
        for k in range(MAX_CUTS):
            xy = self.cut_point(k) - blade_mid * cut_dir
            points += [(f"up{k}", np.array([*xy, down_z + CUT_PRESS + CUT_LIFT]), cut_yaw - yaw),
                       (f"down{k}", np.array([*xy, down_z]), cut_yaw - yaw)]
        points.append(("place", grasp + [0, 0, 0.004], 0.0))
        wps = {self.side: self.solve_first_reachable(
            [[(k, p, top_down_rotation(grip + turn)) for k, p, turn in points]
             for grip in (yaw + np.pi / 2, yaw - np.pi / 2)], side=self.side)}
        # Holder: grip the carrot's end from above, fingers across it.
        end = self.carrot_xy - (self.carrot_half + self.carrot_radius - HOLD_FROM_END) * self.carrot_axis
        hold = np.array([*end, self.board_top + HOLD_ABOVE_BOARD])
        hold_points = (("pre", hold + [0, 0, 0.10]), ("grasp", hold), ("place", hold))
        wps[self.holder] = self.solve_first_reachable(
            [[(k, p, top_down_rotation(grip)) for k, p in hold_points]
             for grip in (self.carrot_yaw + np.pi / 2, self.carrot_yaw - np.pi / 2)], side=self.holder)
        return wps

    def expert_segments(self, wps: dict[str, dict[str, np.ndarray]], target_cycles: int) -> list[Segment]:
        if target_cycles > MAX_CUTS:
            raise ExpertPlanningError(f"{self.name}: the expert plans at most {MAX_CUTS} cuts, asked {target_cycles}")
        closed = 0.0

        def knife_at(key: str, grip: float = closed) -> np.ndarray:
            poses = {self.side: (wps[self.side][key], grip), self.holder: (wps[self.holder]["grasp"], closed)}
            return self.arms_target(poses["left"], poses["right"])

        def aimed_cut(k: int):  # the cut's depth corrected for the knife's pitch when the cut starts
            def target() -> np.ndarray:
                q = wps[self.side][f"down{k}"]
                if self.held:
                    edge = edge_middle_z(self.wc.data, self.counter.blade_geom, self.knife_shape.blade_half)
                    dz = stroke_depth_correction(self.wc.tcp(self.side)[2], edge, self.knife_shape)
                    q = self.shifted_q(self.side, q, [0.0, 0.0, dz])
                poses = {self.side: (q, closed), self.holder: (wps[self.holder]["grasp"], closed)}
                return self.arms_target(poses["left"], poses["right"])
            return target

        segs = self.pick_segments_both(wps) + [Segment(knife_at("lift"), 12, "lift"),
                                               Segment(knife_at("up0"), 24, "carry")]
        for k in range(target_cycles):
            segs.append(Segment(aimed_cut(k), HALF_CUT_STEPS, f"cut {k + 1}"))
            segs.append(Segment(aimed_cut(k), CUT_HOLD_STEPS, f"cut {k + 1}"))
            segs.append(Segment(knife_at(f"up{k}"), HALF_CUT_STEPS, f"cut {k + 1}", ends_cycle=True))
            if k + 1 < target_cycles:
                segs.append(Segment(knife_at(f"up{k + 1}"), SHIFT_STEPS, f"move {k + 1}"))
        segs.append(Segment(knife_at("lift"), 20, "carry back"))
        return segs + self.put_back_segments_both(wps, "place", 12)

