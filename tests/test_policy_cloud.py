"""The point-cloud path a robot can run (issue 27): `cyclemanip generate --cloud-only` writes a dataset of what a
robot with a depth camera has (no video, no simulator object state) that LeRobot loads; `lerobot-train
--policy.type=cyclemanip --policy.preset=cpu_cloud` trains on it; `lerobot-eval` and `cyclemanip eval` run the
checkpoint on the env's point-cloud observations."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run

BIN = Path(sys.executable).parent


def refused(*cmd):
    """A command that must fail: its completed process."""
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"))
    assert proc.returncode != 0, proc.stdout[-2000:]
    return proc
REPO = "local/cloud_only"
TINY = ["--policy.type=cyclemanip", "--policy.preset=cpu_cloud", "--policy.fusion_dim=32",
        "--policy.regression_hidden=32", "--policy.history_d_model=16", "--policy.history_ff=32",
        "--policy.num_points=32", "--policy.scheduler_warmup_steps=1", "--policy.push_to_hub=false",
        "--policy.device=cpu"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("cloud_only") / "dataset"
    out = run(BIN / "cyclemanip", "generate", "--task", "bottle_shaking", "--episodes", 2, "--cycles", "1-2",
              "--workers", 2, "--cloud-only", "--image-size", 64, "--n-points", 64, "--noise", 0.02,
              "--noise-fraction", 0.5, "--root", root, "--repo-id", REPO)
    return root, out.stdout


def test_cloud_only_dataset_has_what_a_robot_has(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, stdout = dataset
    assert "cloud only" in stdout
    ds = LeRobotDataset(REPO, root=root)
    assert ds.meta.total_episodes == 2
    observed = {k for k in ds.meta.features if k.startswith("observation.")}
    assert observed == {"observation.state", "observation.ee_pose", "observation.point_cloud"}
    assert not ds.meta.video_keys and not (root / "videos").exists()
    cloud = ds[10]["observation.point_cloud"].numpy()
    assert cloud.shape == (64, 6) and cloud[:, 2].min() > 0.76  # above the table
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    assert record["observations"] == "cloud" and record["plan"]["cloud_only"] is True
    assert "Cloud only" in (root / "README.md").read_text()
    # the two kinds of dataset exclude each other, with an error that says why
    both = refused(BIN / "cyclemanip", "generate", "--task", "bottle_shaking", "--episodes", 1, "--state-only",
                   "--cloud-only", "--root", root.parent / "both", "--repo-id", "local/both")
    assert "exclude each other" in both.stderr
    assert not (root.parent / "both").exists()


def test_cpu_cloud_trains_with_lerobot_train_and_runs_in_lerobot_eval(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "train"
    run(BIN / "lerobot-train", *TINY, f"--dataset.repo_id={REPO}", f"--dataset.root={root}", f"--output_dir={out}",
        "--batch_size=8", "--steps=3", "--save_freq=3", "--log_freq=1", "--num_workers=0")
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["preset_applied"] == "cpu_cloud" and cfg["high_overhead_key"] == "observation.point_cloud"
    assert cfg["num_points"] == 32 and cfg["n_high_frames"] == 4 and cfg["head"] == "regression"
    assert "observation.environment_state" not in cfg["input_features"]
    # the encoder's scale comes from the clouds: the crop's z range, not a default of -1..1
    from safetensors.torch import load_file

    weights = load_file(ckpt / "model.safetensors")
    low, high = weights["model.points_low"].numpy(), weights["model.points_high"].numpy()
    assert low.shape == (3,) and 0.76 < low[2] < high[2] < 1.6
    ev = tmp_path / "eval"
    run(BIN / "lerobot-eval", f"--policy.path={ckpt}", "--env.type=cyclemanip", "--env.task=BottleShaking-v0",
        "--env.obs_type=point_cloud", "--env.image_size=64", "--env.n_points=64", "--env.episode_length=15",
        "--eval.n_episodes=2", "--eval.batch_size=2", "--eval.use_async_envs=false", "--policy.device=cpu",
        f"--output_dir={ev}")
    info = json.loads((ev / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2 and np.isfinite(info["overall"]["avg_sum_reward"])
    # cyclemanip eval checks the checkpoint's inputs against the env's first: a cloud policy on a state-only env
    # is refused before anything runs
    state_env = refused(BIN / "cyclemanip", "eval", f"--policy.path={ckpt}", "--env.task=BottleShaking-v0",
                        "--env.obs_type=state", "--eval.n_episodes=1", f"--output_dir={tmp_path / 'refused'}")
    assert "observation.point_cloud: the policy reads it" in state_env.stderr
    assert "pass --env.obs_type=point_cloud" in state_env.stderr and "Nothing was run" in state_env.stderr
    assert not (tmp_path / "refused").exists()
