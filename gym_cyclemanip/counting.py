"""Cycle counters on physical signals, and the per-episode report with the paper's metrics.

Two detectors cover the benchmark's tasks:

* `ContactOnsetCounter`: a hysteresis state machine on a boolean contact signal sampled at every physics
  substep (a fast tap can last a few milliseconds, shorter than one 50 ms control step). A new cycle is
  an onset: `on_steps` consecutive substeps in contact while disarmed-free; it is followed by a release
  of `off_steps` substeps without contact, and optionally by the tool rising `rearm_height` above where
  it touched, so that a tool resting and trembling on the target counts once, not per chatter.
* `PeakCounter`: peaks of a 1-D signal sampled at control rate, with a prominence threshold
  (`scipy.signal.find_peaks`), so that jitter below the threshold never counts.

Neither looks at the scripted expert's own counter: they see only what the physics did.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.signal import find_peaks


class ContactOnsetCounter:
    """Count contact onsets with hysteresis (and an optional lift before re-arming)."""

    def __init__(self, on_steps: int = 2, off_steps: int = 15, rearm_height: float = 0.0):
        self.on_steps, self.off_steps, self.rearm_height = on_steps, off_steps, rearm_height
        self.reset()

    def reset(self) -> None:
        self.in_contact = False
        self.armed = True
        self._n_on = self._n_off = 0
        self._touch_height = 0.0
        self.onsets: list[int] = []  # the caller's time index of each counted onset

    @property
    def count(self) -> int:
        return len(self.onsets)

    def idle(self, n: int, height: float = 0.0) -> None:
        """Account for `n` substeps known to be without contact (the tool was far from the target),
        exactly as n calls of update(False, ...) would."""
        self._n_on, self._n_off = 0, self._n_off + n
        if self.in_contact and self._n_off >= self.off_steps:
            self.in_contact = False
        if not self.in_contact and not self.armed and (
                self.rearm_height <= 0 or height >= self._touch_height + self.rearm_height):
            self.armed = True

    def update(self, touching: bool, time_index: int, height: float = 0.0, allowed: bool = True) -> bool:
        """Feed one substep. `allowed=False` lets contacts happen without counting (e.g. tool not held).
        Returns True when this call counted a new cycle."""
        if touching:
            self._n_on, self._n_off = self._n_on + 1, 0
        else:
            self._n_on, self._n_off = 0, self._n_off + 1
        counted = False
        if not self.in_contact and self._n_on >= self.on_steps:
            self.in_contact = True
            self._touch_height = height
            if self.armed and allowed:
                self.onsets.append(time_index)
                counted = True
            self.armed = False
        elif self.in_contact and self._n_off >= self.off_steps:
            self.in_contact = False
        if not self.in_contact and not self.armed and (
                self.rearm_height <= 0 or height >= self._touch_height + self.rearm_height):
            self.armed = True
        return counted


class PeakCounter:
    """Count peaks of a control-rate signal that stand out by at least `prominence`."""

    def __init__(self, prominence: float, min_distance: int = 4):
        self.prominence, self.min_distance = prominence, min_distance
        self.values: list[float] = []

    def reset(self) -> None:
        self.values = []

    def update(self, value: float) -> None:
        self.values.append(float(value))

    def peaks(self, signal: np.ndarray | None = None) -> np.ndarray:
        x = np.asarray(self.values if signal is None else signal, dtype=float)
        if x.size < 3:
            return np.zeros(0, dtype=int)
        idx, _ = find_peaks(x, prominence=self.prominence, distance=self.min_distance)
        return idx

    @property
    def count(self) -> int:
        return int(self.peaks().size)


def principal_projection(xy: np.ndarray) -> np.ndarray:
    """Project 2-D samples on their first principal axis (the direction the motion oscillates along),
    so that a shake or a roll is counted whatever direction the policy chose for it."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return xy[:, 0] if len(xy) else np.zeros(0)
    centred = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return centred @ vt[0]


@dataclass
class CycleReport:
    """What the evaluator saw in one episode."""

    task: str
    target_cycles: int
    counted_cycles: int
    cycle_steps: list[int]  # control step at which each counted cycle was detected
    end_condition_met: bool
    success: bool
    steps: int
    failure: str | None = None  # why the episode failed, in words; None on success
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def failure_reason(target: int, counted: int, end_condition_met: bool, dropped: bool,
                   end_condition_why: str) -> str | None:
    """Name the first reason an episode is not a success, or None when it is one."""
    if dropped:
        return "object dropped while held"
    if counted != target:
        return f"counted {counted} cycles, commanded {target}"
    if not end_condition_met:
        return f"end condition not met: {end_condition_why}"
    return None


def summarize(reports: list[CycleReport | dict]) -> dict:
    """The paper's metrics over episodes: Suc (success rate, %) and Cyc (mean |counted - target|)."""
    rows = [r.to_dict() if isinstance(r, CycleReport) else r for r in reports]
    if not rows:
        raise ValueError("summarize() needs at least one episode report")
    success = np.array([bool(r["success"]) for r in rows])
    deviation = np.array([abs(int(r["counted_cycles"]) - int(r["target_cycles"])) for r in rows])
    return {
        "episodes": len(rows),
        "success_rate": float(100.0 * success.mean()),
        "cycle_deviation": float(deviation.mean()),
        "exact_count_rate": float(100.0 * (deviation == 0).mean()),
    }
