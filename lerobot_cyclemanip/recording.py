"""Run one scripted demonstration in a gym_cyclemanip env and keep its frames, or report why not.

A demonstration is kept only when the physical evaluator agrees with the command: the episode ended by
the task's end condition and the counted cycles equal N. Otherwise the seed is skipped and the next
attempt's seed is tried, so a failed demonstration is never recorded.

Two things make the demonstrations learnable rather than only correct (../shared/notes/learning-in-sim.md):
  * noise injection (DART): in a noisy episode the executed action is the expert's plus AR(1) noise on
    the 12 arm joints (`ArmNoise`), while the recorded `action` is the clean expert action, so that the
    frames show the robot off the plan and the labels lead back to it. The noise stops when the plan ends.
  * a still ending: after the end condition has ended the episode, `hold_steps` more frames of the
    expert holding its final target, so that a policy sees what resting looks like.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import gym_cyclemanip  # noqa: F401  (registers the gym ids)
from gym_cyclemanip.expert import ExpertPlanningError

MAX_ATTEMPTS = 10
NOISY_MAX_ATTEMPTS = 30  # a noisy execution fails more often (a missed grasp, a drop); seeds are cheap
HOLD_STEPS = 20  # still frames recorded after the end (1 s)
NOISE_RHO = 0.9  # noise correlation per control step: a slow drift (~0.5 s), not jitter
ARM_JOINTS = np.r_[0:6, 7:13]  # the 12 arm joints of the 14-D action; the grippers get no noise


def episode_seed(base_seed: int, episode_index: int, attempt: int) -> int:
    """Seed of an episode's attempt: independent of the worker that runs it, so runs are reproducible."""
    return int(np.random.SeedSequence([base_seed, episode_index, attempt]).generate_state(1)[0])


def noise_seed(seed: int) -> np.random.SeedSequence:
    """Seed of the noise of the attempt with episode seed `seed` (a stream separate from the env's)."""
    return np.random.SeedSequence([int(seed), 1])


@dataclass(frozen=True)
class NoiseSpec:
    sigma: float  # stationary std (rad) of each arm joint's noise
    rho: float = NOISE_RHO

    def __post_init__(self):
        if not self.sigma >= 0:
            raise ValueError(f"noise sigma must be >= 0 (rad), got {self.sigma}")
        if not 0 <= self.rho < 1:
            raise ValueError(f"noise rho must be in [0, 1), got {self.rho}")


class ArmNoise:
    """Temporally correlated noise on the arm joints: n_t = rho n_{t-1} + sigma sqrt(1 - rho^2) eps_t, from
    n = 0, so its stationary std is sigma. `sample(active=False)` adds no new noise and lets n decay, so a
    noisy episode ends as cleanly as the expert's once the plan has finished."""

    def __init__(self, spec: NoiseSpec, seed: int):
        self.spec = spec
        self.rng = np.random.default_rng(noise_seed(seed))
        self.n = np.zeros(14)

    def sample(self, active: bool = True) -> np.ndarray:
        rho = self.spec.rho
        self.n[ARM_JOINTS] *= rho
        if active:
            self.n[ARM_JOINTS] += self.spec.sigma * np.sqrt(1 - rho * rho) * self.rng.standard_normal(12)
        return self.n.copy()


@dataclass
class RecordedEpisode:
    index: int
    seed: int
    target_cycles: int
    instruction: str
    frames: dict[str, np.ndarray]  # feature name -> (T, ...) array
    report: dict  # the evaluator's report after the still ending
    skipped: list[dict] = field(default_factory=list)  # failed attempts: seed and reason
    noisy: bool = False
    end_step: int = 0  # control steps until the end condition ended the episode; then come hold_steps frames
    hold_steps: int = 0

    @property
    def length(self) -> int:
        return len(self.frames["action"])

    @property
    def attempts(self) -> int:
        """Seeds tried for this episode, the kept one included."""
        return len(self.skipped) + 1


ENV_OBS_TYPE = {"all": "all", "state": "state", "cloud": "point_cloud"}  # a dataset's observations -> the env's


def make_env(task_gym_id: str, image_size: int, n_points: int, observations: str = "all",
             depth_noise: bool = False, robot_margin: float = 0.01) -> gym.Env:
    extra = {"depth_noise": True} if depth_noise else {}  # only when asked, as lerobot_env.py passes them
    if robot_margin != 0.01:
        extra["cloud_robot_margin"] = robot_margin
    return gym.make(task_gym_id, obs_type=ENV_OBS_TYPE[observations], image_size=image_size, n_points=n_points,
                    **extra)


