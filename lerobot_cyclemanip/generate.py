"""`cyclemanip generate`: expert demonstrations -> a LeRobotDataset v3 with per-frame cycle labels.

Worker processes (spawned: forking after a GL context hangs, notes/mujoco-sim.md §1) simulate and
render episodes; the parent writes them, in episode order, into one LeRobotDataset. The parent is the
only writer because LeRobot 0.6.1 cannot merge datasets that have a 2-D column (its aggregation fails on
the (N, 6) point cloud), so per-worker datasets could not be joined afterwards by it (merge.py joins the
parts of `--shard`, below, with its own parquet writing).

Nothing half-written ever looks like a dataset: everything is written to ROOT.partial/ and renamed to
ROOT in one step at the very end, after the card and the generation record. An interrupted run leaves
only ROOT.partial/, which the next run discards and redoes.

Episode i commands N = lo + i mod (hi - lo + 1) cycles, so every N gets the same share, and its seed
depends only on (--seed, i, attempt): the same command gives the same dataset with any --workers.

`--state-only` simulates without rendering (env obs_type "state") and writes no video and no point cloud.
`--cloud-only` renders depth only for the point cloud (env obs_type "point_cloud") and writes no video and no
`observation.environment_state`: a dataset of what a robot with a depth camera observes.
`--depth-noise` renders the depth through a camera that is not perfect (gym_cyclemanip/depth_noise.py: range-dependent
noise, missing pixels at edges, a calibration error drawn per episode), so that a cloud policy trains on the clouds a
real camera gives; the simulation, and so every other column, is the noise-free run's. `--cloud-robot-margin M`
widens the distance within which points count as the arms' own (a calibration error shifts them off the model).
`--noise SIGMA` executes a share `--noise-fraction` of the episodes with arm-joint noise (recording.py);
which ones is fixed by the plan (`GenerationPlan.is_noisy`), again independent of the workers. The record
gives each episode's `noisy` flag and `attempts`, and the kept fraction of noisy and clean attempts.

`--shard I/K` (`GenerationPlan.shard`) writes only the episodes i with i mod K == I of the dataset the
same command writes whole, each exactly as the whole run would (seed, N and noise depend only on i), so
that K machines can each write one part; `cyclemanip merge` (merge.py) joins the K parts into the whole
dataset. A shard's record has the shard in its plan and each episode's index i in the whole dataset as
its `episode_index` (its position in the shard is i // K).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from fractions import Fraction
from math import floor
from pathlib import Path

from tqdm import tqdm


@dataclass(frozen=True)
class GenerationPlan:
    task: str
    episodes: int
    cycles: tuple[int, int]
    repo_id: str
    seed: int = 0
    image_size: int = 224
    n_points: int = 1024
    state_only: bool = False  # no rendering: no video, no point cloud
    cloud_only: bool = False  # the point cloud, no video, no object state: what a robot with a depth camera has
    depth_noise: bool = False  # the depth frame a real camera gives (gym_cyclemanip/depth_noise.py)
    robot_margin: float = 0.01  # m: cloud points this near the arms' model are removed as the arms' own
    noise_sigma: float = 0.0  # rad, stationary std of the arm-joint noise; 0: every episode clean
    noise_rho: float = 0.9
    noise_fraction: float = 0.0  # share of noisy episodes
    hold_steps: int = 20  # still frames recorded after each episode's end
    shard: tuple[int, int] | None = None  # (I, K): only the episodes i with i mod K == I; None: all

    def __post_init__(self):
        if self.shard is not None:
            index, count = (int(x) for x in self.shard)
            object.__setattr__(self, "shard", (index, count))
            if count < 1:
                raise ValueError(f"--shard I/K needs K >= 1 parts, got K = {count}")
            if not 0 <= index < count:
                raise ValueError(f"--shard {index}/{count}: the part I must be one of 0..{count - 1} (0 <= I < K)")
            if count > self.episodes:
                raise ValueError(f"--shard {index}/{count} with --episodes {self.episodes}: K = {count} parts "
                                 f"of {self.episodes} episodes would leave parts without episodes; use at most "
                                 f"K = {self.episodes}")
        if self.state_only and self.cloud_only:
            raise ValueError("--state-only and --cloud-only exclude each other: the first writes no point cloud, "
                             "the second no object state; choose one")
        if self.depth_noise and self.state_only:
            raise ValueError("--depth-noise changes the rendered depth, and --state-only renders none: drop one "
                             "(--cloud-only writes the cloud a depth camera sees)")
        if not 0 <= self.robot_margin < 0.2:
            raise ValueError(f"--cloud-robot-margin must be in [0, 0.2) metres, got {self.robot_margin}")
        if not self.noise_sigma >= 0:
            raise ValueError(f"--noise must be >= 0 (rad), got {self.noise_sigma}")
        if not 0 <= self.noise_rho < 1:
            raise ValueError(f"--noise-rho must be in [0, 1), got {self.noise_rho}")
        if not 0 <= self.noise_fraction <= 1:
            raise ValueError(f"--noise-fraction must be in [0, 1], got {self.noise_fraction}")
        if self.hold_steps < 0:
            raise ValueError(f"--hold-steps must be >= 0, got {self.hold_steps}")

    @property
    def observations(self) -> str:
        """What the dataset observes (dataset_format.OBSERVATIONS)."""
        return "state" if self.state_only else "cloud" if self.cloud_only else "all"

    def episode_indices(self) -> range:
        """The indices i (in the whole dataset) of the episodes this plan writes, in order."""
        if self.shard is None:
            return range(self.episodes)
        index, count = self.shard
        return range(index, self.episodes, count)

    def target_cycles(self, index: int) -> int:
        lo, hi = self.cycles
        return lo + index % (hi - lo + 1)

    def is_noisy(self, index: int) -> bool:
        """Episode `index` is noisy iff floor((j+1) F + p/K) > floor(j F + p/K), where K counts are cycled
        (index = j K + p: round j, count position p). With one count this is floor((i+1) F) > floor(i F):
        noisy episodes spread evenly over the indices. The phase p/K spreads them evenly over the counts
        too: without it, F = 1/2 with 8 counts would make every even N noisy and every odd N clean."""
        if self.noise_sigma <= 0:
            return False
        lo, hi = self.cycles
        j, p = divmod(index, hi - lo + 1)
        f, x = Fraction(str(self.noise_fraction)), Fraction(p, hi - lo + 1)
        return floor((j + 1) * f + x) > floor(j * f + x)

    def to_json(self) -> dict:
        d = asdict(self)
        d["cycles"] = list(self.cycles)
        if not self.cloud_only:
            del d["cloud_only"]  # a plan's record is what it was before cloud-only datasets existed
        if not self.depth_noise:
            del d["depth_noise"]  # ... and before noisy depth existed
        if self.robot_margin == 0.01:
            del d["robot_margin"]  # ... and before the margin was an option
        if self.shard is None:
            del d["shard"]  # an unsharded plan's record is what it was before shards existed
        else:
            d["shard"] = list(self.shard)
        return d


def with_flags(argv: list[str], values: dict[str, str], drop: tuple[str, ...] = ()) -> list[str]:
    """A generate command line (argv) with the flags of `values` set to those values (added where missing) and
    the flags in `drop` removed; both `--flag value` and `--flag=value` are understood. A dataset's record keeps
    the command that makes it alone: one of a `--task a,b` run (cli.py), or a merge of shards (merge.py)."""
    out, k = [], 0
    values = dict(values)
    while k < len(argv):
        name, eq, _ = argv[k].partition("=")
        step = 1 if eq else 2
        if name in drop:
            k += step
            continue
        if name in values:
            value = values.pop(name)
            out += [f"{name}={value}"] if eq else [name, value]
            k += step
            continue
        out.append(argv[k])
        k += 1
    return out + [a for name, value in values.items() for a in (name, value)]


def parse_cycles(text: str) -> tuple[int, int]:
    """'1-8' -> (1, 8); '3' -> (3, 3)."""
    try:
        parts = [int(p) for p in text.split("-")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not 1 <= parts[0] <= parts[1]:
        raise ValueError(f"--cycles must look like '1-8' or '3' with 1 <= lo <= hi, got {text!r}")
    return parts[0], parts[1]


def parse_shard(text: str) -> tuple[int, int]:
    """'1/4' -> (1, 4): part I of K (0 <= I < K)."""
    parts = text.split("/")
    try:
        index, count = (int(p) for p in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        index = count = None
    if index is None:
        raise ValueError(f"--shard must look like I/K, part I of K parts (0 <= I < K), e.g. 0/4; got {text!r}")
    if count < 1:
        raise ValueError(f"--shard {text}: K, the number of parts, must be at least 1")
    if not 0 <= index < count:
        raise ValueError(f"--shard {text}: the part I must be one of 0..{count - 1} (0 <= I < K)")
    return index, count


_WORKER_ENV = None  # in a recording worker: its env, for the plan _WORKER_KEY
_WORKER_KEY = None


def quiet_libraries() -> None:
    """Keep the SVT-AV1 banner, libav's per-episode "Starting second pass" notice and the `datasets`
    per-episode "Map" bars out of the progress output. LeRobot's encoder puts libav's own log callback back
    after every video file, so PyAV's level alone does not hold; libav's level does (that callback obeys it)."""
    os.environ.setdefault("SVT_LOG", "1")  # errors only
    import av
    import datasets

    av.logging.set_level(av.logging.ERROR)
    av.logging.set_libav_level(av.logging.ERROR)
    datasets.disable_progress_bars()


def _worker_init() -> None:
    # One llvmpipe thread per worker: two workers on two cores scale almost linearly (notes §1).
    os.environ.setdefault("LP_NUM_THREADS", "1")
    # The single writer (the parent) is the bottleneck; let it win the CPU when workers compete for it.
    os.nice(10)
    os.environ.setdefault("MUJOCO_GL", "egl")


def _worker_env(plan: GenerationPlan):
    """The worker's env for `plan`, made on its first episode: a pool serves one plan after another (several
    tasks in one `generate`), and keeps only the current plan's env."""
    global _WORKER_ENV, _WORKER_KEY
    key = (plan.task, plan.image_size, plan.n_points, plan.observations, plan.depth_noise, plan.robot_margin)
    if key != _WORKER_KEY:
        from gym_cyclemanip import gym_id
        from lerobot_cyclemanip.recording import make_env

        if _WORKER_ENV is not None:
            _WORKER_ENV.close()
        _WORKER_ENV = make_env(gym_id(plan.task), plan.image_size, plan.n_points, plan.observations,
                               depth_noise=plan.depth_noise, robot_margin=plan.robot_margin)
        _WORKER_KEY = key
    return _WORKER_ENV


