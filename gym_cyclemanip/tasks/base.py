"""What every cyclic task shares: layout from the seed, the episode monitor (lifted, dropped, end
condition) and the report. A concrete task adds its objects, its expert and its cycle detector.

Life of a task object (one per episode):
    task = Task(rng)                      # draws the layout (positions, sizes, which arm) from the seed
    model = build_scene(task.add_objects) # compiled once per episode (sizes change with the seed)
    task.bind(workcell)                   # places objects, looks up ids, resets the detectors
    per control step: workcell.step(a, task.substep_hook()); task.on_control_step()
    task.report(target)                   # CycleReport
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from typing import ClassVar

import mujoco
import numpy as np

from gym_cyclemanip.counting import CycleReport, failure_reason
from gym_cyclemanip.expert import ExpertPlanningError, Segment, SegmentExpert
from gym_cyclemanip.piper import GRIPPER_MAX
from gym_cyclemanip.scene import ARM_X, ARMS, CONTROL_HZ
from gym_cyclemanip.workcell import HOME_ARM_Q, Workcell, home_joint_vector

LIFT_DETECT = 0.03  # the object counts as lifted once held and this far above where it rested
DROP_HEIGHT = 0.02  # an unheld object this far above its rest height is falling or thrown
DROP_STEPS = 2  # ...for this many control steps in a row (0.1 s; a 10 cm fall lasts 0.14 s)
REST_SPEED_OBJECT = 0.05  # m/s
REST_HEIGHT = 0.02  # the object is back on the table when within this of its rest height
REST_STEPS = 10  # the end condition must hold this many control steps in a row (0.5 s)
# An arm is still when, over the last REST_WINDOW control steps, its tcp and its joints stayed put
# (`RestWindow`; docs/tasks.md, "The end condition's rest test"). Not an instantaneous joint speed: a
# position target that jitters by a few mrad per step makes the joints' speed jump to ~0.6 rad/s at
# every step while the arm stays in place, and a learned policy is never stiller than that.
REST_WINDOW = 10  # control steps (0.5 s): a motion of 2 cm/s covers 1 cm in it
TCP_REST_RADIUS = 0.015  # m: 5 mrad of joint jitter kept the tcp within 1.05 cm of its window mean;
#                            an oscillation of 2 cm amplitude strays 2 cm from it
TCP_REST_SPEED = 0.02  # m/s, the tcp's mean velocity over the window (catches a slow steady drift,
#                        which the ball misses below 3.3 cm/s); 5 mrad of jitter gave at most 1.7 cm/s
JOINT_REST_RADIUS = 0.1  # rad (norm over the 6 joints), for what the tcp cannot show: the gripper
#                          turning about its own axis; 10 mrad of jitter stayed within 0.075
JOINT_REST_SPEED = 0.1  # rad/s (norm), the joints' mean velocity; 10 mrad of jitter: median 0.055
TCP_CLEARANCE = 0.03  # after the release, the tcp must be this far above the object's top
# The experts' withdraw after a release (10 cm up in 1 s). In 0.5 s the open fingers strayed 1.3 cm
# sideways (the joint-space path 0.7 cm, tracking lag the rest), the pads' whole clearance around a
# 5 cm bottle: with 5 mrad of joint jitter they knocked the bottle over in 4 of 48 episodes, 0 at 1 s.
WITHDRAW_STEPS = 20


class CyclicTask(ABC):
    name: ClassVar[str]  # snake_case, used by the CLI: "bottle_shaking"
    gym_id: ClassVar[str]  # "BottleShaking-v0"
    max_episode_steps: ClassVar[int]
    templates: ClassVar[tuple[str, ...]]  # with {count} and optionally {arm}
    object_body: ClassVar[str]  # the key object whose pose is recorded
    counting_signal: ClassVar[str]  # one line for the docs
    end_condition_text: ClassVar[str]
    arms: ClassVar[str] = "one (left or right, from the seed)"  # which arms the task uses, for the docs
    # Two-arm tasks (see "two-arm helpers" below). `bimanual` makes the end condition wait for both
    # grippers to withdraw above every monitored object; one-arm tasks keep the defaults.
    bimanual: ClassVar[bool] = False
    # Further free bodies an arm holds during the task (a second knife, the held carrot). Each is
    # monitored like the key object: a fall after handling is a drop, and at the end it must be released,
    # back at its rest height and still. They need not have been lifted (a carrot held down is not).
    extra_held_bodies: ClassVar[tuple[str, ...]] = ()
    # Bodies whose pose goes into the observation's `environment_state` (gym_cyclemanip.environment_state),
    # key object first. Default: the monitored bodies, (object_body,) + extra_held_bodies (set in
    # __init_subclass__); a task overrides it where another body defines the target (the hammer's block).
    state_bodies: ClassVar[tuple[str, ...]]
    # The key object counts as handled ("lifted") once held this far above its rest height; a task whose
    # object stays on the table (a rolling pin) sets -inf, so that holding it is enough.
    lift_detect: ClassVar[float] = LIFT_DETECT
    # A task whose count is fixed by its definition (MorseTapping: SOS is 9 taps). The env then
    # validates a requested target_cycles and ignores it; info["target_cycles"] reports this number.
    fixed_cycles: ClassVar[int | None] = None
    # The most cycles the task's scene and expert allow (None: any); beyond it reset() refuses, saying why.
    max_cycles: ClassVar[int | None] = None
    max_cycles_reason: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "state_bodies" not in cls.__dict__ and hasattr(cls, "object_body"):
            cls.state_bodies = (cls.object_body, *cls.extra_held_bodies)

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.side = "left" if rng.random() < 0.5 else "right"
        self.sign = 1.0 if self.side == "left" else -1.0  # +x points from this arm toward the centre
        self.base_x = -ARM_X if self.side == "left" else ARM_X
        self.sample_layout(rng)

    # ---- to implement per task ---------------------------------------------------------------
    @abstractmethod
    def sample_layout(self, rng: np.random.Generator) -> None:
        """Draw positions and sizes from the seed and keep them as attributes."""

    @abstractmethod
    def add_objects(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies to the scene spec."""

    @abstractmethod
    def place_objects(self) -> None:
        """Write the initial object poses into self.wc.data.qpos."""

    def substep_hook(self):
        """The detector's per-physics-substep callable for the coming control step, or None when it
        needs no substep samples then (the substeps then run in one MuJoCo call)."""
        return None

    @abstractmethod
    def detector_control_step(self, step: int) -> None:
        """Per-control-step hook of the cycle detector."""

    @property
    @abstractmethod
    def cycle_steps(self) -> list[int]:
        """Control step at which each counted cycle was detected."""

    @abstractmethod
    def object_is_placed(self) -> tuple[bool, str]:
        """Task-specific part of the end condition (e.g. the bottle stands upright)."""

    @abstractmethod
    def solve_waypoints(self) -> dict[str, np.ndarray]:
        """IK solutions (6 arm joints) of the expert's named waypoints; raises ExpertPlanningError."""

    @abstractmethod
    def expert_segments(self, waypoints: dict[str, np.ndarray], target_cycles: int) -> list[Segment]:
        """The expert's segments for N cycles, built from `solve_waypoints()`."""

    def plan_expert(self, target_cycles: int) -> SegmentExpert:
        """The scripted demonstration for N cycles (raises ExpertPlanningError if unreachable)."""
        return SegmentExpert(home_joint_vector(), self.expert_segments(self.solve_waypoints(), target_cycles))

    def joint_target(self, arm_q: np.ndarray, gripper: float) -> np.ndarray:
        """14-D target: the task's arm at `arm_q` with `gripper`, the other arm at home."""
        v = home_joint_vector()
        i = 0 if self.side == "left" else 7
        v[i:i + 6], v[i + 6] = arm_q, gripper
        return v

    def pick_segments(self, wp: dict[str, np.ndarray]) -> list[Segment]:
        """Reach above the object, descend to the grasp waypoint and close the gripper (shared by the
        experts; `wp` must have "pre" and "grasp")."""
        q = self.joint_target
        return [Segment(q(wp["pre"], GRIPPER_MAX), 24, "reach"),
                Segment(q(wp["grasp"], GRIPPER_MAX), 12, "descend"),
                Segment(q(wp["grasp"], 0.0), 10, "grasp")]

    def put_back_segments(self, wp: dict[str, np.ndarray], place: str, place_steps: int) -> list[Segment]:
        """Lower the object onto waypoint `place`, open, withdraw to "pre" and return home to rest."""
        q, home = self.joint_target, home_joint_vector()
        return [Segment(q(wp[place], 0.0), place_steps, "place"),
                Segment(q(wp[place], GRIPPER_MAX), 8, "release"),
                Segment(q(wp["pre"], GRIPPER_MAX), WITHDRAW_STEPS, "withdraw"),
                Segment(home, 20, "return"),
                Segment(home, 12, "rest")]

    def solve_first_reachable(self, waypoints_by_yaw: list[list[tuple[str, np.ndarray, np.ndarray]]],
                              side: str | None = None) -> dict[str, np.ndarray]:
        """Solve each candidate list of (name, position, rotation) in turn; return the first list whose
        every waypoint is reachable (warm-starting each IK from the previous solution). `side` picks
        the arm (default: the task's `self.side`)."""
        side = self.side if side is None else side
        why = "no candidate"
        for candidate in waypoints_by_yaw:
            sols, seed = {}, HOME_ARM_Q
            for key, pos, rot in candidate:
                res = self.wc.ik(side, pos, rot, seed)
                if not res.ok:
                    why = (f"waypoint '{key}' unreachable ({res.pos_error * 100:.1f} cm, "
                           f"{np.rad2deg(res.rot_error):.1f} deg)")
                    break
                sols[key], seed = res.q, res.q
            else:
                return sols
        raise ExpertPlanningError(f"{self.name}: {why}")

    def shifted_q(self, side: str, arm_q: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Arm joints `arm_q` re-solved with the tcp moved by `delta` (m, world frame) and its orientation
        kept: a closed-loop expert's correction of a planned waypoint. `arm_q` itself where that is out of
        reach."""
        pos, rot = self.wc.tcp_pose_at(side, arm_q)
        res = self.wc.ik(side, pos + np.asarray(delta, dtype=float), rot, arm_q)
        return res.q if res.ok else arm_q

    def object_top_z(self) -> float:
        """Upper bound of the key object's highest point (world z), from its geoms' bounding spheres."""
        d = self.wc.data
        return float(max(d.geom_xpos[g][2] + self.wc.model.geom_rbound[g] for g in self.object_geoms))

    # ---- two-arm helpers ---------------------------------------------------------------------
    # A bimanual expert moves both arms in the same segments; these build its 14-D targets and the
    # shared pick and put-back phases. `wps` maps "left"/"right" to that arm's waypoint dict.
    def arms_target(self, left: tuple[np.ndarray, float] | None = None,
                    right: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """14-D target from per-arm (arm_q, gripper) pairs; an arm given as None stays at home, open."""
        v = home_joint_vector()
        for i, pose in ((0, left), (7, right)):
            if pose is not None:
                v[i:i + 6], v[i + 6] = pose[0], pose[1]
        return v

    def both_target(self, wps: dict[str, dict[str, np.ndarray]], key_left: str, grip_left: float,
                    key_right: str | None = None, grip_right: float | None = None) -> np.ndarray:
        """Both arms at their own waypoints (the right arm's key and gripper default to the left's)."""
        key_right = key_left if key_right is None else key_right
        grip_right = grip_left if grip_right is None else grip_right
        return self.arms_target((wps["left"][key_left], grip_left), (wps["right"][key_right], grip_right))

    def pick_segments_both(self, wps: dict[str, dict[str, np.ndarray]]) -> list[Segment]:
        """Both arms reach above their objects, descend and close together (each has "pre", "grasp")."""
        q = self.both_target
        return [Segment(q(wps, "pre", GRIPPER_MAX), 24, "reach"),
                Segment(q(wps, "grasp", GRIPPER_MAX), 12, "descend"),
                Segment(q(wps, "grasp", 0.0), 10, "grasp")]

    def put_back_segments_both(self, wps: dict[str, dict[str, np.ndarray]], place: str,
                               place_steps: int) -> list[Segment]:
        """Both arms lower their objects onto waypoint `place`, open, withdraw to "pre" and go home."""
        q, home = self.both_target, home_joint_vector()
        return [Segment(q(wps, place, 0.0), place_steps, "place"),
                Segment(q(wps, place, GRIPPER_MAX), 8, "release"),
                Segment(q(wps, "pre", GRIPPER_MAX), WITHDRAW_STEPS, "withdraw"),
                Segment(home, 20, "return"),
                Segment(home, 12, "rest")]

    def geoms_top_z(self, geoms) -> float:
        """Upper bound of the highest point (world z) of some geoms, from their bounding spheres."""
        d = self.wc.data
        return float(max(d.geom_xpos[g][2] + self.wc.model.geom_rbound[g] for g in geoms))

    def extra_details(self) -> dict:
        """Task-specific entries for the report's `details` (e.g. per-knife counts)."""
        return {}

    def extra_success(self) -> bool:
        """A further success requirement beyond count and end condition (MorseTapping: the SOS pattern);
        the env's live `is_success` includes it. A task that overrides it must also apply it in `report`."""
        return True

    # ---- shared machinery --------------------------------------------------------------------
    @property
    def cycles_done(self) -> int:
        return len(self.cycle_steps)

    def bind(self, wc: Workcell) -> None:
        self.wc = wc
        self.object_id = wc.model.body(self.object_body).id
        self.object_geoms = [g for g in range(wc.model.ngeom) if wc.model.geom_bodyid[g] == self.object_id]
        self.place_objects()
        mujoco.mj_forward(wc.model, wc.data)
        self.rest_z = float(wc.data.xpos[self.object_id][2])
        self.lifted = False
        self.held = False  # sampled once per control step; detectors may read it
        self.dropped = False
        self._unheld_high = 0
        self._rest_count = 0
        self.end_condition_met = False
        self._end_why = self._last_break = "the object was never lifted"
        self.step_count = 0
        self.extra_monitors = [HeldBodyMonitor(wc, name) for name in self.extra_held_bodies]
        # Each arm's stillness, judged over the last REST_WINDOW control steps: (tcp, joints).
        self.arm_rest = {side: (RestWindow(TCP_REST_RADIUS, TCP_REST_SPEED),
                                RestWindow(JOINT_REST_RADIUS, JOINT_REST_SPEED)) for side in wc.arms}

    def object_pose(self) -> np.ndarray:
        """Key object pose: position (3) and quaternion wxyz (4)."""
        d = self.wc.data
        return np.concatenate([d.xpos[self.object_id], d.xquat[self.object_id]])

    def on_control_step(self) -> None:
        """Update the monitor after a control step; call after `wc.step`."""
        self.step_count += 1
        wc = self.wc
        for side, (tcp, joints) in self.arm_rest.items():
            tcp.update(wc.tcp(side))
            joints.update(wc.data.qpos[wc.arms[side].qpos])
        held = wc.held_by_any(self.object_geoms)
        self.held = held
        height = float(wc.data.xpos[self.object_id][2]) - self.rest_z
        if held and height > self.lift_detect:
            self.lifted = True
        self._unheld_high = self._unheld_high + 1 if (self.lifted and not held and height > DROP_HEIGHT) else 0
        if self._unheld_high >= DROP_STEPS:
            self.dropped = True
        for monitor in self.extra_monitors:
            if monitor.update():
                self.dropped = True
        self.detector_control_step(self.step_count)
        ok, why = self._end_condition(held, height)
        self._rest_count = self._rest_count + 1 if ok else 0
        if not ok:
            self._last_break = why
        elif self._rest_count < REST_STEPS:
            why = self._last_break  # it holds, not yet long enough: what broke it last is the reason
        self._end_why = why
        if self._rest_count >= REST_STEPS:
            self.end_condition_met = True

    def _end_condition(self, held: bool, height: float) -> tuple[bool, str]:
        wc = self.wc
        if not self.lifted:
            return False, "the object was never lifted"
        if held:
            return False, "the object is still held"
        placed, why = self.object_is_placed()
        if not placed:
            return False, why
        if abs(height) > REST_HEIGHT:
            return False, "the object is not back on the table"
        speed = float(np.linalg.norm(wc.data.cvel[self.object_id][3:]))
        if speed > REST_SPEED_OBJECT:
            return False, "the object is still moving"
        for monitor in self.extra_monitors:
            rested, why = monitor.at_rest()
            if not rested:
                return False, why
        still, why = self.arms_still()
        if not still:
            return False, why
        if self.bimanual:
            top = max([self.object_top_z()] + [self.geoms_top_z(m.geoms) for m in self.extra_monitors])
            for side in ARMS:
                if wc.tcp(side)[2] < top + TCP_CLEARANCE:
                    return False, f"the {side} gripper has not withdrawn from the objects"
        elif wc.tcp(self.side)[2] < self.object_top_z() + TCP_CLEARANCE:
            return False, "the gripper has not withdrawn from the object"
        return True, ""

    def arms_still(self) -> tuple[bool, str]:
        """The arms' part of the end condition: each arm's tcp and joints at rest over the last
        REST_WINDOW control steps (`RestWindow`), so that jitter in place is still and motion is not."""
        for side, windows in self.arm_rest.items():
            if not all(w.at_rest() for w in windows):
                return False, f"the {side} arm is still moving"
        return True, ""

    def report(self, target_cycles: int) -> CycleReport:
        counted = self.cycles_done
        success = self.end_condition_met and counted == target_cycles and not self.dropped
        return CycleReport(
            task=self.name,
            target_cycles=int(target_cycles),
            counted_cycles=int(counted),
            cycle_steps=[int(s) for s in self.cycle_steps],
            end_condition_met=bool(self.end_condition_met),
            success=bool(success),
            steps=int(self.step_count),
            failure=None if success else failure_reason(target_cycles, counted, self.end_condition_met,
                                                        self.dropped, self._end_why),
            details={"arm": self.side, "dropped": bool(self.dropped), "lifted": bool(self.lifted),
                     **self.extra_details()},
        )


class HeldBodyMonitor:
    """Drop and rest monitor of one further held body (`CyclicTask.extra_held_bodies`), with the same
    thresholds as the key object's monitor."""

    def __init__(self, wc: Workcell, body: str):
        self.wc, self.name = wc, body
        self.body_id = wc.model.body(body).id
        self.geoms = [g for g in range(wc.model.ngeom) if wc.model.geom_bodyid[g] == self.body_id]
        self.rest_z = float(wc.data.xpos[self.body_id][2])
        self.handled = False  # held at least once
        self.held = False
        self.dropped = False
        self._unheld_high = 0

    @property
    def height(self) -> float:
        return float(self.wc.data.xpos[self.body_id][2]) - self.rest_z

    def update(self) -> bool:
        """Sample once per control step; returns True once the body has been dropped."""
        self.held = self.wc.held_by_any(self.geoms)
        self.handled |= self.held
        high = self.handled and not self.held and self.height > DROP_HEIGHT
        self._unheld_high = self._unheld_high + 1 if high else 0
        if self._unheld_high >= DROP_STEPS:
            self.dropped = True
        return self.dropped

    def at_rest(self) -> tuple[bool, str]:
        """The end-condition part for this body: released, back at its rest height, still."""
        if self.held:
            return False, f"the {self.name} is still held"
        if abs(self.height) > REST_HEIGHT:
            return False, f"the {self.name} is not back at its rest height"
        if float(np.linalg.norm(self.wc.data.cvel[self.body_id][3:])) > REST_SPEED_OBJECT:
            return False, f"the {self.name} is still moving"
        return True, ""


class RestWindow:
    """Has a tracked quantity (a tcp position, an arm's joints) stayed put over the last `steps`
    samples, one per control step? Stayed put: every sample within `radius` of the window's mean (it
    jitters in place, it does not oscillate or move away) and the window's mean velocity, the
    least-squares slope of the samples over time, at most `speed` (it does not drift). The slope uses
    every sample, so white jitter of sigma per sample moves it by only ~2.2 sigma per second over 0.5 s,
    where the instantaneous speed is ~sigma / dt = 20 sigma per second. Not at rest until full."""

    def __init__(self, radius: float, speed: float, steps: int = REST_WINDOW, dt: float = 1.0 / CONTROL_HZ):
        if steps < 2:
            raise ValueError(f"a rest window needs at least 2 samples, got {steps}")
        self.radius, self.speed, self.steps = radius, speed, steps
        self.dt = dt
        self._samples: deque[np.ndarray] = deque(maxlen=steps)

    def update(self, x) -> None:
        self._samples.append(np.array(x, dtype=float).reshape(-1))

    @property
    def full(self) -> bool:
        return len(self._samples) == self.steps

    def spread(self) -> float:
        """Largest distance of a sample from the window's mean."""
        x = np.asarray(self._samples)
        return float(np.linalg.norm(x - x.mean(axis=0), axis=1).max())

    def velocity(self) -> np.ndarray:
        """Least-squares slope of the samples over time (units per second)."""
        x = np.asarray(self._samples)
        t = (np.arange(len(x)) - (len(x) - 1) / 2) * self.dt  # sample times, centred
        return t @ (x - x.mean(axis=0)) / float(t @ t)

    def at_rest(self) -> bool:
        return (self.full and self.spread() <= self.radius
                and float(np.linalg.norm(self.velocity())) <= self.speed)
