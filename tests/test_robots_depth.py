"""The robot side of the cloud policy end to end (issue 28), as a user with a real RGB-D rig would run it, on the
twin: `lerobot-record` of `bi_piper_sim` with its depth camera (`--robot.depth=true`) and `gello_sim`, which
stores `head_depth` in LeRobot's depth format and writes the camera's calibration file -> `cyclemanip annotate
--calibration` -> a tiny `lerobot-train` of the `cpu_cloud` preset on the recording's depth (no conversion step:
`--policy.depth_key`) -> `cyclemanip deploy` on the twin, whose depth frames become the policy's clouds. And the
refusals: a state checkpoint on a robot, a cloud policy on a robot without depth, a missing calibration."""

import json
import sys
from pathlib import Path

import pytest
from test_robots_sim import TASK, record, run

BIN = Path(sys.executable).parent
TINY_CLOUD = ["--policy.type=cyclemanip", "--policy.preset=cpu_cloud", "--policy.depth_key=observation.images.head_depth",
              "--policy.num_points=32", "--policy.fusion_dim=32", "--policy.regression_hidden=32",
              "--policy.history_d_model=16", "--policy.history_ff=32", "--policy.scheduler_warmup_steps=1",
              "--policy.push_to_hub=false", "--policy.device=cpu"]
TWIN = ["--robot.type=bi_piper_sim", "--robot.id=deploy", "--robot.task=bottle_shaking", "--robot.target_cycles=1",
        "--robot.image_size=48"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One RGB-D episode of the twin, annotated with the calibration file the twin wrote."""
    folder = tmp_path_factory.mktemp("rgbd")
    root, calibration = folder / "twin", folder / "head_calibration.json"
    record(root, "--robot.depth=true", f"--robot.depth_calibration={calibration}", episodes=1)
    run([BIN / "cyclemanip", "annotate", "--dataset", root, "--task", "bottle_shaking", "--calibration", calibration])
    return root, calibration


def test_the_twin_records_depth_in_lerobots_depth_format(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, calibration = recorded
    ds = LeRobotDataset("local/twin", root=root)
    assert ds.meta.depth_keys == ["observation.images.head_depth"]
    assert tuple(ds.meta.features["observation.images.head_depth"]["shape"]) == (48, 48, 1)
    depth = ds[20]["observation.images.head_depth"]
    assert tuple(depth.shape) == (1, 48, 48) and 500 < float(depth.median()) < 2500  # millimetres, a table ~1 m away
    saved = json.loads((root / "meta" / "cyclemanip_camera.json").read_text())
    assert saved == json.loads(calibration.read_text()) and saved["intrinsics"]["width"] == 48
    assert "observation.ee_pose" in ds.meta.features and "cycle.count" in ds.meta.features


@pytest.fixture(scope="module")
def trained(recorded, tmp_path_factory):
    """A tiny cpu_cloud policy trained on the recording's depth video (no cloud column in the dataset)."""
    root, _ = recorded
    out = tmp_path_factory.mktemp("rgbd_train") / "run"
    run([BIN / "lerobot-train", *TINY_CLOUD, "--dataset.repo_id=local/twin", f"--dataset.root={root}",
         f"--output_dir={out}", "--steps=2", "--batch_size=8", "--num_workers=0", "--log_freq=1", "--save_freq=2"])
    return out / "checkpoints" / "last" / "pretrained_model"


def test_train_from_the_recorded_depth_and_deploy_on_the_twin(trained, tmp_path):
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["input_features"]["observation.point_cloud"]["shape"] == [32, 6] and cfg["camera_size"] == 48
    steps = [s["registry_name"] for s in json.loads((trained / "policy_preprocessor.json").read_text())["steps"]
             if "registry_name" in s]
    assert steps.index("cyclemanip_history") < steps.index("cyclemanip_depth_to_cloud")
    p = run([BIN / "cyclemanip", "deploy", f"--policy.path={trained}", *TWIN, "--robot.depth=true", f"--task={TASK}",
             "--steps=6", "--duration_s=300", "--fps=20"], cwd=tmp_path)
    result = json.loads(p.stdout[p.stdout.index("{"):])
    assert result["steps"] == 6 and result["cycle_reports"][0]["steps"] == 6
    # the same policy on the twin without its depth camera: refused before the robot moves
    no_depth = run([BIN / "cyclemanip", "deploy", f"--policy.path={trained}", *TWIN, f"--task={TASK}", "--steps=6"],
                   cwd=tmp_path, check=False)
    assert no_depth.returncode != 0 and "reads 'observation.point_cloud'" in no_depth.stderr
    assert "--robot.depth=true" in no_depth.stderr and "Nothing was moved" in no_depth.stderr
    assert "Traceback" not in no_depth.stderr and "BiPiperSim connected" not in no_depth.stderr


def test_a_real_rig_without_its_calibration_is_refused_before_it_connects(trained, tmp_path):
    """bi_piper_follower with LeRobot's RealSense camera (built, never connected: no camera or CAN bus here)."""
    camera = ('--robot.cameras={head: {type: intelrealsense, serial_number_or_name: "0123456789", width: 48, '
              'height: 48, fps: 30, use_depth: true}}')
    base = [BIN / "cyclemanip", "deploy", f"--policy.path={trained}", "--robot.type=bi_piper_follower",
            "--robot.id=rig", camera, f"--task={TASK}", "--steps=3"]
    none = run(base, cwd=tmp_path, check=False)
    assert none.returncode != 0 and "has no calibration: pass --robot.depth_calibration" in none.stderr
    # a file that is not there (its other faults, no intrinsics or pose, are tests/test_depth_cloud.py's)
    missing = run([*base, f"--robot.depth_calibration={tmp_path / 'head.json'}"], cwd=tmp_path, check=False)
    assert missing.returncode != 0 and "head.json does not exist; make it once per rig" in missing.stderr
    for p in (none, missing):
        assert "Traceback" not in p.stderr and "connected" not in p.stderr


def test_a_state_checkpoint_on_a_robot_is_refused_before_it_moves(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "checkpoints" / "cpu" / "bottle_shaking"
    p = run([BIN / "cyclemanip", "deploy", f"--policy.path={shipped}", *TWIN, "--robot.depth=true",
             f"--task={TASK}", "--steps=3"], cwd=tmp_path, check=False)
    assert p.returncode != 0 and "reads 'observation.environment_state'" in p.stderr
    assert "no robot reports" in p.stderr and "cpu_cloud" in p.stderr and "Nothing was moved" in p.stderr
    assert "Traceback" not in p.stderr and "KeyError" not in p.stderr
