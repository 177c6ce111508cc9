"""Roller rolling: both arms grasp a rolling pin by its handles, roll it forward and back on the table N
times, let go and withdraw.

The pin is two bodies: the handles and axle (`roller`, a free body the grippers hold) and the barrel
(`roller_barrel`, on a hinge about the axle), so the barrel really rolls on the table while the held
handles only translate. One cycle = the pin rolls away from the robot by ROLL_AMPLITUDE and back.

Counted from the pin's pose only: its displacement along the rolling axis (the horizontal direction
perpendicular to the pin's axis when the episode began), sampled once per control step but only while
both grippers hold the handles and the barrel touches the table, so that waving the pin in the air or
shoving it with one arm is not rolling. Peaks of that signal whose prominence is at least
ROLL_PROMINENCE are the cycles: 2 cm, a quarter of the expert's 8 cm roll, so that a roll half as long
(measured 3.6 cm, and a release while still rolling back cuts its last dip short) still counts, while
tremor and grasp slip (a few mm) never do. Both polarities are counted and the larger kept, so rolling
back-then-forward counts the same as forward-then-back (one polarity gives N, the other N - 1).
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.counting import PeakCounter
from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import ARMS, TABLE_Z
from gym_cyclemanip.tasks.base import CyclicTask

HANDLE_RADIUS = 0.013  # thinner than the barrel, so only the barrel touches the table
HANDLE_LEN = 0.12  # each handle, from the barrel's end outward
GRASP_ON_HANDLE = 0.06  # the grippers hold the middle of each handle
GRASP_ABOVE_AXLE = 0.01  # tcp above the axle: the pads (3 cm below the tcp) then clear the table by ~5 mm
ROLL_AMPLITUDE = 0.08  # the expert rolls the pin this far forward and back
ROLL_PROMINENCE = 0.02  # m along the rolling axis: a quarter of the expert's roll
HALF_ROLL_STEPS = 10  # 0.5 s forward, 0.5 s back
MAX_TILT_FLAT = np.deg2rad(10)  # at the end the pin's axis must lie this close to horizontal


class RollerRolling(CyclicTask):
    name = "roller_rolling"
    gym_id = "RollerRolling-v0"
    max_episode_steps = 390  # 1.5 x the expert's 259 steps at N = 8 (measured: 119 at N = 1, +20 per roll)
    object_body = "roller"
    arms = "both (each holds one handle of the rolling pin)"
    bimanual = True
    lift_detect = -np.inf  # the pin stays on the table: holding it is handling it
    templates = (
        "roll the rolling pin forward and back {count}",
        "grab the rolling pin with both hands and roll it back and forth {count}",
        "use both arms to roll the roller across the table and back {count}",
        "hold the roller by its handles, roll it forward and back {count}, then let go",
        "roll the pin {count} on the table and release it",
    )
    counting_signal = ("peaks of the rolling pin's displacement along its rolling axis, sampled while both "
                       "grippers hold it and its barrel touches the table")
    end_condition_text = ("the pin was held, is released, lies level (< 10 deg) at rest on the table, both "
                          "arms are still and both grippers are above it")

    def sample_layout(self, rng: np.random.Generator) -> None:
        self.barrel_radius = float(rng.uniform(0.026, 0.032))
        self.barrel_half = float(rng.uniform(0.11, 0.14))
        self.barrel_mass = float(rng.uniform(0.25, 0.4))
        self.handle_mass = float(rng.uniform(0.04, 0.06))
        self.xy = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.16, -0.11)])
        self.yaw = float(rng.uniform(-0.1, 0.1))  # of the pin's axis from world x

    @property
    def axis_xy(self) -> np.ndarray:
        return np.array([np.cos(self.yaw), np.sin(self.yaw)])

    @property
    def roll_xy(self) -> np.ndarray:
        """Horizontal unit vector perpendicular to the pin, pointing away from the robot (+y)."""
        return np.array([-np.sin(self.yaw), np.cos(self.yaw)])

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        roller = spec.worldbody.add_body(name="roller", pos=[0, 0, 1])
        roller.add_freejoint(name="roller_free")
        # Body frame: origin at the pin's centre, x along the axle.
        for sign, side in ((-1, "left"), (1, "right")):
            centre = sign * (self.barrel_half + HANDLE_LEN / 2)
            roller.add_geom(name=f"roller_handle_{side}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                            pos=[centre, 0, 0], quat=[np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0],
                            size=[HANDLE_RADIUS, HANDLE_LEN / 2, 0], mass=self.handle_mass,
                            rgba=[0.55, 0.35, 0.2, 1], friction=[1.5, 0.02, 0.001], condim=4,
                            contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        barrel = roller.add_body(name="roller_barrel")
        barrel.add_joint(name="roller_spin", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0],
                         damping=0.001)
        # condim 6 for rolling resistance (1 mm, wood on a floured table): without any, a pin let go
        # with the few cm/s a jittering release gives it rolled on until it left the table (6 of 48
        # episodes with 5 mrad of joint noise); held and pushed, 1 mm is ~3 mN m against the hands.
        barrel.add_geom(name="roller_barrel_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        quat=[np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0],
                        size=[self.barrel_radius, self.barrel_half, 0], mass=self.barrel_mass,
                        rgba=[0.85, 0.7, 0.5, 1], friction=[1.2, 0.005, 0.001], condim=6,
                        contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        # A visual stripe on the barrel, so that its rolling shows in the camera images.
        barrel.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, self.barrel_radius - 0.002],
                        size=[self.barrel_half * 0.98, 0.004, 0.0025], rgba=[0.5, 0.3, 0.15, 1],
                        contype=0, conaffinity=0, mass=0.001)

    def place_objects(self) -> None:
        m, d = self.wc.model, self.wc.data
        adr = m.jnt_qposadr[m.joint("roller_free").id]
        d.qpos[adr:adr + 3] = [*self.xy, TABLE_Z + self.barrel_radius]
        d.qpos[adr + 3:adr + 7] = [np.cos(self.yaw / 2), 0, 0, np.sin(self.yaw / 2)]
        self.barrel_geom = m.geom("roller_barrel_geom").id
        self.table_geom = m.geom("table").id
        self.handle_geoms = [m.geom(f"roller_handle_{s}").id for s in ARMS]
        self._start_xy = self.xy.copy()
        self._signal: list[float] = []
        self._sample_steps: list[int] = []
        self._peaks: list[int] = []

    # ---- detector ----------------------------------------------------------------------------
    def detector_control_step(self, step: int) -> None:
        wc = self.wc
        if not self.held:
            return
        pairs = wc.contact_pairs()
        if not all(wc.held_by(side, self.handle_geoms, pairs) for side in ARMS):
            return  # one arm alone shoving the pin is not the task
        if (min(self.barrel_geom, self.table_geom), max(self.barrel_geom, self.table_geom)) not in pairs:
            return  # lifted off the table: not rolling
        pos = wc.data.xpos[self.object_id][:2]
        self._signal.append(float((pos - self._start_xy) @ self.roll_xy))
        self._sample_steps.append(step)
        self._peaks = roll_peaks(np.array(self._signal))

    @property
    def cycle_steps(self) -> list[int]:
        return [self._sample_steps[p] for p in self._peaks]

    def extra_details(self) -> dict:
        return {"arm": "both"}

    def object_is_placed(self) -> tuple[bool, str]:
        axis = self.wc.data.xmat[self.object_id].reshape(3, 3)[:, 0]
        if abs(axis[2]) > np.sin(MAX_TILT_FLAT):
            return False, "the rolling pin does not lie level"
        return True, ""

    # ---- expert ------------------------------------------------------------------------------
    def grasp_point(self, side: str) -> np.ndarray:
        sign = -1.0 if side == "left" else 1.0
        along = sign * (self.barrel_half + GRASP_ON_HANDLE)
        return np.array([*(self.xy + along * self.axis_xy), TABLE_Z + self.barrel_radius + GRASP_ABOVE_AXLE])

    def solve_waypoints(self) -> dict[str, dict[str, np.ndarray]]:
        """Per arm: "pre", "grasp" (the roll's near end) and "far" (rolled forward)."""
        wps = {}
        forward = np.array([*(ROLL_AMPLITUDE * self.roll_xy), 0.0])
        for side in ARMS:
            grasp = self.grasp_point(side)
            points = (("pre", grasp + [0, 0, 0.10]), ("grasp", grasp), ("far", grasp + forward))
            # Fingers close across the handle; the gripper is symmetric, so both yaws are tried.
            wps[side] = self.solve_first_reachable(
                [[(k, p, top_down_rotation(yaw)) for k, p in points]
                 for yaw in (self.yaw + np.pi / 2, self.yaw - np.pi / 2)], side=side)
        return wps

    def expert_segments(self, wps: dict[str, dict[str, np.ndarray]], target_cycles: int) -> list[Segment]:
        q, closed = self.both_target, 0.0
        segs = self.pick_segments_both(wps)
        for k in range(target_cycles):
            segs.append(Segment(q(wps, "far", closed), HALF_ROLL_STEPS, f"roll {k + 1}"))
            segs.append(Segment(q(wps, "grasp", closed), HALF_ROLL_STEPS, f"roll {k + 1}", ends_cycle=True))
        return segs + self.put_back_segments_both(wps, "grasp", 4)


def roll_peaks(signal: np.ndarray) -> list[int]:
    """Indices of counted rolls in a series of displacements along the rolling axis (m)."""
    if len(signal) < 3:
        return []
    counter = PeakCounter(prominence=ROLL_PROMINENCE, min_distance=3)
    up, down = counter.peaks(signal), counter.peaks(-signal)
    return list(up if up.size >= down.size else down)
