"""From a robot's depth camera to the cloud policy's input: the camera calibration file and the processor step.

    calibration = CameraCalibration.load("calibration/head.json")    # made once per rig (docs/robots.md)
    step = DepthToCloudStep(calibration=calibration.to_dict(), n_points=128)
    transition = step(transition)   # observation.images.head_depth (+ head, state) -> observation.point_cloud

The step makes the same cloud as the env (gym_cyclemanip.point_cloud.depth_to_cloud: the crop above the table,
the rig's own points removed, voxels, farthest-point sampling), from a depth frame, the camera's intrinsics,
its pose in the robot base frame, and the joint readings, which place the rig's own geometry (the Piper model
of gym_cyclemanip, the same kinematics as the real arm) so that its points can be removed. It is a LeRobot
processor step, registered as `cyclemanip_depth_to_cloud`, so it saves with a pipeline (its calibration and
settings go into the pipeline's json).

Depth units: LeRobot datasets return depth frames in millimetres (their default `depth_output_unit`), a
RealSense (and the simulated twin) reports uint16 millimetres; `depth_unit` says which the batch holds.

The calibration file (JSON):

    {"camera": "head", "intrinsics": {"fx": .., "fy": .., "cx": .., "cy": .., "width": .., "height": ..},
     "cam_to_base": [[r11, r12, r13, tx], [..], [..], [0, 0, 0, 1]]}

`cam_to_base` maps points of the camera frame in OpenCV's convention (x right, y down, z forward, metres) to
the robot base frame in which the crop box is given; for the bimanual rigs that is the workcell frame of
gym_cyclemanip (its table top at z = 0.75, the arms' bases at x = -+0.3, y = -0.3).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import ProcessorStep, ProcessorStepRegistry, TransitionKey

from gym_cyclemanip.point_cloud import WORKCELL_CROP, CloudSpec, Intrinsics, RobotMask, depth_to_cloud

DEPTH_UNITS = {"mm": 1e-3, "m": 1.0}


class CalibrationError(ValueError):
    """A camera calibration that cannot be used; the message says what is wrong and how to make one."""


@dataclass(frozen=True)
class CameraCalibration:
    camera: str
    intrinsics: Intrinsics
    cam_to_base: np.ndarray = field(repr=False)

    def __post_init__(self):
        pose = np.asarray(self.cam_to_base, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise CalibrationError(f"camera {self.camera!r}: cam_to_base must be a finite 4x4 transform, got shape "
                                   f"{pose.shape}")
        rot = pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or not np.allclose(pose[3], [0, 0, 0, 1]):
            raise CalibrationError(f"camera {self.camera!r}: cam_to_base's rotation is not a rotation (or its last "
                                   "row is not [0, 0, 0, 1]); it must be a rigid camera -> base transform")
        object.__setattr__(self, "cam_to_base", pose)

    def to_dict(self) -> dict:
        return {"camera": self.camera, "intrinsics": self.intrinsics.to_dict(),
                "cam_to_base": np.asarray(self.cam_to_base).tolist()}

    @classmethod
    def from_dict(cls, d: dict, source: str = "the calibration") -> "CameraCalibration":
        if "intrinsics" not in d:
            raise CalibrationError(f"{source} has no camera intrinsics (fx, fy, cx, cy, width, height): a depth "
                                   "camera cannot be turned into a point cloud without them; docs/robots.md says "
                                   "how to read them from the camera or calibrate them")
        if "cam_to_base" not in d:
            raise CalibrationError(f"{source} has no cam_to_base (the camera's pose in the robot base frame, "
                                   "4x4); docs/robots.md says how to calibrate it (a checkerboard and OpenCV's "
                                   "hand-eye calibration)")
        try:
            intrinsics = Intrinsics.from_dict(d["intrinsics"])
        except ValueError as err:
            raise CalibrationError(f"{source}: {err}") from None
        return cls(str(d.get("camera", "head")), intrinsics, np.asarray(d["cam_to_base"], dtype=np.float64))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "CameraCalibration":
        path = Path(path)
        if not path.exists():
            raise CalibrationError(f"camera calibration file {path} does not exist; make it once per rig "
                                   "(docs/robots.md, 'Depth cameras and calibration') and pass its path")
        try:
            d = json.loads(path.read_text())
        except ValueError as err:
            raise CalibrationError(f"camera calibration file {path} is not JSON: {err}") from None
        return cls.from_dict(d, source=str(path))


class RigMask:
    """The bimanual Piper rig's own points, from its 14 joint readings (forward kinematics of the model)."""

    def __init__(self, margin: float = 0.01):
        import mujoco

        from gym_cyclemanip.scene import build_scene, robot_geoms
        from gym_cyclemanip.workcell import Workcell

        self._mj = mujoco
        self.workcell = Workcell(build_scene())
        self.mask = RobotMask(self.workcell.model, robot_geoms(self.workcell.model), margin=margin)

    def __call__(self, joints14: np.ndarray):
        q = np.asarray(joints14, dtype=float).reshape(-1)
        if q.shape != (14,):
            raise ValueError(f"removing the rig's points needs its 14 joint readings (bimanual Piper: L6, Lgrip, "
                             f"R6, Rgrip), got {q.shape[0]}; pass remove_robot=False for another robot")
        self.workcell.set_joint_vector(q)
        self._mj.mj_kinematics(self.workcell.model, self.workcell.data)
        data = self.workcell.data
        return lambda points: self.mask(points, data)


