"""Morse tapping: one arm taps a spring-loaded button in the SOS pattern (... --- ...) and returns home.

One cycle is one tap: the closed gripper's finger tips press the button cap and let go. The count is
fixed at nine taps (S O S = three short, three long, three short), whatever count is requested: the
pattern defines it (see `fixed_cycles`). Success needs nine taps, the right short/long pattern, and the
arm back at its home pose and still.

Counting (every 2 ms physics substep while the tips are near the button): a tap is a contact onset
between any geom and the button cap, with hysteresis (onset after 2 substeps in contact, release after
15 without, as for the hammer) and a re-arm rule: the tips must rise TAP_REARM above where they first
touched before the next onset counts, so a finger resting and trembling on the cap counts once. A tap
lasts from its onset to its last contact substep before the next onset; that duration is what the
pattern is read from.

Reading the pattern (`classify_taps`): Morse is relative (a dah is about three dits), so durations are
split into two groups at the split of their logarithms with the smallest within-group variance (2-means
in 1-D, exhaustive). The split is accepted only if the shortest long tap lasts at least
MIN_LONG_SHORT_RATIO times the longest short one; otherwise all taps are one class (long when they
last DAH_MIN_S or more), which never reads as SOS. The expert's short taps touch for ~0.23 s and its
long ones for ~0.73 s (shortest dah / longest dit >= 3.1 over 24 episodes), so 1.6 leaves a wide margin
both ways, and a hand whose taps are all slower still reads correctly.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gym_cyclemanip.counting import ContactOnsetCounter, CycleReport, failure_reason
from gym_cyclemanip.expert import Segment
from gym_cyclemanip.ik import top_down_rotation
from gym_cyclemanip.piper import WORLD_CONAFFINITY, WORLD_CONTYPE
from gym_cyclemanip.scene import PHYSICS_DT, SUBSTEPS, TABLE_Z
from gym_cyclemanip.tasks.base import REST_STEPS, CyclicTask
from gym_cyclemanip.workcell import home_joint_vector, home_tcp

SOS = "...---..."
TIP_BELOW_TCP = 0.03  # the closed finger pads end this far below the tcp when pointing down
CAP_TRAVEL = 0.006  # the cap's spring travel down to its stop
PRESS_DEPTH = 0.006  # the expert pushes the tips this far below the cap's rest top: to the travel's stop.
#                      At 4 mm the bench's policy (docs/results_all_tasks.md) dipped 1-11 mm short of its
#                      expert's press on the taps it missed (the tips 1-3 mm above the cap on most of them)
HOVER = 0.03  # the expert lifts the tips this far above the cap between taps
TAP_REARM = 0.01  # the tips must rise this much above where they touched before the next tap counts
NEAR_MARGIN = 0.02  # tips closer than this (plus their recent travel) to the cap: sample every substep
MIN_LONG_SHORT_RATIO = 1.6
DAH_MIN_S = 0.3  # used only when the taps do not split into two groups
HOME_TOLERANCE = 0.03  # m: the tcp counts as back home within this distance
DOWN_STEPS, UP_STEPS = 4, 4  # 0.2 s each way
DIT_HOLD_STEPS = 2  # a dit holds the press 0.1 s: a press that stays down a moment is a target the policy
#                    reaches, where a press that turns straight back was rounded off short of the cap
LONG_HOLD_STEPS = 10  # a dah holds the press 0.5 s longer than a dit
LETTER_PAUSE_STEPS = 6  # 0.3 s between letters


def classify_taps(durations) -> str:
    """Read tap durations (seconds) as Morse: '.' short, '-' long (see the module docstring)."""
    d = np.asarray(durations, dtype=float)
    if d.size == 0:
        return ""
    if d.size >= 2:
        logs = np.sort(np.log(np.maximum(d, 1e-4)))
        costs = [logs[:k].var() * k + logs[k:].var() * (len(logs) - k) for k in range(1, len(logs))]
        k = int(np.argmin(costs)) + 1
        longest_short, shortest_long = np.exp(logs[k - 1]), np.exp(logs[k])
        if shortest_long >= MIN_LONG_SHORT_RATIO * longest_short:
            threshold = np.sqrt(longest_short * shortest_long)
            return "".join("-" if x >= threshold else "." for x in d)
    return "".join("-" if x >= DAH_MIN_S else "." for x in d)


class TapTracker:
    """Tap onsets and durations from a per-substep contact signal (hysteresis and re-arm by height)."""

    def __init__(self):
        self.counter = ContactOnsetCounter(on_steps=2, off_steps=15, rearm_height=TAP_REARM)
        self.ends: list[int] = []  # last contact substep of each counted tap

    def update(self, touching: bool, substep: int, tip_height: float) -> None:
        if self.counter.update(touching, substep, height=tip_height):
            self.ends.append(substep)
        elif touching and self.ends and not self.counter.armed:
            self.ends[-1] = substep  # still the last tap: the tips have not risen to re-arm yet

    def idle(self, n: int, tip_height: float) -> None:
        self.counter.idle(n, height=tip_height)

    @property
    def onsets(self) -> list[int]:
        return self.counter.onsets

    def durations(self) -> list[float]:
        """Seconds from each onset to that tap's last contact (the onset needed 2 substeps already)."""
        return [(end - start + 2) * PHYSICS_DT for start, end in zip(self.counter.onsets, self.ends)]


