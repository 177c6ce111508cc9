"""`cyclemanip annotate`: add or repair the per-frame cycle labels of a recorded LeRobotDataset.

Recordings made with lerobot-record carry the operator's cycle-key presses as `cycle.marks` in the action
vector (cumulative count; see lerobot_cyclemanip/teleoperators/cycle_key.py). A second, independent
count comes from the end-effector trajectory: the recorded joint positions are put through the Piper's
forward kinematics (the gym_cyclemanip model, same kinematics as the real arm) and the task's cyclic
motion is counted as peaks of one coordinate of the working arm's tcp while it holds the object (gripper
commanded closed): hammer strikes are minima of its height, bottle shakes maxima, roller strokes maxima
along y (TRACE_RULES; the experts' cycles move the tcp 4-7 cm, the prominence threshold is 2 cm).

Per episode the labels come from (`--source auto`): the marks when they agree with the trajectory; the
trajectory when the marks disagree and the trajectory count equals the number the instruction states
(a missed or double key press is repaired); otherwise the marks, flagged in the report. The dataset gets
`cycle.count` (cycles completed before the frame's action), `cycle.target` (N) and `cycle.progress`
(t / T), like generated datasets, and `observation.ee_pose` (forward kinematics of the recorded joints,
the cyclemanip policy's dense history) when it is missing; `cycle.marks` leaves `action`; the statistics of
what changed are recomputed. The result replaces the dataset in place (written beside it first) unless `--output` is
given, and `meta/cyclemanip_annotation.json` says what was decided for every episode.

Tasks without a rule (see TRACE_RULES) are annotated from the marks alone.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from lerobot_cyclemanip.robots.piper_common import CYCLE_MARKS

LABELS = ("cycle.count", "cycle.target", "cycle.progress")
PROMINENCE = 0.02  # m
MIN_DISTANCE = 3  # frames between two counted cycles
# task -> (tcp axis, sign): the cycles are the peaks (+1 maxima, -1 minima) of this world coordinate of the
# working arm's tcp while it holds. Read off each task's expert (3 seeds, N = 1, 2, 5: exactly N peaks;
# tests/test_robots_annotate.py keeps it so). No rule, so marks only: morse_tapping (its cycles, SOS, are
# taps grouped by timing), chemical_mixing and dual_knife_chopping (two arms make cyclic-looking motions,
# dropper dips or alternating knives, and the arm with more peaks is not always the counted one).
TRACE_RULES = {
    "block_hammering": ("z", -1),  # strikes: the head comes down
    "bottle_shaking": ("z", +1),  # shakes: the bottle rises as it tips
    "carrot_cutting": ("z", -1),  # cuts: the blade comes down
    "egg_beating": ("y", -1),
    "roller_rolling": ("y", +1),  # strokes along the table
}
AXES = {"x": 0, "y": 1, "z": 2}
SOURCES = ("auto", "marks", "detector")
_WORDS = {"once": 1, "twice": 2, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
          "eight": 8, "nine": 9, "ten": 10, "eleven": 11, "twelve": 12}


class AnnotationError(ValueError):
    """The dataset cannot be annotated as asked; the message says why and what to do."""


@dataclass
class EpisodeDecision:
    episode: int
    frames: int
    target: int | None  # N stated by the instruction (None: it states no number)
    marks: int | None  # cycle-key presses in the episode
    detector: int | None  # cycles counted on the end-effector trajectory
    used: str  # "marks" or "detector"
    note: str = ""


def target_from_instruction(text: str) -> int | None:
    """N from 'shake the bottle three times' / '3 times' / 'twice'; None when no count is stated."""
    t = text.lower()
    m = re.search(r"\b(\d+)\s+times?\b", t)
    if m:
        return int(m.group(1))
    for word in ("once", "twice"):
        if re.search(rf"\b{word}\b", t):
            return _WORDS[word]
    m = re.search(r"\b([a-z]+)\s+times?\b", t)
    return _WORDS.get(m.group(1)) if m else None


@lru_cache(maxsize=1)
def _piper_model():
    """The bimanual Piper model for forward kinematics, compiled once per process."""
    from gym_cyclemanip.scene import build_scene
    from gym_cyclemanip.workcell import Workcell

    return Workcell(build_scene(None, 32, 32))


def ee_poses(joints14: np.ndarray) -> np.ndarray:
    """(T, 16) end-effector poses like gym_cyclemanip's `ee_pose` (per arm: tcp xyz, quaternion wxyz,
    gripper) from (T, 14) joint vectors [L6, Lgrip, R6, Rgrip], by forward kinematics of the Piper model."""
    import mujoco

    wc = _piper_model()
    joints14 = np.atleast_2d(joints14)
    out = np.empty((len(joints14), 16))
    for t, q in enumerate(joints14):
        wc.set_joint_vector(np.asarray(q, dtype=float))
        mujoco.mj_kinematics(wc.model, wc.data)
        out[t] = wc.ee_pose()
    return out


def tcp_traces(joints14: np.ndarray) -> np.ndarray:
    """(T, 2, 3) tcp positions of both arms."""
    return ee_poses(joints14).reshape(-1, 2, 8)[:, :, :3]


def trajectory_cycles(task: str, state14: np.ndarray, action14: np.ndarray,
                      tcp: np.ndarray | None = None) -> list[int]:
    """Frame indices of the cycles seen in one episode's end-effector trajectory."""
    from scipy.signal import find_peaks

    axis, sign = TRACE_RULES[task]
    tcp = tcp_traces(state14) if tcp is None else tcp
    best: list[int] = []
    for arm, grip_col in ((0, 6), (1, 13)):
        grip = action14[:, grip_col]
        if grip.max() <= 0:
            continue
        held = np.nonzero(grip < 0.5 * grip.max())[0]
        if held.size < 3:
            continue
        lo, hi = held[0], held[-1] + 1
        signal = tcp[lo:hi, arm, AXES[axis]]
        peaks, _ = find_peaks(sign * signal, prominence=PROMINENCE, distance=MIN_DISTANCE)
        if len(peaks) > len(best):
            best = [int(p + lo) for p in peaks]
    return best


