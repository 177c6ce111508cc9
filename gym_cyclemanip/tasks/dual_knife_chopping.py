"""Dual-knife chopping: each arm picks up the knife on its side, the two knives chop a board in turns,
N down-strokes in total, then both knives go back on their stands and the arms withdraw.

One cycle = one down-stroke of either knife onto the board (fixed to the table). The expert starts with
the left knife and then alternates: one knife rises while the other comes down, as in the
reference. Alternation is the expert's style, not a success criterion: the count is the total.

Counted per knife from contacts only, then summed: the blade touching the board, sampled every physics
substep while the blade is within reach of the board, through a hysteresis state machine (onset after
2 substeps in contact, release after 15 without; notes A.3). A stroke counts only while that knife is
held (a dropped knife landing on the board is not a chop), and a knife re-arms only after its blade has
risen 1 cm above where it touched (the knife-height cross-check), so a blade resting or trembling on the
board counts once. The expert lifts each blade 6 cm between its strokes, aims 8 mm "into" the
board so that contact is certain (the depth measured from the held blade when each stroke starts: the
knife pitches in the grasp) and stays there 0.1 s. The report's details also give each knife's
`height_dips` (dips of >= 2 cm of the held blade, from its height alone), so that a count can be checked
against the motion.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import ARM_X, ARMS, SUBSTEPS, TABLE_Z
from gym_cyclemanip.tasks.base import CyclicTask
from gym_cyclemanip.tasks.knife import (
    GRASP_ABOVE_CENTRE,
    KNIFE_Y_RANGE,
    KnifeShape,
    StrokeCounter,
    add_knife,
    add_stand,
    box_aabb,
    height_dips,
    knife_axis,
    place_knife,
    stroke_depth_correction,
)

BOARD_HALF_Z = 0.01
CHOP_LIFT = 0.06  # the blade's edge rises this far above the board between strokes
CHOP_PRESS = 0.008  # the expert's blade target lies this far "into" the board; at 4 mm the bench's policy
#                    (docs/results_all_tasks.md) made strokes that ended 7-11 mm above the board
HALF_CHOP_STEPS = 7  # 0.35 s down (while the other knife goes up)
CHOP_HOLD_STEPS = 2  # ...then 0.1 s held on the board: a press that stays down a moment is a target the policy
#                      reaches, where one that turns straight back was rounded off short of it
MAX_TILT_UPRIGHT = np.deg2rad(20)
ON_STAND = 0.025  # at the end each knife must lie within this (xy) of where it started, i.e. on its stand


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


class DualKnifeChopping(CyclicTask):
    name = "dual_knife_chopping"
    gym_id = "DualKnifeChopping-v0"
    max_episode_steps = 380  # 1.5 x the expert's 252 steps at N = 8 (189 at N = 1, +9 per stroke; to the end condition)
    object_body = "knife_left"
    extra_held_bodies = ("knife_right",)
    bimanual = True
    arms = "both (one knife each; the left knife chops first)"
    templates = (
        "chop the board with both knives {count} in total, taking turns",
        "pick up the two knives and chop {count} altogether, alternating hands",
        "use both knives to chop the board {count}, starting with the {arm} knife",
        "take a knife in each hand, chop {count} in turns and put the knives back",
        "alternate the two knives and chop the board {count} in total, then return them to their stands",
    )
    counting_signal = ("blade/board contact onsets of each held knife (hysteresis, every 2 ms substep, "
                       "re-armed after a 1 cm rise), summed over both knives")
    end_condition_text = ("both knives were held, are released and stand upright (< 20 deg) on their stands "
                          "at rest, both arms are still and both grippers are above the knives")

    def sample_layout(self, rng: np.random.Generator) -> None:
        # The left knife always chops first. Drawn from the seed (as the base class draws the working arm),
        # which knife starts was a coin toss nothing in the observation shows (the two knives' layouts are
        # mirror images, and only one of five instructions names it), which a regression policy trained on
        # those demonstrations can only average (the bench's policy made one stroke too few in 20 of 48
        # episodes, its missed strokes shallow dips; docs/results_all_tasks.md). The seed's draw is still
        # made (in `CyclicTask.__init__`), so every layout is the one the seed gave before.
        self.side, self.sign, self.base_x = "left", 1.0, -ARM_X
        self.shapes = {side: KnifeShape.sample(rng) for side in ARMS}
        self.board_half = np.array([rng.uniform(0.17, 0.19), rng.uniform(0.065, 0.08), BOARD_HALF_Z])
        self.board_xy = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.01)])
        self.knife_xy, self.knife_yaw, self.chop_xy = {}, {}, {}
        for side in ARMS:
            sign = 1.0 if side == "left" else -1.0  # toward the centre
            # Each knife lies in front of its arm, blade pointing to the centre line, its tip turned
            # (if at all) away from the board, which starts >= 4 cm behind the knives.
            self.knife_xy[side] = np.array([-sign * 0.30 + rng.uniform(-0.02, 0.02), rng.uniform(*KNIFE_Y_RANGE)])
            self.knife_yaw[side] = (0.0 if side == "left" else np.pi) - sign * float(rng.uniform(0.0, 0.15))
            # The grasp point (tcp) when chopping; the blade then lies over the board's own half.
            self.chop_xy[side] = np.array([self.board_xy[0] - sign * rng.uniform(0.21, 0.23),
                                           self.board_xy[1] + rng.uniform(-0.02, 0.02)])

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        # The board is fixed to the table (as on a non-slip mat): strokes cannot shove it, and a static
        # geom adds no board/table contacts to the physics (the speed target).
        spec.worldbody.add_geom(name="board_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(self.board_half),
                                pos=[*self.board_xy, TABLE_Z + BOARD_HALF_Z], rgba=[0.72, 0.55, 0.35, 1],
                                friction=[1.0, 0.005, 0.0001], condim=4, contype=WORLD_CONTYPE,
                                conaffinity=WORLD_CONAFFINITY)
        for side in ARMS:
            shape = self.shapes[side]
            add_knife(spec, f"knife_{side}", shape)
            add_stand(spec, f"stand_{side}", self.knife_xy[side], self.knife_yaw[side], shape)

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        for side in ARMS:
            place_knife(m, d, f"knife_{side}", self.knife_xy[side], self.knife_yaw[side], self.shapes[side])
        self.board_geom = m.geom("board_geom").id
        self.knife_ids = {side: m.body(f"knife_{side}").id for side in ARMS}

        def board_aabb() -> tuple[np.ndarray, np.ndarray]:
            return box_aabb(self.wc.data, self.board_geom, self.board_half)

        self.counters = {side: StrokeCounter(self.wc, m.geom(f"knife_{side}_blade").id, self.shapes[side].blade_half,
                                             self.board_geom, board_aabb, target_static=True) for side in ARMS}
        self._blade_heights: dict[str, list[float]] = {side: [] for side in ARMS}  # held, over the board

    # ---- detector ----------------------------------------------------------------------------
    def _knife_held(self, side: str) -> bool:
        # The key object's monitor samples the left knife, the extra monitor the right one (per control step).
        return self.held if side == "left" else self.extra_monitors[0].held

    def substep_hook(self):
        near = [c.begin_control_step() for c in self.counters.values()]
        # Neither blade can reach the board in the coming 50 ms: the substeps run inside MuJoCo.
        return self._on_substep if any(near) else None

    def _on_substep(self, i: int) -> None:
        index = self.step_count * SUBSTEPS + i + 1  # substeps since the start, this one included
        for side, counter in self.counters.items():
            counter.substep(index, allowed=self._knife_held(side))

    def detector_control_step(self, step: int) -> None:
        for side, counter in self.counters.items():
            counter.end_control_step(SUBSTEPS)
            if self._knife_held(side) and counter.over_target():
                self._blade_heights[side].append(counter.blade_low())

    @property
    def cycle_steps(self) -> list[int]:
        onsets = sorted(s for c in self.counters.values() for s in c.onsets)
        return [(s - 1) // SUBSTEPS + 1 for s in onsets]

    def extra_details(self) -> dict:
        return {"arm": "both", "first_arm": self.side,
                **{f"strokes_{side}": len(c.onsets) for side, c in self.counters.items()},
                **{f"height_dips_{side}": height_dips(h) for side, h in self._blade_heights.items()}}

    def object_is_placed(self) -> tuple[bool, str]:
        d = self.wc.data
        for side, body in self.knife_ids.items():
            if d.xmat[body].reshape(3, 3)[2, 2] < np.cos(MAX_TILT_UPRIGHT):
                return False, f"the {side} knife does not stand upright"
            if np.linalg.norm(d.xpos[body][:2] - self.knife_xy[side]) > ON_STAND:
                return False, f"the {side} knife is not back on its stand"
        return True, ""

    # ---- expert ------------------------------------------------------------------------------
    def solve_waypoints(self) -> dict[str, dict[str, np.ndarray]]:
        board_top = TABLE_Z + 2 * BOARD_HALF_Z
        wps = {}
        for side in ARMS:
            shape, yaw = self.shapes[side], self.knife_yaw[side]
            grasp = np.array([*(self.knife_xy[side] + shape.grasp_offset * knife_axis(yaw)),
                              shape.rest_centre_z + GRASP_ABOVE_CENTRE])
            chop_yaw = 0.0 if side == "left" else np.pi  # knife along x over the board, tip inward
            down = np.array([*self.chop_xy[side], board_top - CHOP_PRESS + shape.tcp_above_edge])
            points = (("pre", grasp + [0, 0, 0.10], 0.0), ("grasp", grasp, 0.0), ("lift", grasp + [0, 0, 0.10], 0.0),
                      ("up", down + [0, 0, CHOP_LIFT + CHOP_PRESS], chop_yaw - yaw),
                      ("down", down, chop_yaw - yaw), ("place", grasp + [0, 0, 0.004], 0.0))
            # Fingers close across the handle; both gripper yaws are tried, the first reachable wins.
            # Over the board the gripper turns by the knife's yaw change so that the knife lies along x.
            wps[side] = self.solve_first_reachable(
                [[(k, p, top_down_rotation(grip + turn)) for k, p, turn in points]
                 for grip in (yaw + np.pi / 2, yaw - np.pi / 2)], side=side)
        return wps

    def _aimed_stroke_q(self, wps, side: str) -> np.ndarray:
        """The `side` arm's "down" joints with the depth corrected for the held knife's pitch, measured when
        the stroke starts (the knife in the air, at "up"; `knife.stroke_depth_correction`). Planned once at
        reset, the noisy expert kept 8 of 16 attempts at N = 8 and 0.01 rad; aimed per stroke, 14."""
        if not self._knife_held(side):
            return wps[side]["down"]
        dz = stroke_depth_correction(self.wc.tcp(side)[2], self.counters[side].blade_low(), self.shapes[side])
        return self.shifted_q(side, wps[side]["down"], [0.0, 0.0, dz])

    def expert_segments(self, wps: dict[str, dict[str, np.ndarray]], target_cycles: int) -> list[Segment]:
        closed = 0.0

        def both(left_key, right_key):
            return self.both_target(wps, left_key, closed, right_key, closed)

        def stroke(left_key, right_key, side, cache):
            """Both arms' targets with `side`'s "down" aimed when the stroke starts (kept for its hold)."""
            def target():
                if "q" not in cache:
                    cache["q"] = self._aimed_stroke_q(wps, side)
                keys = {"left": left_key, "right": right_key}
                q = {s: cache["q"] if s == side else wps[s][keys[s]] for s in ARMS}
                return self.arms_target((q["left"], closed), (q["right"], closed))
            return target

        segs = self.pick_segments_both(wps) + [Segment(both("lift", "lift"), 12, "lift"),
                                               Segment(both("up", "up"), 20, "carry")]
        order = [self.side if k % 2 == 0 else _other(self.side) for k in range(target_cycles)]
        pose = {"left": "up", "right": "up"}
        for k, side in enumerate(order):
            pose[side] = "down"
            if k > 0:
                pose[order[k - 1]] = "up"  # the other knife rises while this one comes down
            aimed = stroke(pose["left"], pose["right"], side, {})
            segs.append(Segment(aimed, HALF_CHOP_STEPS, f"chop {k + 1}"))
            segs.append(Segment(aimed, CHOP_HOLD_STEPS, f"chop {k + 1}", ends_cycle=True))
        segs.append(Segment(both("up", "up"), HALF_CHOP_STEPS, "raise"))
        segs.append(Segment(both("lift", "lift"), 20, "carry back"))
        return segs + self.put_back_segments_both(wps, "place", 12)