def worker_pool(workers: int):
    """The pool of `workers` recording processes; pass it to several `generate` calls to pay their start-up
    (spawned processes import MuJoCo, gymnasium and LeRobot's dataset code anew) only once."""
    return mp.get_context("spawn").Pool(processes=max(1, workers), initializer=_worker_init)


def _record(args):
    from lerobot_cyclemanip.recording import NoiseSpec, record_expert_episode

    plan, index = args
    noise = NoiseSpec(plan.noise_sigma, plan.noise_rho) if plan.is_noisy(index) else None
    return record_expert_episode(_worker_env(plan), index, plan.target_cycles(index), plan.seed, noise=noise,
                                 hold_steps=plan.hold_steps)


def _summary(ep) -> dict:
    return {"episode_index": ep.index, "seed": ep.seed, "target_cycles": ep.target_cycles,
            "length": ep.length, "instruction": ep.instruction,
            "counted_cycles": ep.report["counted_cycles"], "cycle_steps": ep.report["cycle_steps"],
            "noisy": ep.noisy, "attempts": ep.attempts, "end_step": ep.end_step,
            "skipped_attempts": ep.skipped}


def generate(plan: GenerationPlan, root: Path, workers: int = 2, overwrite: bool = False,
             command: str | None = None, show_progress: bool = True, pool=None) -> Path:
    """Generate the dataset of `plan` at `root` (see the module docstring). Returns `root`. `pool`: a
    `worker_pool` to record in (its size then replaces `workers`), else one of `workers` made for this call."""
    from lerobot_cyclemanip.cards import kept_fractions, write_card
    from lerobot_cyclemanip.dataset_format import EpisodeWriter

    quiet_libraries()
    root = Path(root)
    if root.exists() and not overwrite:
        raise FileExistsError(f"{root} already exists; pass --overwrite to replace it or choose another --root")
    work = root.with_name(root.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)  # a previous run was interrupted: its output is incomplete
    work.mkdir(parents=True)
    data_dir = work / "dataset"

    started = time.time()
    episodes = []
    jobs = [(plan, i) for i in plan.episode_indices()]
    writer = EpisodeWriter(data_dir, plan.repo_id, plan.task, plan.image_size, plan.n_points, plan.observations)
    desc = plan.task if plan.shard is None else f"{plan.task} {plan.shard[0]}/{plan.shard[1]}"
    with tqdm(total=len(jobs), desc=desc, unit="ep", disable=not show_progress,
              file=sys.stderr) as bar, writer:
        own = pool is None
        pool = worker_pool(min(workers, len(jobs))) if own else pool
        try:
            # ordered: episode i is always the dataset's episode i (a shard's episode i // K)
            for ep in pool.imap(_record, jobs):
                writer.add(ep)
                episodes.append(_summary(ep))
                bar.update(1)
        finally:
            if own:
                pool.terminate()
    noise = ({"sigma": plan.noise_sigma, "rho": plan.noise_rho, "fraction": plan.noise_fraction,
              "joints": "the 12 arm joints (not the grippers)", "recorded_action": "the clean expert action"}
             if plan.noise_sigma > 0 else None)
    record = {"generator": "lerobot_cyclemanip.generate", "plan": plan.to_json(), "command": command,
              "seconds": round(time.time() - started, 1), "workers": workers,
              "state_only": plan.state_only, "observations": plan.observations, "hold_steps": plan.hold_steps, "noise": noise,
              "kept_fraction": kept_fractions(episodes), "episodes": episodes}
    (data_dir / "meta" / "cyclemanip.json").write_text(json.dumps(record, indent=1))
    write_card(data_dir, plan, episodes, command)
    if root.exists():  # --overwrite: the old dataset goes only once the new one is complete
        shutil.rmtree(root)
    data_dir.rename(root)
    shutil.rmtree(work)
    return root
