"""Scripted experts as sequences of joint-space segments.

A task plans Cartesian waypoints, solves each once with IK, and lists the segments between them; the
expert then interpolates each segment with a smoothstep so that the arm starts and stops at rest. A
segment's target may instead be a function, called when the segment starts: the expert then aims at where
things are at that moment (closed loop), which is what lets a noise-injected demonstration show the
correction. The expert's own cycle counter (`cycles_done`) is the label stored in datasets; the evaluator
never reads it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


class ExpertPlanningError(RuntimeError):
    """The expert could not plan this episode (unreachable waypoint); the seed is skipped."""


@dataclass
class Segment:
    target: np.ndarray | Callable[[], np.ndarray]  # 14-D joint target reached at the end of the segment,
    #                                                 or a function returning it when the segment starts
    steps: int  # control steps the segment lasts
    label: str = ""
    ends_cycle: bool = False  # the expert has completed one more cycle when this segment ends


def smoothstep(s: np.ndarray) -> np.ndarray:
    """Quintic 0->1 with zero velocity and acceleration at both ends."""
    return s * s * s * (10 - 15 * s + 6 * s * s)


class SegmentExpert:
    """Plays segments one control step at a time: `act()` returns the next 14-D action."""

    def __init__(self, start: np.ndarray, segments: list[Segment]):
        if not segments:
            raise ValueError("an expert needs at least one segment")
        self.segments = segments
        self._start = np.asarray(start, dtype=float)
        self._targets: list[np.ndarray | None] = [None] * len(segments)  # resolved when a segment starts
        # One row per control step: (segment index, smoothstep fraction, cycles done, label).
        self._plan: list[tuple[int, float, int, str]] = []
        done = 0
        for j, seg in enumerate(segments):
            s = smoothstep(np.arange(1, seg.steps + 1) / seg.steps)
            for k, frac in enumerate(s):
                if k == seg.steps - 1 and seg.ends_cycle:
                    done += 1
                self._plan.append((j, float(frac), done, seg.label))
        self._i = 0

    def __len__(self) -> int:
        return len(self._plan)

    @property
    def finished(self) -> bool:
        return self._i >= len(self._plan)

    @property
    def cycles_done(self) -> int:
        """Cycles the expert has completed with the actions handed out so far."""
        return self._plan[min(self._i, len(self._plan)) - 1][2] if self._i else 0

    @property
    def phase(self) -> str:
        return self._plan[min(self._i, len(self._plan) - 1)][3]

    def _target(self, j: int) -> np.ndarray:
        if self._targets[j] is None:
            target = self.segments[j].target
            self._targets[j] = np.asarray(target() if callable(target) else target, dtype=float)
        return self._targets[j]

    def act(self) -> np.ndarray:
        """Next action; after the last segment the final target is held."""
        j, frac, _, _ = self._plan[min(self._i, len(self._plan) - 1)]
        self._i += 1
        prev = self._start if j == 0 else self._target(j - 1)
        return prev + (self._target(j) - prev) * frac
