"""Scripted experts as sequences of joint-space segments.

A task plans Cartesian waypoints, solves each once with IK, and lists the segments between them; the
expert then interpolates each segment with a smoothstep so that the arm starts and stops at rest. The
expert's own cycle counter (`cycles_done`) is the label stored in datasets; the evaluator never reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ExpertPlanningError(RuntimeError):
    """The expert could not plan this episode (unreachable waypoint); the seed is skipped."""


@dataclass
class Segment:
    target: np.ndarray  # 14-D joint target reached at the end of the segment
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
        self._plan: list[tuple[np.ndarray, int, str]] = []
        prev, done = np.asarray(start, dtype=float), 0
        for seg in segments:
            s = smoothstep(np.arange(1, seg.steps + 1) / seg.steps)
            for k, frac in enumerate(s):
                last = k == seg.steps - 1
                if last and seg.ends_cycle:
                    done += 1
                self._plan.append((prev + (seg.target - prev) * frac, done, seg.label))
            prev = seg.target
        self._i = 0

    def __len__(self) -> int:
        return len(self._plan)

    @property
    def finished(self) -> bool:
        return self._i >= len(self._plan)

    @property
    def cycles_done(self) -> int:
        """Cycles the expert has completed with the actions handed out so far."""
        return self._plan[min(self._i, len(self._plan)) - 1][1] if self._i else 0

    @property
    def phase(self) -> str:
        return self._plan[min(self._i, len(self._plan) - 1)][2]

    def act(self) -> np.ndarray:
        """Next action; after the last segment the final target is held."""
        q = self._plan[min(self._i, len(self._plan) - 1)][0]
        self._i += 1
        return q.copy()
