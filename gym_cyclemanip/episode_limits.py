"""Episode limits for commanded counts beyond the trained range (N > 8).

Each task registers `max_episode_steps` as 1.5 x its expert's length at N = 8, the largest count the
datasets and the default evaluation command. Evaluating at N = 9..12 (`--env.cycles=9-12`) needs a limit
that grows with N: the same rule, 1.5 x the expert's planned length at that N, measured by planning the
expert on a few seeds (a plan is waypoints, not a simulation: milliseconds).
"""

from __future__ import annotations

import math

TRAINED_MAX_CYCLES = 8  # the count range of the datasets, the env's default draw, and the registered limits
_CACHE: dict[tuple[str, int], int] = {}


def extrapolation_refusal(task_cls, hi: int) -> str | None:
    """Why counts up to `hi` cannot be commanded on this task (None: they can)."""
    if hi <= TRAINED_MAX_CYCLES:
        return None
    if task_cls.fixed_cycles is not None:
        return (f"{task_cls.name} always makes {task_cls.fixed_cycles} cycles (its count is fixed by the task), so "
                "a commanded count beyond the trained range means nothing there")
    if task_cls.max_cycles is not None and hi > task_cls.max_cycles:
        return f"{task_cls.name} allows at most {task_cls.max_cycles} cycles ({task_cls.max_cycles_reason})"
    return None


def task_class(task: str):
    """The task class of a CLI name ("bottle_shaking") or a gym id ("BottleShaking-v0", with or without
    the "gym_cyclemanip/" prefix)."""
    from gym_cyclemanip.tasks import TASKS

    if task in TASKS:
        return TASKS[task]
    by_id = {cls.gym_id: cls for cls in TASKS.values()}
    name = task.split("/", 1)[-1]
    if name not in by_id:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(by_id)} (or {sorted(TASKS)})")
    return by_id[name]


def episode_limit(task: str, n: int, seeds: int = 4) -> int:
    """Control steps an episode commanding `n` cycles may take: the registered limit up to N = 8, beyond it
    1.5 x the longest expert plan at N = n over `seeds` seeds."""
    from gym_cyclemanip.env import CycleManipEnv

    cls = task_class(task)
    if n <= TRAINED_MAX_CYCLES:
        return cls.max_episode_steps
    refusal = extrapolation_refusal(cls, n)
    if refusal:
        raise ValueError(refusal)
    key = (cls.name, n)
    if key not in _CACHE:
        env = CycleManipEnv(task=cls.name, obs_type="state")
        try:
            longest = 0
            for seed in range(seeds):
                env.reset(seed=seed, options={"target_cycles": n})
                longest = max(longest, len(env.expert()))
        finally:
            env.close()
        _CACHE[key] = max(cls.max_episode_steps, math.ceil(1.5 * longest))
    return _CACHE[key]
