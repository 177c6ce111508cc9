"""The robot side of the point cloud (issue 28): the camera calibration file, the `cyclemanip_depth_to_cloud`
processor step on the env's own rendered frames, and the twin's depth camera."""

import copy
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.processor import DataProcessorPipeline, TransitionKey

import gym_cyclemanip
from lerobot_cyclemanip.depth_cloud import CalibrationError, CameraCalibration, DepthToCloudStep

SIZE = 96


@pytest.fixture(scope="module")
def episode():
    """A bottle-shaking env with the env's own cloud, and the calibration its head camera has."""
    env = gym.make(gym_cyclemanip.gym_id("bottle_shaking"), obs_type="point_cloud", image_size=SIZE, n_points=128)
    obs, _ = env.reset(seed=5, options={"target_cycles": 2})
    base = env.unwrapped
    cam = base._cam()
    yield env, obs, CameraCalibration("head", cam.intrinsics, cam.cam_to_world(base.wc.data))
    env.close()


def transition(depth, rgb, joints):
    return {TransitionKey.OBSERVATION: {
        "observation.images.head_depth": torch.as_tensor(depth)[None, None],
        "observation.images.head": torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255,
        "observation.state": torch.as_tensor(joints, dtype=torch.float32)[None]}}


def test_the_step_makes_the_env_cloud_from_the_env_frame(episode, tmp_path):
    env, obs, calibration = episode
    base = env.unwrapped
    step = DepthToCloudStep(calibration=calibration.to_dict(), n_points=128, depth_unit="m")
    for _ in range(3):  # a few frames into the episode, the arms moving
        step.rng = copy.deepcopy(base._pc_rng)  # the sampling seed the env is about to use
        obs, *_ = env.step(obs["agent_pos"] + 0.05)
        rgb, depth = base._cam().render(base.wc.data)
        out = step(transition(depth, rgb, obs["agent_pos"]))[TransitionKey.OBSERVATION]
        # the joint readings place the rig, whose points go, exactly as the env's own kinematics do
        np.testing.assert_array_equal(out["observation.point_cloud"][0].numpy(), obs["point_cloud"])
    # the camera's uint16 millimetres (a RealSense's, the twin's) give the same cloud to within the rounding
    step_mm = DepthToCloudStep(calibration=calibration.to_dict(), n_points=128, depth_unit="mm")
    cloud_mm = step_mm.cloud(np.round(depth * 1000).astype(np.uint16), rgb, obs["agent_pos"])
    nearest = np.sqrt(((cloud_mm[:, None, :3] - obs["point_cloud"][None, :, :3]) ** 2).sum(-1)).min(1)
    assert np.median(nearest) < 0.01
    # a pipeline with the step saves and loads back with its calibration (it is a registered step)
    pipeline = DataProcessorPipeline([step], name="depth_to_cloud")
    pipeline.save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "depth_to_cloud.json").read_text())
    assert saved["steps"][0]["registry_name"] == "cyclemanip_depth_to_cloud"
    loaded = DataProcessorPipeline.from_pretrained(tmp_path, config_filename="depth_to_cloud.json")
    again = loaded.steps[0]
    again.rng = copy.deepcopy(step.rng)
    a = step.cloud(depth, rgb, obs["agent_pos"])
    step.rng = copy.deepcopy(again.rng)
    b = again.cloud(depth, rgb, obs["agent_pos"])
    np.testing.assert_array_equal(a, b)


def test_calibration_errors_say_what_to_do(episode, tmp_path):
    _, _, calibration = episode
    with pytest.raises(CalibrationError, match="does not exist; make it once per rig"):
        CameraCalibration.load(tmp_path / "missing.json")
    (tmp_path / "no_intrinsics.json").write_text(json.dumps({"camera": "head", "cam_to_base": np.eye(4).tolist()}))
    with pytest.raises(CalibrationError, match="no camera intrinsics"):
        CameraCalibration.load(tmp_path / "no_intrinsics.json")
    bad = calibration.to_dict()
    bad["cam_to_base"][0][0] = 3.0
    with pytest.raises(CalibrationError, match="not a rotation"):
        CameraCalibration.from_dict(bad)
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="is not JSON"):
        CameraCalibration.load(tmp_path / "junk.json")
    bad = calibration.to_dict()
    bad["intrinsics"]["fx"] = -1
    with pytest.raises(CalibrationError, match="fx must be a positive number"):
        CameraCalibration.from_dict(bad)
    with pytest.raises(CalibrationError, match="needs the depth camera's calibration"):
        DepthToCloudStep()
    path = calibration.save(tmp_path / "calibration" / "head.json")
    loaded = CameraCalibration.load(path)
    assert loaded.intrinsics == calibration.intrinsics
    np.testing.assert_allclose(loaded.cam_to_base, calibration.cam_to_base)
