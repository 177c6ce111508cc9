"""The README's main command, `cyclemanip demo` (what scripts/demo.sh runs): a dataset of every task, then the
shipped trained cyclemanip checkpoint in closed loop on a fresh seed, leaving a video, its cycle report and a
rerun recording."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parent.parent


def test_demo_generates_every_task_then_runs_the_shipped_policy(tmp_path):
    from test_viz import entities, series

    from gym_cyclemanip.tasks import TASKS

    out = tmp_path / "demo"
    proc = subprocess.run([str(BIN / "cyclemanip"), "demo", "--episodes", "1", "--out", str(out),
                           "--policy-seed", "424242"], capture_output=True, text=True, timeout=1500,
                          env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for task in TASKS:
        assert (out / "datasets" / task / "meta" / "info.json").exists(), task
    report = json.loads((out / "policy_eval" / "cycle_reports.jsonl").read_text().splitlines()[0])
    assert report["task"] == "bottle_shaking" and report["seed"] == 424242
    assert report["target_cycles"] == 1 + 424242 % 8  # the eval wrapper spreads N over seeds
    videos = list((out / "policy_eval").rglob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 10_000
    # the rerun recording shows what the policy read (the shipped cloud policy's input cloud) and its progress
    # head's prediction against the true progress, frame by frame
    rrd = out / "policy_episode.rrd"
    assert {"/camera/head", "/world/point_cloud", "/cycles/count"} <= entities(rrd)
    predicted, true = series(rrd, "/progress/predicted"), series(rrd, "/progress/true")
    assert len(predicted) == len(true) > 10 and all(0 <= v <= 1 for _, v in predicted)
    assert f"commanded {report['target_cycles']}, counted {report['counted_cycles']}" in proc.stdout
    # the progress output is not interleaved with encoder chatter
    assert "Starting second pass" not in proc.stderr


def test_a_task_without_a_shipped_checkpoint_is_a_clear_error():
    from lerobot_cyclemanip.showcase import checkpoint

    # every task ships an object-state checkpoint; two ship a cloud one
    with pytest.raises(FileNotFoundError, match="no trained checkpoint for 'egg_beating'.*have: .*cpu/egg_beating"):
        checkpoint("egg_beating", kind="cloud")
    with pytest.raises(FileNotFoundError, match="no trained checkpoint for 'no_such_task'"):
        checkpoint("no_such_task")
    assert (checkpoint("bottle_shaking") / "config.json").exists()
    assert (REPO / "checkpoints" / "README.md").exists()


def test_every_shipped_checkpoint_is_listed_with_its_result():
    """Each folder under checkpoints/<kind>/<task> has its row in checkpoints/README.md and is the one
    `cyclemanip demo --policy-task <task>` finds for its kind."""
    from lerobot_cyclemanip.showcase import CHECKPOINTS, checkpoint

    readme = (CHECKPOINTS / "README.md").read_text()
    shipped = sorted(p for p in CHECKPOINTS.glob("*/*") if (p / "model.safetensors").exists())
    assert len(shipped) >= 10  # all eight tasks from the object state, two from point clouds
    for path in shipped:
        kind, task = path.parent.name, path.name
        assert f"| `{kind}/{task}/` |" in readme, f"{kind}/{task} has no row in checkpoints/README.md"
        assert checkpoint(task, kind) == path
        assert json.loads((path / "train_config.json").read_text())["dataset"]["root"].rstrip("/").endswith(task)