def counts_from_events(n_frames: int, events: list[int]) -> np.ndarray:
    """Per-frame count of events strictly before each frame."""
    counts = np.zeros(n_frames, dtype=np.int64)
    for e in events:
        counts[e + 1:] += 1
    return counts


def decide(marks: np.ndarray | None, detector: list[int] | None, target: int | None, source: str,
           n_frames: int) -> tuple[np.ndarray, str, str]:
    """Per-frame counts for one episode and which source gave them (see the module docstring)."""
    mark_counts = None if marks is None else np.maximum.accumulate(
        np.clip(np.round(marks - marks[0]), 0, None)).astype(np.int64)
    det_counts = None if detector is None else counts_from_events(n_frames, detector)
    if source == "marks" or (source == "auto" and det_counts is None):
        return mark_counts, "marks", ""
    if source == "detector" or mark_counts is None:
        return det_counts, "detector", ""
    m, d = int(mark_counts[-1]), int(det_counts[-1])
    if m == d:
        return mark_counts, "marks", "marks and trajectory agree"
    if target is not None and d == target:
        return det_counts, "detector", f"repaired: {m} key presses, {d} cycles on the trajectory = N"
    note = f"disagree: {m} key presses, {d} cycles on the trajectory" + (f", N = {target}" if target else "")
    return mark_counts, "marks", note


