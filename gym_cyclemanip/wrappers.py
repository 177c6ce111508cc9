"""Evaluation wrapper: commanded counts spread evenly over seeds, and one cycle report per episode on disk.

    env = CycleEvalRecorder(gym.make("gym_cyclemanip/BottleShaking-v0"), report_path="reports.jsonl",
                            cycles=(1, 8))

Why a wrapper: evaluation loops such as LeRobot's `rollout()` keep only reward, success and done of each
step, and reset with a seed but no options. This wrapper (outside the TimeLimit, so it sees truncation)
  * on a seeded reset without an explicit count, commands N = lo + seed mod (hi - lo + 1), so consecutive
    evaluation seeds cover every N equally;
  * when a seeded episode ends (terminated or truncated), appends its `CycleReport` plus seed and
    instruction as one JSON line to `report_path`. Episodes started by a vector env's autoreset (no seed)
    are not the evaluation's episodes and are not written. Lines are short single writes in append mode,
    so several worker processes can share one file.
"""

from __future__ import annotations

import json
import os

import gymnasium as gym


class CycleEvalRecorder(gym.Wrapper):
    def __init__(self, env: gym.Env, report_path: str | None = None, cycles: tuple[int, int] | None = None):
        super().__init__(env)
        if cycles is not None and not (1 <= cycles[0] <= cycles[1]):
            raise ValueError(f"cycles must be (lo, hi) with 1 <= lo <= hi, got {cycles}")
        self.report_path, self.cycles = report_path, cycles
        self._seed: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = dict(options or {})
        if seed is not None and self.cycles is not None and "target_cycles" not in options:
            lo, hi = self.cycles
            options["target_cycles"] = lo + int(seed) % (hi - lo + 1)
        self._seed = seed
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and self._seed is not None:
            if self.report_path:
                base = self.env.unwrapped
                row = {"seed": int(self._seed), "instruction": base.task_description, "truncated": bool(truncated),
                       **base.cycle_report().to_dict()}
                line = (json.dumps(row) + "\n").encode()
                fd = os.open(self.report_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
                try:
                    os.write(fd, line)
                finally:
                    os.close(fd)
            self._seed = None  # what follows (autoreset) is not an evaluation episode
        return obs, reward, terminated, truncated, info
