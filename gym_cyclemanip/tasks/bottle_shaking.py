"""Bottle shaking: one arm grasps a bottle, shakes it N times, sets it back down and withdraws.

One shake = the bottle tips toward the arm while rising, then swings back upright while coming down
(the reference shakes between two tilted orientations; from this mount the Piper's wrist reaches a
tilt to one side only: the opposite tilt is out of IK reach at shaking height). The tilt is 20 degrees:
at 28 the bottle ratcheted ~10 degrees sideways in the grasp over 8 shakes and sometimes fell over
when set down (3 of 800 episodes).

It is counted from the held bottle's pose only: the horizontal components of its long axis, projected
on their principal direction, give a signed tilt whose peaks (prominence >= SHAKE_PROMINENCE, about 7
degrees of swing) are the shakes. Lifting and setting the bottle down keep it upright, so they never
count; tremor stays far below the prominence; after a release nothing is sampled.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.counting import PeakCounter, principal_projection
from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.scene import TABLE_Z
from gym_cyclemanip.tasks.base import CyclicTask

SHAKE_LIFT = 0.10  # the bottle is lifted this far before shaking
SHAKE_TILT = np.deg2rad(20)  # the expert tips the bottle this far (toward its arm) on each shake
SHAKE_RISE = 0.04  # ...while raising it this much; the second half brings it back upright and down
SHAKE_PROMINENCE = 0.12  # in units of sin(tilt) (~7 degrees); the expert's shake gives ~0.34
HALF_SHAKE_STEPS = 8  # 0.4 s: one shake lasts 0.8 s at 20 Hz
MAX_TILT_UPRIGHT = np.deg2rad(15)


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


class BottleShaking(CyclicTask):
    name = "bottle_shaking"
    gym_id = "BottleShaking-v0"
    max_episode_steps = 380  # 1.5 x the expert's 253 steps at N = 8 (docs/benchmarks.md)
    object_body = "bottle"
    templates = (
        "shake the bottle {count}",
        "pick up the bottle and shake it {count}",
        "use the {arm} arm to grab the bottle and shake it {count}, then put it back",
        "grab the bottle, give it a shake {count} and set it down",
        "shake the bottle {count} and place it back on the table",
    )
    counting_signal = ("peaks of the held bottle's signed tilt (its axis' horizontal part, projected on its "
                       "principal direction)")
    end_condition_text = ("the bottle was lifted, is released, stands upright (< 15 deg) at rest on the "
                          "table, both arms are still and the gripper is above the bottle")

    def sample_layout(self, rng: np.random.Generator) -> None:
        self.radius = float(rng.uniform(0.02, 0.026))
        self.height = float(rng.uniform(0.12, 0.16))
        self.mass = float(rng.uniform(0.2, 0.35))
        self.xy = np.array([self.base_x + self.sign * rng.uniform(-0.02, 0.12), rng.uniform(-0.14, -0.02)])
        self.yaw = float(rng.uniform(-np.pi, np.pi))

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="bottle", pos=[0, 0, 1])
        body.add_freejoint(name="bottle_free")
        body.add_geom(name="bottle_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[self.radius, self.height / 2, 0], mass=self.mass, rgba=[0.2, 0.55, 0.85, 1],
                      friction=[1.5, 0.02, 0.001], condim=4, contype=1, conaffinity=3)
        body.add_geom(name="bottle_cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      pos=[0, 0, self.height / 2 + 0.008], size=[self.radius * 0.55, 0.008, 0],
                      mass=0.01, rgba=[0.9, 0.9, 0.9, 1], contype=0, conaffinity=0)  # visual only: the
        # palm sits just above the bottle top, and a colliding cap would push the grasp askew

    def place_objects(self) -> None:
        d = self.wc.data
        adr = self.wc.model.jnt_qposadr[self.wc.model.joint("bottle_free").id]
        d.qpos[adr:adr + 3] = [*self.xy, TABLE_Z + self.height / 2]
        d.qpos[adr + 3:adr + 7] = [np.cos(self.yaw / 2), 0, 0, np.sin(self.yaw / 2)]
        self.shakes = HeldTiltShakes()

    # ---- detector ----------------------------------------------------------------------------
    def detector_control_step(self, step: int) -> None:
        # Only while the bottle is held: what it does after a release (settling, or falling over) is
        # not shaking, and a fall would otherwise dominate the signal's principal direction.
        if not self.held:
            return
        self.shakes.add(self.wc.data.xmat[self.object_id].reshape(3, 3)[:, 2], step)

    @property
    def cycle_steps(self) -> list[int]:
        return self.shakes.cycle_steps

    def object_is_placed(self) -> tuple[bool, str]:
        axis_z = self.wc.data.xmat[self.object_id].reshape(3, 3)[2, 2]
        if axis_z < np.cos(MAX_TILT_UPRIGHT):
            return False, "the bottle is not upright"
        return True, ""

    # ---- expert ------------------------------------------------------------------------------
    def solve_waypoints(self) -> dict[str, np.ndarray]:
        grasp = np.array([*self.xy, TABLE_Z + self.height - 0.03])
        lift = grasp + [0, 0, SHAKE_LIFT]
        candidates = []
        # Fingers close along the reach direction (world y); the gripper is symmetric, so both yaws
        # are tried and the first one whose every waypoint is reachable wins.
        for yaw in (np.pi / 2, -np.pi / 2):
            upright = top_down_rotation(yaw)
            candidates.append([("pre", grasp + [0, 0, 0.10], upright), ("grasp", grasp, upright),
                               ("lift", lift, upright),
                               ("swing", lift + [0, 0, SHAKE_RISE], _rot_x(SHAKE_TILT) @ upright)])
        return self.solve_first_reachable(candidates)

    def expert_segments(self, wp: dict[str, np.ndarray], target_cycles: int) -> list[Segment]:
        q, closed = self.joint_target, 0.0
        segs = self.pick_segments(wp) + [Segment(q(wp["lift"], closed), 16, "lift")]
        for k in range(target_cycles):
            segs.append(Segment(q(wp["swing"], closed), HALF_SHAKE_STEPS, f"shake {k + 1}"))
            segs.append(Segment(q(wp["lift"], closed), HALF_SHAKE_STEPS, f"shake {k + 1}", ends_cycle=True))
        return segs + self.put_back_segments(wp, "grasp", 16)


def shake_peaks(axis_xy: np.ndarray, direction: np.ndarray | None = None) -> list[int]:
    """Indices of counted shakes in a (T, 2) series of the bottle axis' horizontal components.

    The series is projected on `direction` (default: its principal direction). That direction has an
    arbitrary sign, so both polarities are counted and the larger is kept: a two-sided swing gives N
    either way, a one-sided swing gives N one way and N - 1 the other.
    """
    if len(axis_xy) < 3:
        return []
    s = principal_projection(axis_xy) if direction is None else (axis_xy - axis_xy.mean(axis=0)) @ direction
    counter = PeakCounter(prominence=SHAKE_PROMINENCE, min_distance=3)
    up, down = counter.peaks(s), counter.peaks(-s)
    return list(up if up.size >= down.size else down)


class HeldTiltShakes:
    """Shakes of a held vessel (bottle, flask), counted online: after every sample, the same answer as
    `shake_peaks` over the whole series so far.

    Rebuilding the series from a list and taking its SVD at every control step was most of the detector's
    cost (~0.15 ms a step); here the series lives in a growing array and the principal direction comes from
    running sums (the top eigenvector of the 2 x 2 covariance), so only the peak search reruns.
    """

    def __init__(self):
        self._xy = np.empty((256, 2))
        self._n = 0
        self._sum = np.zeros(2)
        self._outer = np.zeros((2, 2))
        self.sample_steps: list[int] = []  # control step of each sample
        self.peaks: list[int] = []

    def add(self, axis: np.ndarray, step: int) -> None:
        """One sample: the vessel's long axis (world frame; only its horizontal part is used)."""
        if self._n == len(self._xy):
            self._xy = np.concatenate([self._xy, np.empty_like(self._xy)])
        xy = self._xy[self._n]
        xy[:] = axis[:2]
        self._n += 1
        self._sum += xy
        self._outer += np.outer(xy, xy)
        self.sample_steps.append(step)
        mean = self._sum / self._n
        _, vectors = np.linalg.eigh(self._outer / self._n - np.outer(mean, mean))
        self.peaks = shake_peaks(self._xy[:self._n], vectors[:, -1])

    @property
    def cycle_steps(self) -> list[int]:
        return [self.sample_steps[p] for p in self.peaks]
