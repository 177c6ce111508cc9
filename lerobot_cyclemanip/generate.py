"""`cyclemanip generate`: expert demonstrations -> a LeRobotDataset v3 with per-frame cycle labels.

Worker processes (spawned: forking after a GL context hangs, notes/mujoco-sim.md §1) simulate and
render episodes; the parent writes them, in episode order, into one LeRobotDataset. The parent is the
only writer because LeRobot 0.6.1 cannot merge datasets that have a 2-D column (its aggregation fails on
the (N, 6) point cloud), so per-worker datasets could not be joined afterwards.

Nothing half-written ever looks like a dataset: everything is written to ROOT.partial/ and renamed to
ROOT in one step at the very end, after the card and the generation record. An interrupted run leaves
only ROOT.partial/, which the next run discards and redoes.

Episode i commands N = lo + i mod (hi - lo + 1) cycles, so every N gets the same share, and its seed
depends only on (--seed, i, attempt): the same command gives the same dataset with any --workers.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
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

    def target_cycles(self, index: int) -> int:
        lo, hi = self.cycles
        return lo + index % (hi - lo + 1)

    def to_json(self) -> dict:
        d = asdict(self)
        d["cycles"] = list(self.cycles)
        return d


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


_WORKER_ENV = None


def quiet_libraries() -> None:
    """Keep the SVT-AV1 banner and the `datasets` per-episode "Map" bars out of the progress output.
    libav's one-line "Starting second pass" notice per episode still shows: LeRobot's encoder restores
    libav's default log callback after every video file, which cannot be overridden from outside."""
    os.environ.setdefault("SVT_LOG", "1")  # errors only
    import av
    import datasets

    av.logging.set_level(av.logging.ERROR)
    datasets.disable_progress_bars()


def _worker_init(plan: GenerationPlan) -> None:
    # One llvmpipe thread per worker: two workers on two cores scale almost linearly (notes §1).
    os.environ.setdefault("LP_NUM_THREADS", "1")
    # The single writer (the parent) is the bottleneck; let it win the CPU when workers compete for it.
    os.nice(10)
    os.environ.setdefault("MUJOCO_GL", "egl")
    global _WORKER_ENV
    from gym_cyclemanip import gym_id
    from lerobot_cyclemanip.recording import make_env

    _WORKER_ENV = make_env(gym_id(plan.task), plan.image_size, plan.n_points)


def _record(args):
    from lerobot_cyclemanip.recording import record_expert_episode

    plan, index = args
    return record_expert_episode(_WORKER_ENV, index, plan.target_cycles(index), plan.seed)


def _summary(ep) -> dict:
    return {"episode_index": ep.index, "seed": ep.seed, "target_cycles": ep.target_cycles,
            "length": ep.length, "instruction": ep.instruction,
            "counted_cycles": ep.report["counted_cycles"], "cycle_steps": ep.report["cycle_steps"],
            "skipped_attempts": ep.skipped}


def generate(plan: GenerationPlan, root: Path, workers: int = 2, overwrite: bool = False,
             command: str | None = None, show_progress: bool = True) -> Path:
    """Generate the dataset of `plan` at `root` (see the module docstring). Returns `root`."""
    from lerobot_cyclemanip.cards import write_card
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
    jobs = [(plan, i) for i in range(plan.episodes)]
    ctx = mp.get_context("spawn")
    writer = EpisodeWriter(data_dir, plan.repo_id, plan.image_size, plan.n_points)
    with tqdm(total=plan.episodes, desc=f"{plan.task}", unit="ep", disable=not show_progress,
              file=sys.stderr) as bar, writer:
        with ctx.Pool(processes=max(1, min(workers, plan.episodes)), initializer=_worker_init,
                      initargs=(plan,)) as pool:
            for ep in pool.imap(_record, jobs):  # ordered: episode i is always the dataset's episode i
                writer.add(ep)
                episodes.append(_summary(ep))
                bar.update(1)
    record = {"generator": "lerobot_cyclemanip.generate", "plan": plan.to_json(), "command": command,
              "seconds": round(time.time() - started, 1), "workers": workers, "episodes": episodes}
    (data_dir / "meta" / "cyclemanip.json").write_text(json.dumps(record, indent=1))
    write_card(data_dir, plan, episodes, command)
    if root.exists():  # --overwrite: the old dataset goes only once the new one is complete
        shutil.rmtree(root)
    data_dir.rename(root)
    shutil.rmtree(work)
    return root
