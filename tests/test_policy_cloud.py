"""The point-cloud path a robot can run (issue 27), driven the way a user runs it: `cyclemanip bench --preset
smoke_cloud` generates a cloud-only dataset (what a robot with a depth camera has: no video, no simulator object
state) with `cyclemanip generate --cloud-only`, trains `--policy.preset=cpu_cloud` with `lerobot-train`, and
evaluates it with `cyclemanip eval` on the env's point-cloud observations; the checkpoint then runs in the stock
`lerobot-eval`, and a cloud policy on an env without clouds is refused before anything runs. It asserts nothing
about success rates."""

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


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("cloud_bench") / "bench"
    proc = run(BIN / "cyclemanip", "bench", "--tasks", "bottle_shaking", "--methods", "cyclemanip", "--preset",
               "smoke_cloud", "--out", out, timeout=1200)
    return out, proc.stdout


def test_the_cloud_bench_trains_and_evaluates_from_clouds_only(bench):
    out, stdout = bench
    rows = json.loads((out / "results.json").read_text())
    assert [(r["task"], r["method"]) for r in rows] == [("bottle_shaking", "cyclemanip")]
    row = rows[0]
    assert row["preset"] == "smoke_cloud" and row["obs"] == "point cloud + joints + ee-pose history"
    assert row["head"] == "regression" and row["episodes"] == 2 and sum(row["outcomes"].values()) == 2
    assert "cloud only" in (out / "results.md").read_text()
    # the dataset: what a robot has, and LeRobot loads it
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = out / "datasets" / "bottle_shaking"
    ds = LeRobotDataset("local/bench_bottle_shaking", root=root)
    assert ds.meta.total_episodes == 4
    observed = {k for k in ds.meta.features if k.startswith("observation.")}
    assert observed == {"observation.state", "observation.ee_pose", "observation.point_cloud"}
    assert not ds.meta.video_keys and not (root / "videos").exists()
    cloud = ds[10]["observation.point_cloud"].numpy()
    assert cloud.shape == (64, 6) and cloud[:, 2].min() > 0.76  # above the table
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    assert record["observations"] == "cloud" and record["plan"]["cloud_only"] is True
    assert "Cloud only" in (root / "README.md").read_text()
    # the policy: the cloud preset, no object state among its inputs, the encoder scaled by the clouds (the crop's
    # z range, not a default of -1..1)
    ckpt = out / "train" / "bottle_shaking" / "cyclemanip" / "checkpoints" / "000004" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["preset_applied"] == "cpu_cloud" and cfg["high_overhead_key"] == "observation.point_cloud"
    assert cfg["num_points"] == 32 and cfg["n_high_frames"] == 4 and cfg["point_mlp_dims"] == [32, 64, 128]
    assert "observation.environment_state" not in cfg["input_features"]
    from safetensors.torch import load_file

    weights = load_file(ckpt / "model.safetensors")
    low, high = weights["model.points_low"].numpy(), weights["model.points_high"].numpy()
    assert low.shape == (3,) and 0.76 < low[2] < high[2] < 1.6