class MorseTapping(CyclicTask):
    name = "morse_tapping"
    gym_id = "MorseTapping-v0"
    max_episode_steps = 290  # 1.5 x the expert's 194 steps (always nine taps, so one length for every N)
    fixed_cycles = 9  # SOS has nine taps by definition; a requested count is validated, then ignored
    object_body = "button"
    templates = (  # all ask for SOS and state the nine taps (the count every task's instruction states)
        "tap SOS on the button ({count}: three short, three long, three short)",
        "signal SOS in Morse code by tapping the button {count}",
        "use the {arm} arm to tap out SOS on the button, {count} in all, then return",
        "press the button {count} in the SOS pattern: short, short, short, long, long, long, short, short, short",
        "send an SOS by tapping the button {count}",
        "spell SOS in Morse code on the button ({count}) and move the arm back",
    )
    counting_signal = ("button-cap contact onsets (hysteresis and re-arm by height, every 2 ms substep); "
                       "short/long from each tap's contact duration")
    end_condition_text = ("the button was tapped at least once and the tapping arm is back at its home pose "
                          "and both arms are still")

    def sample_layout(self, rng: np.random.Generator) -> None:
        self.cap_radius = float(rng.uniform(0.015, 0.022))
        self.housing_half = np.array([float(rng.uniform(0.03, 0.04)), float(rng.uniform(0.03, 0.04)),
                                      float(rng.uniform(0.012, 0.02))])
        self.cap_half_h = 0.008
        self.xy = np.array([self.base_x + self.sign * rng.uniform(-0.02, 0.12), rng.uniform(-0.14, -0.02)])
        self.yaw = float(rng.uniform(-np.pi, np.pi))

    @property
    def cap_top_rest(self) -> float:
        """World z of the cap's top when released."""
        return TABLE_Z + 2 * self.housing_half[2] + 2 * self.cap_half_h

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        # A fixed housing (no joint: welded to the world) and a cap on a spring-loaded vertical slide.
        housing = spec.worldbody.add_body(name="button_housing",
                                          pos=[*self.xy, TABLE_Z + self.housing_half[2]],
                                          quat=[np.cos(self.yaw / 2), 0, 0, np.sin(self.yaw / 2)])
        housing.add_geom(name="button_housing_geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                         size=list(self.housing_half), rgba=[0.2, 0.2, 0.22, 1],
                         contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        cap = housing.add_body(name="button", pos=[0, 0, self.housing_half[2] + self.cap_half_h])
        cap.gravcomp = 1.0  # the spring holds the cap at its rest height
        cap.add_joint(name="button_press", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                      range=[-CAP_TRAVEL, 0.0], limited=True, stiffness=300.0, damping=3.0)
        cap.add_geom(name="button_cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                     size=[self.cap_radius, self.cap_half_h, 0], mass=0.01, rgba=[0.85, 0.15, 0.12, 1],
                     friction=[1.0, 0.005, 0.0001], condim=3, contype=WORLD_CONTYPE,
                     conaffinity=WORLD_CONAFFINITY)
        # The cap sits on the housing; their contact would read as a permanent tap.
        spec.add_exclude(bodyname1="button_housing", bodyname2="button")

    def place_objects(self) -> None:
        m = self.wc.model
        self.cap_geom = m.geom("button_cap").id
        self.tracker = TapTracker()
        self._substep = 0
        self._skip = False
        self._last_tips = None
        self._home = {side: home_tcp(side) for side in self.wc.arms}

    # ---- detector ----------------------------------------------------------------------------
    def _tips_height(self) -> float:
        """Finger-tip height above the cap's rest top of the arm nearest the button (tips pointing
        down); the nearest, so that the other arm resting low elsewhere cannot block the re-arm."""
        cap_xy = self.wc.data.geom_xpos[self.cap_geom][:2]
        tcp = min((self.wc.tcp(side) for side in self.wc.arms), key=lambda p: np.linalg.norm(p[:2] - cap_xy))
        return float(tcp[2]) - TIP_BELOW_TCP - self.cap_top_rest

    def _near_distance(self) -> float:
        """Smallest distance from either tcp to the cap, less the gripper's reach below the tcp."""
        cap = self.wc.data.geom_xpos[self.cap_geom]
        dist = min(np.linalg.norm(self.wc.tcp(side) - cap) for side in self.wc.arms)
        return float(dist - TIP_BELOW_TCP - 0.04 - self.cap_radius - self.cap_half_h)

    def substep_hook(self):
        gap = self._near_distance()
        tcps = np.concatenate([self.wc.tcp(side) for side in self.wc.arms])
        travel = 0.0 if self._last_tips is None else float(np.abs(tcps - self._last_tips).max())
        self._last_tips = tcps
        if gap > NEAR_MARGIN + 3 * travel:
            self._skip = True  # no contact is possible in the coming 50 ms
            return None
        self._skip = False
        return self._on_substep

    def _touching_cap(self) -> bool:
        n = self.wc.data.ncon
        if n == 0:
            return False
        con = self.wc.data.contact
        hit = (con.geom1[:n] == self.cap_geom) | (con.geom2[:n] == self.cap_geom)
        return bool(np.any(hit & (con.dist[:n] < 0)))

    def _on_substep(self, _i: int) -> None:
        self._substep += 1
        self.tracker.update(self._touching_cap(), self._substep, self._tips_height())

    def detector_control_step(self, step: int) -> None:
        if self._skip:
            self._substep += SUBSTEPS
            self.tracker.idle(SUBSTEPS, self._tips_height())

    @property
    def cycle_steps(self) -> list[int]:
        return [(s - 1) // SUBSTEPS + 1 for s in self.tracker.onsets]

    def tap_durations(self) -> list[float]:
        return self.tracker.durations()

    def pattern(self) -> str:
        return classify_taps(self.tap_durations())

    def extra_success(self) -> bool:
        """The env's live `is_success` also needs the pattern to read SOS."""
        return self.pattern() == SOS

    def object_is_placed(self) -> tuple[bool, str]:
        return True, ""  # the button is fixed; the end condition is the arm's return (see below)

    def _end_condition(self, held: bool, height: float) -> tuple[bool, str]:
        if not self.tracker.onsets:
            return False, "the button was never tapped"
        if np.linalg.norm(self.wc.tcp(self.side) - self._home[self.side]) > HOME_TOLERANCE:
            return False, f"the {self.side} arm is not back at its home pose"
        return self.arms_still()

    def report(self, target_cycles: int) -> CycleReport:
        counted = self.cycles_done
        pattern = self.pattern()
        success = self.end_condition_met and counted == target_cycles and pattern == SOS
        failure = None
        if not success:
            failure = failure_reason(target_cycles, counted, self.end_condition_met, False, self._end_why)
            if failure is None:
                failure = f"tap pattern {pattern!r} is not SOS {SOS!r}"
        return CycleReport(
            task=self.name, target_cycles=int(target_cycles), counted_cycles=int(counted),
            cycle_steps=[int(s) for s in self.cycle_steps], end_condition_met=bool(self.end_condition_met),
            success=bool(success), steps=int(self.step_count), failure=failure,
            details={"arm": self.side, "pattern": pattern,
                     "tap_durations_s": [round(x, 3) for x in self.tap_durations()],
                     "rest_steps_needed": REST_STEPS},
        )

    # ---- expert ------------------------------------------------------------------------------
    def solve_waypoints(self) -> dict[str, np.ndarray]:
        hover = np.array([*self.xy, self.cap_top_rest + HOVER + TIP_BELOW_TCP])
        press = np.array([*self.xy, self.cap_top_rest - PRESS_DEPTH + TIP_BELOW_TCP])
        # The closed tips are symmetric, so the yaw only matters for reach: try a few.
        return self.solve_first_reachable(
            [[("hover", hover, top_down_rotation(yaw)), ("press", press, top_down_rotation(yaw))]
             for yaw in (np.pi / 2, -np.pi / 2, 0.0, np.pi)])

    def expert_segments(self, wp: dict[str, np.ndarray], target_cycles: int) -> list[Segment]:
        """SOS whatever `target_cycles` says (the env passes fixed_cycles = 9)."""
        q, home = self.joint_target, home_joint_vector()
        segs = [Segment(q(wp["hover"], 0.0), 26, "reach")]
        for k, symbol in enumerate(SOS):
            if k in (3, 6):
                segs.append(Segment(q(wp["hover"], 0.0), LETTER_PAUSE_STEPS, "letter pause"))
            segs.append(Segment(q(wp["press"], 0.0), DOWN_STEPS, f"tap {k + 1}"))
            hold = DIT_HOLD_STEPS + (LONG_HOLD_STEPS if symbol == "-" else 0)
            segs.append(Segment(q(wp["press"], 0.0), hold, f"tap {k + 1}"))
            segs.append(Segment(q(wp["hover"], 0.0), UP_STEPS, f"tap {k + 1}", ends_cycle=True))
        return segs + [Segment(home, 22, "return"), Segment(home, 12, "rest")]
