"""Run one scripted demonstration in a gym_cyclemanip env and keep its frames, or report why not.

A demonstration is kept only when the physical evaluator agrees with the command: the episode ended by
the task's end condition and the counted cycles equal N. Otherwise the seed is skipped and the next
attempt's seed is tried, so a failed demonstration is never recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import gym_cyclemanip  # noqa: F401  (registers the gym ids)
from gym_cyclemanip.expert import ExpertPlanningError

MAX_ATTEMPTS = 10


def episode_seed(base_seed: int, episode_index: int, attempt: int) -> int:
    """Seed of an episode's attempt: independent of the worker that runs it, so runs are reproducible."""
    return int(np.random.SeedSequence([base_seed, episode_index, attempt]).generate_state(1)[0])


@dataclass
class RecordedEpisode:
    index: int
    seed: int
    target_cycles: int
    instruction: str
    frames: dict[str, np.ndarray]  # feature name -> (T, ...) array
    report: dict
    skipped: list[dict] = field(default_factory=list)  # failed attempts: seed and reason

    @property
    def length(self) -> int:
        return len(self.frames["action"])


def make_env(task_gym_id: str, image_size: int, n_points: int, with_vision: bool = True) -> gym.Env:
    return gym.make(task_gym_id, obs_type="all" if with_vision else "state", image_size=image_size,
                    n_points=n_points)


def record_expert_episode(env: gym.Env, index: int, target_cycles: int, base_seed: int,
                          max_attempts: int = MAX_ATTEMPTS) -> RecordedEpisode:
    """Record the demonstration of episode `index`; raises RuntimeError after `max_attempts` failures."""
    skipped = []
    base = env.unwrapped
    limit = env.spec.max_episode_steps if env.spec is not None else base.cyclic_task.max_episode_steps
    for attempt in range(max_attempts):
        seed = episode_seed(base_seed, index, attempt)
        obs, _ = base.reset(seed=seed, options={"target_cycles": target_cycles})
        try:
            expert = base.expert()
        except ExpertPlanningError as err:
            skipped.append({"seed": seed, "reason": str(err)})
            continue
        rows: dict[str, list] = {k: [] for k in ("observation.state", "observation.ee_pose", "action",
                                                 "cycle.count", "object.pose")}
        if "pixels" in obs:
            rows["observation.images.head"] = []
        if "point_cloud" in obs:
            rows["observation.point_cloud"] = []
        terminated = False
        for _ in range(limit):
            count = expert.cycles_done  # cycles completed before this frame's action
            action = expert.act()
            rows["observation.state"].append(obs["agent_pos"].astype(np.float32))
            rows["observation.ee_pose"].append(obs["ee_pose"].astype(np.float32))
            if "pixels" in obs:
                rows["observation.images.head"].append(obs["pixels"]["head"])
            if "point_cloud" in obs:
                rows["observation.point_cloud"].append(obs["point_cloud"])
            rows["action"].append(action.astype(np.float32))
            rows["cycle.count"].append(np.array([count], np.int64))
            rows["object.pose"].append(base.object_pose().astype(np.float32))
            obs, _, terminated, _, _ = base.step(action)
            if terminated:
                break
        report = base.cycle_report().to_dict()
        if not report["success"]:
            reason = report["failure"] or "episode did not end within the step limit"
            if not terminated:
                reason = f"not finished after {limit} steps ({reason})"
            skipped.append({"seed": seed, "reason": reason})
            continue
        frames = {k: np.stack(v) for k, v in rows.items()}
        length = len(frames["action"])
        target = base.target_cycles  # the env may fix the count (MorseTapping: always 9, SOS)
        frames["cycle.target"] = np.full((length, 1), target, np.int64)
        frames["cycle.progress"] = (np.arange(length, dtype=np.float32) / length)[:, None]
        return RecordedEpisode(index, seed, target, base.task_description, frames, report, skipped)
    raise RuntimeError(f"episode {index} (N={target_cycles}): the expert failed {max_attempts} seeds in a row; "
                       f"last reason: {skipped[-1]['reason']}")