def test_the_cloud_checkpoint_runs_in_lerobot_eval_and_is_refused_without_clouds(bench, tmp_path):
    out, _ = bench
    ckpt = out / "train" / "bottle_shaking" / "cyclemanip" / "checkpoints" / "000004" / "pretrained_model"
    ev = tmp_path / "eval"
    run(BIN / "lerobot-eval", f"--policy.path={ckpt}", "--env.type=cyclemanip", "--env.task=BottleShaking-v0",
        "--env.obs_type=point_cloud", "--env.image_size=64", "--env.n_points=64", "--env.episode_length=15",
        "--eval.n_episodes=2", "--eval.batch_size=2", "--eval.use_async_envs=true", "--policy.device=cpu",
        f"--output_dir={ev}")  # async: each env in its own process, as lerobot-eval runs it by default
    info = json.loads((ev / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2 and np.isfinite(info["overall"]["avg_sum_reward"])
    state_env = refused(BIN / "cyclemanip", "eval", f"--policy.path={ckpt}", "--env.task=BottleShaking-v0",
                        "--env.obs_type=state", "--eval.n_episodes=1", f"--output_dir={tmp_path / 'refused'}")
    assert "observation.point_cloud: the policy reads it" in state_env.stderr
    assert "pass --env.obs_type=point_cloud" in state_env.stderr and "Nothing was run" in state_env.stderr
    assert not (tmp_path / "refused").exists()
    # the two kinds of dataset exclude each other, with an error that says why, and nothing is written
    both = refused(BIN / "cyclemanip", "generate", "--task", "bottle_shaking", "--episodes", 1, "--state-only",
                   "--cloud-only", "--root", tmp_path / "both", "--repo-id", "local/both")
    assert "exclude each other" in both.stderr and not (tmp_path / "both").exists()


def test_generate_with_a_real_cameras_depth(bench, tmp_path):
    """`generate --depth-noise --cloud-robot-margin 0.02`: the clouds a real camera gives, from the same simulation
    as the exact ones (the bench's dataset above: its episode 0 is clean, N = 1, from the same seed)."""
    out, _ = bench
    root = tmp_path / "noisy"
    run(BIN / "cyclemanip", "generate", "--task", "bottle_shaking", "--episodes", 1, "--cloud-only", "--depth-noise",
        "--cloud-robot-margin", 0.02, "--image-size", 64, "--n-points", 64, "--root", root, "--repo-id", "local/noisy", "--workers", 1)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    noisy = LeRobotDataset("local/noisy", root=root)
    exact = LeRobotDataset("local/bench_bottle_shaking", root=out / "datasets" / "bottle_shaking")
    frames = [i for i in range(len(exact)) if int(exact[i]["episode_index"]) == 0]
    assert len(noisy) == len(frames)
    for i in frames[::20]:
        assert np.array_equal(noisy[i]["observation.state"].numpy(), exact[i]["observation.state"].numpy())
    differ = [not np.array_equal(noisy[i]["observation.point_cloud"].numpy(), exact[i]["observation.point_cloud"].numpy())
              for i in frames[::20]]
    assert all(differ)
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    assert record["plan"]["depth_noise"] is True and record["plan"]["robot_margin"] == 0.02
    card = (root / "README.md").read_text()
    assert "Noisy depth" in card and "within 2 cm of the arms" in card
    # a state-only dataset renders no depth to make noisy: refused, nothing written
    proc = refused(BIN / "cyclemanip", "generate", "--task", "bottle_shaking", "--episodes", 1, "--state-only",
                   "--depth-noise", "--root", tmp_path / "state", "--repo-id", "local/state")
    assert "--state-only renders none" in proc.stderr and not (tmp_path / "state").exists()


@pytest.mark.parametrize("lead", [(5,), (3, 4)])
def test_the_cloud_encoders_training_path_is_the_max_pool_it_replaces(lead):
    """Without a per-point LayerNorm the encoder trains through the arg-max points of its last layer only
    (encoders.PointCloudEncoder._pooled_with_sparse_backward): the same features and the same gradients as the
    plain max pool, which inference runs, to float rounding."""
    import torch

    from lerobot_policy_cyclemanip.encoders import PointCloudEncoder

    torch.manual_seed(0)
    enc = PointCloudEncoder(3, 16, (8, 16, 32), norm=False)
    points = torch.randn(*lead, 40, 3)
    sparse = enc(points)

    def dense(p):
        return enc.out(enc.point_mlp(p).max(dim=-2).values)

    torch.testing.assert_close(sparse, dense(points))
    weights = torch.randn_like(sparse)  # any downstream loss
    grads = [torch.autograd.grad((f(points) * weights).sum(), list(enc.parameters())) for f in (enc, dense)]
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    last = enc.point_mlp[-2]
    assert last.weight.shape == (32, 16) and grads[0][4].shape == last.weight.shape
    assert grads[0][4].abs().sum() > 0  # the last per-point layer learns through the picked points
    with torch.no_grad():  # inference takes the plain max pool
        torch.testing.assert_close(enc(points), dense(points))