def _frames(x, channels_last: int) -> np.ndarray:
    """A (B, C, H, W) / (B, H, W, C) / (H, W[, C]) tensor or array as (B, H, W, C) numpy."""
    a = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    if a.ndim == 2:
        a = a[None, ..., None]
    elif a.ndim == 3:
        a = a[None] if a.shape[-1] == channels_last else a[..., None]
    if a.shape[-1] != channels_last and a.shape[1] == channels_last:
        a = np.moveaxis(a, 1, -1)
    return a


@ProcessorStepRegistry.register(name="cyclemanip_depth_to_cloud")
@dataclass
class DepthToCloudStep(ProcessorStep):
    """Make `cloud_key` from `depth_key` (see the module docstring); batches without the depth key pass."""

    calibration: dict | None = None  # CameraCalibration.to_dict()
    depth_key: str = "observation.images.head_depth"
    color_key: str | None = "observation.images.head"  # rgb of the same camera, if the batch has it
    state_key: str = "observation.state"  # the joint readings, for remove_robot
    cloud_key: str = "observation.point_cloud"
    n_points: int = 128
    voxel: float | None = 0.005
    sampling: str = "fps"
    crop: list | None = None  # ((xmin, xmax), (ymin, ymax), (zmin, zmax)) in the base frame; None: the workcell's
    remove_robot: bool = True
    robot_margin: float = 0.01  # m: points this near the rig's model are its own (the env's cloud_robot_margin)
    depth_unit: str = "mm"
    seed: int = 0

    def __post_init__(self):
        if self.calibration is None:
            raise CalibrationError("DepthToCloudStep needs the depth camera's calibration (intrinsics and pose): "
                                   "CameraCalibration.load(path).to_dict()")
        if self.depth_unit not in DEPTH_UNITS:
            raise ValueError(f"depth_unit {self.depth_unit!r}: choose one of {sorted(DEPTH_UNITS)}")
        self._calibration = CameraCalibration.from_dict(self.calibration)
        crop = tuple(tuple(map(float, c)) for c in self.crop) if self.crop is not None else WORKCELL_CROP
        self._spec = CloudSpec(n_points=self.n_points, crop=crop, voxel=self.voxel, sampling=self.sampling)
        self._rig = RigMask(self.robot_margin) if self.remove_robot else None
        self.rng = np.random.default_rng(self.seed)

    def cloud(self, depth: np.ndarray, rgb: np.ndarray | None, joints: np.ndarray | None) -> np.ndarray:
        """One (n_points, 6) cloud from one (H, W[, 1]) depth frame in `depth_unit`, its (H, W, 3) uint8 colour
        (None: zeros) and the 14 joint readings (needed when remove_robot)."""
        metres = np.asarray(depth, dtype=np.float32).reshape(depth.shape[0], depth.shape[1]) * DEPTH_UNITS[self.depth_unit]
        if rgb is None:
            rgb = np.zeros((*metres.shape, 3), np.uint8)
        if self._rig is not None and joints is None:
            raise ValueError(f"removing the rig's points needs the joint readings ({self.state_key!r}), which the "
                             "observation lacks")
        exclude = self._rig(joints) if self._rig is not None else None
        c = self._calibration
        return depth_to_cloud(metres, c.intrinsics, c.cam_to_base, self._spec, self.rng, rgb=rgb, exclude=exclude,
                              empty="zeros")

    def __call__(self, transition):
        obs = transition.get(TransitionKey.OBSERVATION) or {}
        if self.depth_key not in obs or self.cloud_key in obs:  # nothing to make, or made already
            return transition
        depth = _frames(obs[self.depth_key], 1)
        rgb = None
        if self.color_key and self.color_key in obs:
            colour = _frames(obs[self.color_key], 3)
            rgb = colour if colour.dtype == np.uint8 else np.clip(np.round(colour * 255), 0, 255).astype(np.uint8)
        joints = obs.get(self.state_key)
        joints = None if joints is None else np.atleast_2d(
            joints.detach().cpu().numpy() if isinstance(joints, torch.Tensor) else np.asarray(joints))
        clouds = [self.cloud(depth[b], None if rgb is None else rgb[b], None if joints is None else joints[b])
                  for b in range(len(depth))]
        obs = dict(obs)
        obs[self.cloud_key] = torch.from_numpy(np.stack(clouds))
        new = dict(transition)
        new[TransitionKey.OBSERVATION] = obs
        return new

    def get_config(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = features.get(PipelineFeatureType.OBSERVATION)
        if obs is not None and self.depth_key in obs:
            obs[self.cloud_key] = PolicyFeature(type=FeatureType.STATE, shape=(self.n_points, 6))
        return features


CALIBRATION_FILE = "meta/cyclemanip_camera.json"  # a recorded dataset's depth-camera calibration


def dataset_calibration(root: str | Path) -> CameraCalibration:
    """The calibration `cyclemanip annotate --calibration` stored with a recorded RGB-D dataset."""
    path = Path(root) / CALIBRATION_FILE
    if not path.exists():
        raise CalibrationError(f"the dataset at {root} has depth but no camera calibration ({CALIBRATION_FILE}): "
                               "a cloud cannot be made from depth without the camera's intrinsics and pose. Add "
                               "it with `cyclemanip annotate --root DATASET --calibration CALIBRATION.json` (the "
                               "rig's file; the twin writes its own with --robot.depth_calibration=PATH)")
    return CameraCalibration.load(path)


def clouds_from_depth_video(root: str | Path, repo_id: str, step: DepthToCloudStep) -> np.ndarray:
    """(frames, n_points, 6) clouds of every frame of a recorded RGB-D dataset, in global frame order: its depth
    video (and colour video, if `step.color_key` names one) decoded once, episode by episode, with LeRobot's
    decoder and depth dequantisation, and the joint readings of each frame (for the rig's points)."""
    from lerobot.configs.video import encoder_config_from_video_info
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.depth_utils import dequantize_depth
    from lerobot.datasets.video_utils import decode_video_frames

    from lerobot_policy_cyclemanip.history_store import _sorted_columns

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    if step.depth_key not in meta.video_keys:
        raise KeyError(f"{step.depth_key!r} is not a video of the dataset at {root} (videos: {meta.video_keys})")
    depth_info = encoder_config_from_video_info(meta.features[step.depth_key].get("info"))
    state, _ = _sorted_columns(root, [step.state_key])
    joints = state[step.state_key]
    out = np.zeros((len(joints), step.n_points, 6), np.float32)
    mm = step if step.depth_unit == "mm" else DepthToCloudStep(**{**step.get_config(), "depth_unit": "mm"})
    for ep in range(meta.total_episodes):
        info = meta.episodes[ep]
        start, stop = int(info["dataset_from_index"]), int(info["dataset_to_index"])

        def decode(key, depth: bool):
            ts = [float(info[f"videos/{key}/from_timestamp"]) + i / meta.fps for i in range(stop - start)]
            frames = decode_video_frames(Path(root) / meta.get_video_file_path(ep, key), ts, 1e-4, "pyav",
                                         is_depth=depth)
            return frames

        depth = dequantize_depth(decode(step.depth_key, True), depth_min=depth_info.depth_min,
                                 depth_max=depth_info.depth_max, shift=depth_info.shift, use_log=depth_info.use_log,
                                 output_unit="mm")
        depth = _frames(depth, 1)
        rgb = None
        if step.color_key and step.color_key in meta.video_keys:
            colour = _frames(decode(step.color_key, False), 3)
            rgb = np.clip(np.round(colour * 255), 0, 255).astype(np.uint8)
        mm.rng = np.random.default_rng([step.seed, ep])  # each episode's sampling its own, in any order
        for i in range(stop - start):
            out[start + i] = mm.cloud(depth[i], None if rgb is None else rgb[i], joints[start + i])
    return out