def annotate(root: Path, task: str | None = None, source: str = "auto", output: Path | None = None,
             repo_id: str = "local/annotated", calibration: Path | None = None) -> list[EpisodeDecision]:
    """`calibration`: the depth camera's calibration file (depth_cloud.py), kept with the dataset (an RGB-D
    recording trains the cloud policy with it); a dataset's earlier one is kept when none is given."""
    root = Path(root)
    if source not in SOURCES:
        raise AnnotationError(f"unknown --source {source!r}; choose one of {SOURCES}")
    if not (root / "meta" / "info.json").exists():
        raise AnnotationError(f"{root} is not a LeRobotDataset (no meta/info.json)")
    if task is not None and task not in TRACE_RULES:
        raise AnnotationError(f"no trajectory counter for task {task!r}; known: {sorted(TRACE_RULES)} "
                              "(or annotate from the cycle-key marks alone: omit --task)")
    # LeRobot's dataset stack is heavy to import: only after the checks above
    from lerobot.datasets.dataset_tools import modify_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    feats = ds.meta.features
    camera = None
    if calibration is not None:
        from lerobot_cyclemanip.depth_cloud import CalibrationError, CameraCalibration

        depth_keys = [k for k, f in feats.items() if (f.get("info") or {}).get("is_depth_map")]
        if not depth_keys:
            raise AnnotationError(f"--calibration {calibration}: {root} has no depth video to calibrate (record "
                                  "with a depth camera: use_depth, or --robot.depth=true on the twin)")
        try:
            camera = CameraCalibration.load(calibration)
        except CalibrationError as err:
            raise AnnotationError(str(err)) from None
        depth = feats[depth_keys[0]]["shape"]
        if (camera.intrinsics.height, camera.intrinsics.width) != tuple(depth[:2]):
            raise AnnotationError(f"--calibration {calibration} is for {camera.intrinsics.width}x"
                                  f"{camera.intrinsics.height} frames; {depth_keys[0]} is {depth[1]}x{depth[0]}")
    action_names = list(feats["action"]["names"])
    state_names = list(feats.get("observation.state", {}).get("names") or [])
    has_marks = CYCLE_MARKS in action_names
    if source == "marks" and not has_marks:
        raise AnnotationError(f"{root} has no '{CYCLE_MARKS}' in its action: it was recorded without the cycle "
                              "key; use --source detector --task TASK")
    if source in ("detector", "auto") and task is None and not has_marks:
        raise AnnotationError("no cycle-key marks in this dataset and no --task to count from the trajectory: "
                              f"pass --task ({', '.join(sorted(TRACE_RULES))})")
    if source == "detector" and task is None:
        raise AnnotationError(f"--source detector needs --task ({', '.join(sorted(TRACE_RULES))})")
    joint_idx = [i for i, n in enumerate(action_names) if n != CYCLE_MARKS]
    if task is not None and (len(joint_idx) != 14 or len(state_names) != 14):
        raise AnnotationError(f"the trajectory counter needs the 14 bimanual Piper joints in observation.state "
                              f"and action; this dataset has {len(state_names)} and {len(joint_idx)}")

    hf = ds.hf_dataset.with_format("numpy")
    action = np.stack(hf["action"]).astype(np.float64)
    state = np.stack(hf["observation.state"]).astype(np.float64) if state_names else None
    episode = np.asarray(hf["episode_index"])
    task_index = np.asarray(hf["task_index"])
    tasks = {int(i): t for t, i in zip(ds.meta.tasks.index, ds.meta.tasks["task_index"])}

    n = len(action)
    # Recorded datasets have joints only; the end-effector poses (the cyclemanip policy's dense history)
    # come from forward kinematics, as in generated datasets.
    bimanual_piper = len(state_names) == 14 and len(joint_idx) == 14
    add_ee = bimanual_piper and "observation.ee_pose" not in feats
    ee = ee_poses(state) if bimanual_piper else None
    count = np.zeros((n, 1), np.int64)
    target = np.zeros((n, 1), np.int64)
    progress = np.zeros((n, 1), np.float32)
    decisions = []
    for ep in np.unique(episode):
        rows = np.nonzero(episode == ep)[0]
        T = len(rows)
        stated = target_from_instruction(tasks[int(task_index[rows[0]])])
        marks = action[rows, action_names.index(CYCLE_MARKS)] if has_marks else None
        tcp = ee[rows].reshape(-1, 2, 8)[:, :, :3] if ee is not None else None
        det = (trajectory_cycles(task, state[rows], action[rows][:, joint_idx], tcp) if task is not None
               else None)
        counts, used, note = decide(marks, det, stated, source, T)
        count[rows, 0] = counts
        target[rows, 0] = stated if stated is not None else counts[-1]
        progress[rows, 0] = np.arange(T, dtype=np.float32) / T
        decisions.append(EpisodeDecision(int(ep), T, stated, None if marks is None else int(counts_from_marks(marks)),
                                         None if det is None else len(det), used, note))

    final = Path(output) if output is not None else root
    work = final.with_name(final.name + ".annotating")
    if work.exists():
        shutil.rmtree(work)
    add = {
        "cycle.count": (count, {"dtype": "int64", "shape": (1,), "names": ["cycles_done"]}),
        "cycle.target": (target, {"dtype": "int64", "shape": (1,), "names": ["target_cycles"]}),
        "cycle.progress": (progress, {"dtype": "float32", "shape": (1,), "names": ["progress"]}),
    }
    if add_ee:
        from gym_cyclemanip.workcell import EE_NAMES

        add["observation.ee_pose"] = (ee.astype(np.float32),
                                      {"dtype": "float32", "shape": (16,), "names": list(EE_NAMES)})
    remove = [k for k in LABELS if k in feats]
    if remove:  # repairing: LeRobot refuses to add a feature that exists, so drop the old labels first
        stripped = final.with_name(final.name + ".stripped")
        if stripped.exists():
            shutil.rmtree(stripped)
        ds = modify_features(ds, remove_features=remove, output_dir=stripped, repo_id=repo_id)
    modify_features(ds, add_features=add, output_dir=work, repo_id=repo_id)
    if remove:
        shutil.rmtree(stripped)
    if has_marks:
        _drop_action_column(work, action_names.index(CYCLE_MARKS))
    _recompute_stats(work, [*add, "action"])
    (work / "meta" / "cyclemanip_annotation.json").write_text(json.dumps(
        {"task": task, "source": source, "episodes": [asdict(d) for d in decisions]}, indent=2))
    from lerobot_cyclemanip.depth_cloud import CALIBRATION_FILE

    if camera is not None:
        camera.save(work / CALIBRATION_FILE)
    elif (root / CALIBRATION_FILE).exists():  # LeRobot's rewrite keeps only its own metadata
        shutil.copy(root / CALIBRATION_FILE, work / CALIBRATION_FILE)
    _replace(work, final)
    return decisions


