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

from gym_cyclemanip.environment_state import environment_state_dim
from gym_cyclemanip.tasks import TASKS

CARD_TAGS = ["cyclemanip", "cyclic-manipulation", "mujoco", "simulation", "piper"]


def _template(name: str) -> str:
    return (importlib.resources.files("lerobot_cyclemanip.datasets_cards") / name).read_text()


def kept_fractions(episodes: list[dict]) -> dict:
    """Kept episodes / seeds tried, for noisy and clean episodes separately (None where there were none)."""
    out = {}
    for kind, noisy in (("noisy", True), ("clean", False)):
        eps = [e for e in episodes if bool(e.get("noisy", False)) == noisy]
        tried = sum(int(e.get("attempts", len(e.get("skipped_attempts", [])) + 1)) for e in eps)
        out[kind] = round(len(eps) / tried, 4) if eps else None
    return out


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
        "noisy_episodes": sum(bool(e.get("noisy", False)) for e in episodes),
        "kept_fraction": kept_fractions(episodes),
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
    lines.append(f"kept fraction (kept episodes / seeds tried): {_kept_text(stats)}")
    return "\n".join(lines)


def _kept_percent(stats: dict) -> str:
    kept = stats["kept_fraction"]
    return ", ".join(f"{kind} {100 * kept[kind]:.1f}%" for kind in ("noisy", "clean") if kept[kind] is not None)


def _kept_text(stats: dict) -> str:
    return f"{_kept_percent(stats)} ({stats['noisy_episodes']} of {stats['episodes']} episodes noise-injected)"


def _demonstrations_text(plan, stats: dict) -> str:
    """How the demonstrations were executed: noise injection, the still ending, state only."""
    sigma = getattr(plan, "noise_sigma", 0.0)
    lines = []
    if sigma > 0:
        lines.append(f"- **Noise-injected (DART):** {stats['noisy_episodes']} of {stats['episodes']} episodes "
                     f"were executed with Ornstein-Uhlenbeck noise on the 12 arm joints (stationary std "
                     f"{sigma} rad, correlation {plan.noise_rho} per step, share {plan.noise_fraction}), "
                     f"switched off once the expert's plan had finished. Their `action` column is the clean "
                     f"expert action, their observations are those of the noisy execution. Only episodes the "
                     f"evaluator accepted were kept, of the seeds tried: {_kept_percent(stats)}.")
    else:
        lines.append("- **Clean:** every episode was executed exactly as the expert planned it.")
    hold = getattr(plan, "hold_steps", 0)
    if hold:
        lines.append(f"- **Still ending:** after the end condition held, {hold} more frames of the expert "
                     f"holding its final target were recorded.")
    if getattr(plan, "state_only", False):
        lines.append("- **State only:** simulated without rendering; there is no video and no point cloud.")
    if getattr(plan, "cloud_only", False):
        lines.append("- **Cloud only:** what a robot with a depth camera observes: the head camera's point cloud, "
                     "the joints and the tcp poses; no video and no simulator object state.")
    if getattr(plan, "depth_noise", False):
        lines.append("- **Noisy depth:** the depth frames are a real camera's, not the renderer's exact ones: "
                     "noise that grows with range, missing pixels at depth edges, and a calibration error of a few "
                     "mm and up to a degree per episode (gym_cyclemanip/depth_noise.py); the clouds were made "
                     "from them.")
    if getattr(plan, "robot_margin", 0.01) != 0.01:
        lines.append(f"- **Robot margin:** cloud points within {plan.robot_margin * 100:g} cm of the arms' kinematic "
                     "model were removed as the arms' own (1 cm by default).")
    return "\n".join(lines)


def _column_rows(plan) -> str:
    """The rows of the observation columns that this dataset has."""
    task = TASKS[plan.task]
    bodies = ", ".join(task.state_bodies)
    observations = plan.observations if hasattr(plan, "observations") else "all"
    rows = []
    if observations != "cloud":
        rows.append(f"| `observation.environment_state` | float32 ({environment_state_dim(task)}) | per key object "
                    f"({bodies}): xyz, quaternion wxyz, z-axis, xyz minus left tcp, xyz minus right tcp (simulator "
                    f"state; see the column's names) |")
    if observations == "all":
        rows.append(f"| `observation.images.head` | video {plan.image_size} x {plan.image_size} | head-camera RGB |")
    if observations != "state":
        rows.append(f"| `observation.point_cloud` | float32 ({plan.n_points}, 6) | head depth camera "
                    f"({plan.image_size} x {plan.image_size} depth), world-frame xyz (m) + rgb in [0, 1]: above the "
                    f"table, the arms' own points removed, farthest-point sampled (gym_cyclemanip/point_cloud.py) |")
    return "\n".join(rows)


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
        kept=_kept_text(stats),
        per_n_rows=rows,
        image_size=plan.image_size,
        n_points=plan.n_points,
        observation_rows=_column_rows(plan),
        demonstrations=_demonstrations_text(plan, stats),
        obs_settings=("state only (no rendering)" if getattr(plan, "state_only", False)
                      else f"cloud only, {plan.n_points} points from {plan.image_size} px depth"
                      if getattr(plan, "cloud_only", False) else f"image {plan.image_size} px, {plan.n_points} points"),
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
