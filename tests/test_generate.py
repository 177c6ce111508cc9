"""`cyclemanip generate` end to end: real CLI, real files, loaded back with LeRobot, trained on by stock
`lerobot-train`, and the trained policy evaluated by stock `lerobot-eval` on our env."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CLOUD_REPO, HAMMER_ARGS, HAMMER_REPO

BIN = Path(sys.executable).parent
SMALL = ["--image-size", "64", "--n-points", "256"]


def cli(*args, env=None, check=True, timeout=600):
    proc = subprocess.run([str(BIN / "cyclemanip"), *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"cyclemanip {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def dataset(cloud_dataset):
    """The suite's shared dataset (conftest.py): `generate --task bottle_shaking --episodes 4 --cycles 1-4
    --workers 2 --image-size 64 --n-points 256`, and what that command printed."""
    return cloud_dataset.root, cloud_dataset


def test_progress_output_has_no_encoder_chatter(dataset):
    # libav's per-video "Starting second pass" notice used to interleave with the progress bar
    _, proc = dataset
    lines = [line for line in proc.stderr.replace("\r", "\n").splitlines() if line.strip()]
    assert lines and all(line.startswith("bottle_shaking:") for line in lines), lines


def test_dataset_layout_labels_and_card(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, proc = dataset
    assert "evaluator agreement 100.0%" in proc.stdout
    assert not root.with_name(root.name + ".partial").exists()
    ds = LeRobotDataset(CLOUD_REPO, root=root)
    assert ds.meta.total_episodes == 4 and ds.fps == 20
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["features"]["observation.images.head"]["dtype"] == "video"
    # every row has its video frame: a frame dropped by the encoder queue would shift the rest (it once did)
    import av

    videos = sorted((root / "videos" / "observation.images.head").rglob("*.mp4"))
    decoded = 0
    for video in videos:
        with av.open(str(video)) as container:
            decoded += sum(1 for _ in container.decode(video=0))
    assert decoded == info["total_frames"], (decoded, info["total_frames"])
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    assert [e["target_cycles"] for e in record["episodes"]] == [1, 2, 3, 4]
    for ep, meta in enumerate(record["episodes"]):
        start = int(ds.meta.episodes["dataset_from_index"][ep])
        end = int(ds.meta.episodes["dataset_to_index"][ep])
        counts = np.array([int(ds.hf_dataset[i]["cycle.count"]) for i in range(start, end)])
        progress = np.array([float(ds.hf_dataset[i]["cycle.progress"]) for i in range(start, end)])
        assert counts[0] == 0 and counts[-1] == meta["target_cycles"] and np.all(np.diff(counts) >= 0)
        assert set(np.unique(np.diff(counts))) <= {0, 1}
        assert np.all(np.diff(progress) > 0) and progress[0] == 0 and progress[-1] < 1
        assert int(ds.hf_dataset[start]["cycle.target"]) == meta["target_cycles"]
        assert meta["counted_cycles"] == meta["target_cycles"] == len(meta["cycle_steps"])
    item = ds[5]
    assert tuple(item["observation.images.head"].shape) == (3, 64, 64)
    assert tuple(item["observation.point_cloud"].shape) == (256, 6)
    assert tuple(item["observation.state"].shape) == (14,) and tuple(item["action"].shape) == (14,)
    assert tuple(item["object.pose"].shape) == (7,)
    assert "once" in item["task"] or "1 time" in item["task"]
    card = (root / "README.md").read_text()
    assert "| 4 | 1 |" in card and "cyclemanip generate --task bottle_shaking --episodes 4" in card
    assert "peaks of the held bottle" in card and "task_categories" in card


def test_stats_command_and_plot(dataset, tmp_path):
    from PIL import Image

    root, _ = dataset
    out = cli("stats", "--root", root, "--plot", tmp_path / "cycles.png").stdout
    assert "bottle_shaking: 4 episodes" in out and "evaluator agreement 100.0%" in out
    assert "plot written to" in out
    with Image.open(tmp_path / "cycles.png") as im:
        assert im.size[0] > 500 and im.size[1] > 200


def test_same_command_same_dataset_with_any_worker_count(hammer_dataset, tmp_path):
    a, b = tmp_path / "a", hammer_dataset.root  # the shared one was made by 2 workers
    cli("generate", *HAMMER_ARGS, "--repo-id", HAMMER_REPO, "--root", a, "--workers", 1)
    import pyarrow.parquet as pq

    for rel in ("data/chunk-000/file-000.parquet", "meta/tasks.parquet"):
        assert pq.read_table(a / rel).equals(pq.read_table(b / rel)), rel
    ea = json.loads((a / "meta" / "cyclemanip.json").read_text())["episodes"]
    eb = json.loads((b / "meta" / "cyclemanip.json").read_text())["episodes"]
    assert ea == eb


def test_bad_arguments_are_clear_errors(tmp_path, dataset):
    p = cli("generate", "--task", "juggling", "--repo-id", "x/y", "--root", tmp_path / "x", check=False)
    assert p.returncode != 0 and "unknown task 'juggling'" in p.stderr and "bottle_shaking" in p.stderr
    # several tasks: every unknown one named, nothing generated for the known ones
    p = cli("generate", "--task", "bottle_shaking,juggling,flying", "--repo-id", "x/y", "--root", tmp_path / "x",
            check=False)
    assert p.returncode != 0 and "unknown tasks 'juggling', 'flying'" in p.stderr and not (tmp_path / "x").exists()
    p = cli("generate", "--task", "bottle_shaking", "--cycles", "0-3", "--repo-id", "x/y",
            "--root", tmp_path / "x", check=False)
    assert p.returncode != 0 and "--cycles" in p.stderr
    root, _ = dataset
    before = tree_digest(root)
    p = cli("generate", "--task", "bottle_shaking", "--episodes", 1, "--repo-id", "x/y", "--root", root,
            check=False)
    assert p.returncode != 0 and "already exists" in p.stderr and "--overwrite" in p.stderr
    assert tree_digest(root) == before
    p = cli("stats", "--root", tmp_path, check=False)
    assert p.returncode != 0 and "not a dataset made by" in p.stderr


def test_interrupted_run_never_looks_complete_and_reruns(tmp_path):
    root = tmp_path / "cut"
    args = [str(BIN / "cyclemanip"), "generate", "--task", "bottle_shaking", "--episodes", "6",
            "--root", str(root), "--repo-id", "local/cut", "--workers", "2", *SMALL]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    partial = root.with_name("cut.partial")
    deadline = time.time() + 120
    while not (partial / "dataset" / "meta" / "info.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)  # 6 episodes take far longer than this on any machine
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not root.exists() and partial.exists()
    cli(*args[1:])
    assert root.exists() and not partial.exists()
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 6


def test_push_without_token_or_network_keeps_the_dataset(dataset, tmp_path):
    root, _ = dataset
    before = tree_digest(root)
    env = {k: v for k, v in os.environ.items() if not k.startswith("HF_")}
    env["HF_HOME"] = str(tmp_path / "hf")  # no stored token
    p = cli("push", "--root", root, "--repo-id", "someone/bottle", env=env, check=False)
    assert p.returncode != 0 and "no Hugging Face token" in p.stderr and "intact" in p.stderr
    env.update(HF_TOKEN="hf_not_a_real_token", HF_HUB_OFFLINE="1")
    p = cli("push", "--root", root, "--repo-id", "someone/bottle", env=env, check=False)
    assert p.returncode != 0 and "pushing to the Hub as someone/bottle failed" in p.stderr
    assert tree_digest(root) == before


def test_stock_diffusion_trains_on_it_and_lerobot_eval_runs_on_our_env(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "train"
    train = [str(BIN / "lerobot-train"), "--policy.type=diffusion", "--policy.down_dims=[32,64]",
             "--policy.horizon=8", "--policy.n_action_steps=4", "--policy.n_obs_steps=2",
             "--policy.drop_n_last_frames=3", "--policy.pretrained_backbone_weights=null",
             "--policy.use_group_norm=true", "--policy.num_inference_steps=3",
             "--policy.noise_scheduler_type=DDIM", "--policy.spatial_softmax_num_keypoints=8",
             "--policy.crop_shape=[56,56]", "--policy.push_to_hub=false", "--policy.device=cpu",
             f"--dataset.repo_id={CLOUD_REPO}", f"--dataset.root={root}", f"--output_dir={out}",
             "--steps=4", "--batch_size=4", "--num_workers=0", "--log_freq=2", "--save_freq=4"]
    p = subprocess.run(train, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "loss:" in p.stdout + p.stderr
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists()
    assert json.loads((ckpt / "config.json").read_text())["type"] == "diffusion"

    ev = tmp_path / "eval"
    evaluate = [str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=cyclemanip",
                "--env.task=BottleShaking-v0", "--env.image_size=64", "--env.n_points=256",
                "--env.episode_length=24", "--eval.n_episodes=2", "--eval.batch_size=2",
                "--eval.use_async_envs=true", "--policy.device=cpu", f"--output_dir={ev}"]
    p = subprocess.run(evaluate, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    overall = json.loads((ev / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2 and overall["pc_success"] == 0.0  # 4 training steps cannot succeed
    assert len(list((ev / "videos").rglob("*.mp4"))) == 2