def _attempt(base, seed: int, target_cycles: int, noise: NoiseSpec | None, limit: int, hold_steps: int,
             record: bool) -> tuple[dict | None, dict | None, int, str | None]:
    """One attempt from `seed`: (frames if `record` else None, the evaluator's report, the end step, None) for a
    success, (None, report or None, end step, the reason) for a failure."""
    obs, _ = base.reset(seed=seed, options={"target_cycles": target_cycles})
    try:
        expert = base.expert()
    except ExpertPlanningError as err:
        return None, None, 0, str(err)
    arm_noise = ArmNoise(noise, seed) if noise is not None else None
    rows: dict[str, list] = {k: [] for k in ("observation.state", "observation.ee_pose",
                                             "observation.environment_state", "action",
                                             "cycle.count", "object.pose")}
    if "pixels" in obs:
        rows["observation.images.head"] = []
    if "point_cloud" in obs:
        rows["observation.point_cloud"] = []

    def record_and_step(obs):
        count = expert.cycles_done  # cycles completed before this frame's action
        planning = not expert.finished  # the noise stops with the plan
        action = expert.act()
        if record:
            rows["observation.state"].append(obs["agent_pos"].astype(np.float32))
            rows["observation.ee_pose"].append(obs["ee_pose"].astype(np.float32))
            rows["observation.environment_state"].append(obs["environment_state"].astype(np.float32))
            if "pixels" in obs:
                rows["observation.images.head"].append(obs["pixels"]["head"])
            if "point_cloud" in obs:
                rows["observation.point_cloud"].append(obs["point_cloud"])
            rows["action"].append(action.astype(np.float32))  # the label is always the clean action
            rows["cycle.count"].append(np.array([count], np.int64))
            rows["object.pose"].append(base.object_pose().astype(np.float32))
        executed = action if arm_noise is None else action + arm_noise.sample(active=planning)
        obs, _, terminated, _, _ = base.step(executed)
        return obs, terminated

    terminated = False
    for _ in range(limit):
        obs, terminated = record_and_step(obs)
        if terminated:
            break
    report = base.cycle_report().to_dict()
    if not report["success"]:
        reason = report["failure"] or "episode did not end within the step limit"
        if not terminated:
            reason = f"not finished after {limit} steps ({reason})"
        return None, report, 0, reason
    end_step = report["steps"]
    # The still ending: the env may be stepped after it terminated; the end condition stays met.
    for _ in range(hold_steps):
        obs, _ = record_and_step(obs)
    report = base.cycle_report().to_dict()
    if not report["success"]:  # a still arm cannot undo a success; if it did, say so and skip
        return None, report, end_step, (f"the {hold_steps} still frames after the end broke the success: "
                                        f"{report['failure']}")
    return ({k: np.stack(v) for k, v in rows.items()} if record else None), report, end_step, None


@contextmanager
def _unrendered(base):
    """The env's observations without the camera (joints, poses, object state) for a while. Rendering only reads
    the simulation, and the cloud's random streams are drawn afresh at every reset, so a rerun of the same seed
    with the camera is the same episode (tests/test_generate_noise.py checks it frame by frame)."""
    obs_type, base.obs_type = base.obs_type, "state"
    try:
        yield
    finally:
        base.obs_type = obs_type


def record_expert_episode(env: gym.Env, index: int, target_cycles: int, base_seed: int,
                          max_attempts: int | None = None, noise: NoiseSpec | None = None,
                          hold_steps: int = HOLD_STEPS) -> RecordedEpisode:
    """Record the demonstration of episode `index`, executed with `noise` if given, and followed by
    `hold_steps` still frames; raises RuntimeError after `max_attempts` failures (default MAX_ATTEMPTS,
    NOISY_MAX_ATTEMPTS with noise)."""
    if max_attempts is None:
        max_attempts = NOISY_MAX_ATTEMPTS if noise is not None else MAX_ATTEMPTS
    if hold_steps < 0:
        raise ValueError(f"hold_steps must be >= 0, got {hold_steps}")
    skipped = []
    base = env.unwrapped
    limit = env.spec.max_episode_steps if env.spec is not None else base.cyclic_task.max_episode_steps
    # A noisy attempt fails often (the cpu presets' hammering kept 4 in 10 of them) and with a camera most of its
    # cost is the rendering (a 128 px cloud frame ~11 ms against ~2 ms of physics and expert): such an attempt is
    # first run without the camera, and only one that succeeds is run again to record.
    check_first = noise is not None and base.obs_type != "state"
    for attempt in range(max_attempts):
        seed = episode_seed(base_seed, index, attempt)
        checked = None
        if check_first:
            with _unrendered(base):
                _, checked, _, reason = _attempt(base, seed, target_cycles, noise, limit, hold_steps, record=False)
            if reason is not None:
                skipped.append({"seed": seed, "reason": reason})
                continue
        frames, report, end_step, reason = _attempt(base, seed, target_cycles, noise, limit, hold_steps, record=True)
        if checked is not None and (reason is not None or report != checked):
            raise RuntimeError(f"episode {index}, seed {seed}: recorded with the camera it went otherwise than "
                               f"without it ({reason or report} against {checked}); the simulation must not "
                               "depend on rendering")
        if reason is not None:
            skipped.append({"seed": seed, "reason": reason})
            continue
        length = len(frames["action"])
        target = base.target_cycles  # the env may fix the count (MorseTapping: always 9, SOS)
        frames["cycle.target"] = np.full((length, 1), target, np.int64)
        frames["cycle.progress"] = (np.arange(length, dtype=np.float32) / length)[:, None]
        return RecordedEpisode(index, seed, target, base.task_description, frames, report, skipped,
                               noisy=noise is not None, end_step=end_step, hold_steps=hold_steps)
    kind = f"noisy (sigma {noise.sigma} rad, rho {noise.rho}) " if noise is not None else ""
    hint = ("; a smaller --noise sigma or --noise-fraction keeps more noisy attempts" if noise is not None
            else "")
    raise RuntimeError(f"episode {index} (N={target_cycles}): the {kind}expert failed {max_attempts} seeds in a "
                       f"row; last reason: {skipped[-1]['reason']}{hint}")