def counts_from_marks(marks: np.ndarray) -> int:
    return int(max(0, round(float(np.max(marks) - marks[0]))))


def _drop_action_column(root: Path, col: int) -> None:
    """Remove one entry of the action vector everywhere it appears: data, info.json, episode stats."""
    import pandas as pd
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.dataset_tools import _write_parquet

    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    names = info["features"]["action"]["names"]
    keep = [i for i in range(len(names)) if i != col]
    info["features"]["action"]["names"] = [names[i] for i in keep]
    info["features"]["action"]["shape"] = [len(keep)]
    info_path.write_text(json.dumps(info, indent=4))
    meta = LeRobotDatasetMetadata("local/annotating", root=root)
    for path in sorted((root / "data").glob("*/*.parquet")):
        df = pd.read_parquet(path)
        df["action"] = [np.asarray(a)[keep] for a in df["action"]]
        _write_parquet(df, path, meta)
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        df = pd.read_parquet(path)
        for c in [c for c in df.columns if c.startswith("stats/action/") and not c.endswith("/count")]:
            df[c] = [np.asarray(v)[keep] for v in df[c]]
        df.to_parquet(path)


def _recompute_stats(root: Path, keys: list[str]) -> None:
    """Statistics of the features that changed, from the data files (only those columns are read), merged
    into meta/stats.json. (LeRobot's `recompute_stats` reads every column and fails on datasets with
    2-D features such as `observation.point_cloud`.)"""
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.io_utils import write_stats

    meta = LeRobotDatasetMetadata("local/annotating", root=root)
    feats = {k: meta.features[k] for k in keys}
    per_episode = []
    for path in sorted((root / "data").glob("*/*.parquet")):
        table = pq.read_table(path, columns=["episode_index", *keys])
        episodes = table.column("episode_index").to_numpy()
        columns = {k: np.asarray(table.column(k).to_pylist(), dtype=np.float64) for k in keys}
        for ep in np.unique(episodes):
            rows = episodes == ep
            data = {k: (v[rows] if v.ndim > 1 else v[rows][:, None]) for k, v in columns.items()}
            per_episode.append(compute_episode_stats(data, feats))
    stats = dict(meta.stats or {})
    stats.update(aggregate_stats(per_episode))
    write_stats(stats, root)


def _replace(work: Path, final: Path) -> None:
    """Move the finished dataset into place; the old one is removed only once the new one is there."""
    if final.exists():
        old = final.with_name(final.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        final.rename(old)
        work.rename(final)
        shutil.rmtree(old)
    else:
        work.rename(final)


def format_decisions(decisions: list[EpisodeDecision]) -> str:
    lines = [f"{'episode':>7} {'frames':>6} {'N':>3} {'marks':>5} {'traj':>4}  used      note"]
    for d in decisions:
        def f(v):
            return "-" if v is None else str(v)
        lines.append(f"{d.episode:>7} {d.frames:>6} {f(d.target):>3} {f(d.marks):>5} {f(d.detector):>4}  "
                     f"{d.used:9s} {d.note}")
    return "\n".join(lines)
