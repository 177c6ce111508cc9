"""The LeRobotDataset v3 schema of cyclemanip datasets, and the writer that appends recorded episodes.

Columns (per frame, 20 fps):
    observation.state        float32 (14)   joint positions [left 6, left gripper, right 6, right gripper]
    observation.ee_pose      float32 (16)   per arm: tcp xyz, quaternion wxyz, gripper travel
    observation.images.head  video (H,W,3)  head-camera RGB
    observation.point_cloud  float32 (N,6)  head depth camera, world-frame xyz (m) + rgb [0,1]
    action                   float32 (14)   absolute joint targets
    cycle.count              int64 (1)      cycles the expert had completed before this frame's action
    cycle.target             int64 (1)      commanded cycles N
    cycle.progress           float32 (1)    frame index / episode length, in [0, 1)
    object.pose              float32 (7)    key object (bottle, hammer) xyz + quaternion wxyz
The cycle.* and object.* columns are labels, not observations: LeRobot's processors pass only
`observation.*` keys to a policy, so stock policies never see them (notes/lerobot-0.6.1.md §4).

The point cloud is stored, not rebuilt from depth: see docs/benchmarks.md for the measured sizes and
costs that decided it.
"""

from __future__ import annotations

from pathlib import Path

from gym_cyclemanip.workcell import EE_NAMES, JOINT_NAMES

FPS = 20
ROBOT_TYPE = "bi_piper"
VIDEO_KEY = "observation.images.head"
LABEL_KEYS = ("cycle.count", "cycle.target", "cycle.progress", "object.pose")


def dataset_features(image_size: int, n_points: int) -> dict:
    return {
        "observation.state": {"dtype": "float32", "shape": (14,), "names": list(JOINT_NAMES)},
        "observation.ee_pose": {"dtype": "float32", "shape": (16,), "names": list(EE_NAMES)},
        VIDEO_KEY: {"dtype": "video", "shape": (image_size, image_size, 3),
                    "names": ["height", "width", "channels"]},
        "observation.point_cloud": {"dtype": "float32", "shape": (n_points, 6),
                                    "names": ["points", "xyzrgb"]},
        "action": {"dtype": "float32", "shape": (14,), "names": list(JOINT_NAMES)},
        "cycle.count": {"dtype": "int64", "shape": (1,), "names": ["cycles_done"]},
        "cycle.target": {"dtype": "int64", "shape": (1,), "names": ["target_cycles"]},
        "cycle.progress": {"dtype": "float32", "shape": (1,), "names": ["progress"]},
        "object.pose": {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qw", "qx", "qy", "qz"]},
    }


class EpisodeWriter:
    """Write recorded episodes (RecordedEpisode) into one LeRobotDataset at `root`, finalized on exit."""

    def __init__(self, root: Path, repo_id: str, image_size: int, n_points: int):
        self.root, self.repo_id = Path(root), repo_id
        self.features = dataset_features(image_size, n_points)
        self._ds = None

    def __enter__(self) -> "EpisodeWriter":
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        # Streaming encoding feeds frames to the AV1 encoder as they come instead of writing PNGs first.
        self._ds = LeRobotDataset.create(repo_id=self.repo_id, fps=FPS, features=self.features, root=self.root,
                                         robot_type=ROBOT_TYPE, use_videos=True, streaming_encoding=True)
        return self

    def add(self, episode) -> None:
        for t in range(episode.length):
            frame = {key: values[t] for key, values in episode.frames.items()}
            frame["task"] = episode.instruction
            self._ds.add_frame(frame)
        self._ds.save_episode()

    def __exit__(self, *exc) -> None:
        self._ds.finalize()
