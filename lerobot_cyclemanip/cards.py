"""Dataset cards (README.md) rendered from `datasets_cards/`, statistics, and pushing to the Hub.

The card is LeRobot's own (`create_lerobot_dataset_card`: YAML front matter, the info.json dump, the
"made with LeRobot" badge) with our description filled in from `datasets_cards/dataset_card.md` and the
task's `datasets_cards/<task>.md`.
"""

from __future__ import annotations

import importlib.resources
import json
from collections import defaultdict
from pathlib import Path
from string import Template

import numpy as np

from gym_cyclemanip.tasks import TASKS

CARD_TAGS = ["cyclemanip", "cyclic-manipulation", "mujoco", "simulation", "piper"]


def _template(name: str) -> str:
    return (importlib.resources.files("lerobot_cyclemanip.datasets_cards") / name).read_text()


def cycle_statistics(episodes: list[dict]) -> dict:
    """Episodes per N, lengths, frames and evaluator agreement, from the generation record's episodes."""
    by_n = defaultdict(list)
    for e in episodes:
        by_n[int(e["target_cycles"])].append(int(e["length"]))
    lengths = np.array([int(e["length"]) for e in episodes])
    agree = sum(int(e["counted_cycles"]) == int(e["target_cycles"]) for e in episodes)
    return {
        "episodes": len(episodes),
        "frames": int(lengths.sum()),
        "length": {"min": int(lengths.min()), "mean": float(lengths.mean()), "max": int(lengths.max())},
        "agreement": agree / len(episodes),
        "skipped_seeds": sum(len(e.get("skipped_attempts", [])) for e in episodes),
        "per_n": {n: {"episodes": len(v), "mean_length": float(np.mean(v)), "min": min(v), "max": max(v)}
                  for n, v in sorted(by_n.items())},
    }


def format_statistics(stats: dict, task: str) -> str:
    """Plain-text cycle statistics, as `cyclemanip stats` prints them."""
    lines = [f"{task}: {stats['episodes']} episodes, {stats['frames']} frames, length "
             f"{stats['length']['min']}..{stats['length']['max']} (mean {stats['length']['mean']:.1f}); "
             f"evaluator agreement {100 * stats['agreement']:.1f}%; {stats['skipped_seeds']} seeds skipped",
             "   N  episodes  mean length  min  max"]
    for n, s in stats["per_n"].items():
        lines.append(f"  {n:>2}  {s['episodes']:>8}  {s['mean_length']:>11.1f}  {s['min']:>3}  {s['max']:>3}")
    return "\n".join(lines)


def render_description(plan, episodes: list[dict], command: str | None) -> str:
    task = TASKS[plan.task]
    stats = cycle_statistics(episodes)
    rows = "\n".join(f"| {n} | {s['episodes']} | {s['mean_length']:.1f} | {s['min']} | {s['max']} |"
                     for n, s in stats["per_n"].items())
    lo, hi = plan.cycles
    return Template(_template("dataset_card.md")).substitute(
        title=f"CycleManip {plan.task.replace('_', ' ')}",
        task_text=_template(f"{plan.task}.md").strip(),
        gym_id=f"gym_cyclemanip/{task.gym_id}",
        counting_signal=task.counting_signal,
        end_condition=task.end_condition_text,
        episodes=stats["episodes"],
        frames=stats["frames"],
        len_min=stats["length"]["min"],
        len_mean=f"{stats['length']['mean']:.1f}",
        len_max=stats["length"]["max"],
        agreement=f"{100 * stats['agreement']:.1f}%",
        skipped=stats["skipped_seeds"],
        per_n_rows=rows,
        image_size=plan.image_size,
        n_points=plan.n_points,
        object_body=task.object_body,
        example_instruction=episodes[0]["instruction"],
        command=command or f"cyclemanip generate --task {plan.task} --episodes {plan.episodes} "
                           f"--cycles {lo}-{hi} --repo-id {plan.repo_id} --seed {plan.seed}",
        seed=plan.seed,
        cycles_lo=lo,
        cycles_hi=hi,
        n_counts=hi - lo + 1,
    )


def card_kwargs(plan, episodes: list[dict], command: str | None) -> dict:
    """Keyword arguments for LeRobot's card (also what `push_to_hub` forwards to it)."""
    return {"tags": CARD_TAGS + [plan.task], "license": "apache-2.0",
            "dataset_description": render_description(plan, episodes, command),
            "paper": "CycleManip (CVPR 2026)"}


def write_card(root: Path, plan, episodes: list[dict], command: str | None) -> Path:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    meta = LeRobotDatasetMetadata(plan.repo_id, root=root)
    kwargs = card_kwargs(plan, episodes, command)
    card = create_lerobot_dataset_card(dataset_info=meta.info, **kwargs)
    path = Path(root) / "README.md"
    card.save(path)
    return path


def load_generation_record(root: Path) -> dict:
    path = Path(root) / "meta" / "cyclemanip.json"
    if not path.exists():
        raise FileNotFoundError(f"{root} has no meta/cyclemanip.json: it is not a dataset made by "
                                f"`cyclemanip generate` (or its generation did not finish)")
    return json.loads(path.read_text())
