"""The LeRobotDataset v3 schema of cyclemanip datasets, and the writer that appends recorded episodes.

Columns (per frame, 20 fps):
    observation.state        float32 (14)   joint positions [left 6, left gripper, right 6, right gripper]
    observation.ee_pose      float32 (16)   per arm: tcp xyz, quaternion wxyz, gripper travel
    observation.environment_state
                             float32 (16 K) the task's K key objects: pose, z-axis, offsets from both tcps
                                            (gym_cyclemanip/environment_state.py; simulator only)
    observation.images.head  video (H,W,3)  head-camera RGB
    observation.point_cloud  float32 (N,6)  head depth camera, world-frame xyz (m) + rgb [0,1]
    action                   float32 (14)   absolute joint targets
    cycle.count              int64 (1)      cycles the expert had completed before this frame's action
    cycle.target             int64 (1)      commanded cycles N
    cycle.progress           float32 (1)    frame index / episode length, in [0, 1)
    object.pose              float32 (7)    key object (bottle, hammer) xyz + quaternion wxyz
A state-only dataset (`generate --state-only`) has no image and no point-cloud column; a cloud-only one
(`generate --cloud-only`) has the point cloud and no image, and no `observation.environment_state`: only what
a robot with a depth camera has (its joints, its tcp poses, the cloud).
The cycle.* and object.* columns are labels, not observations: LeRobot's processors pass only
`observation.*` keys to a policy, so stock policies never see them (notes/lerobot-0.6.1.md §4).

The point cloud is stored, not rebuilt from depth: see docs/benchmarks.md for the measured sizes and
costs that decided it.
"""

from __future__ import annotations

from pathlib import Path

from gym_cyclemanip.environment_state import environment_state_dim, environment_state_names
from gym_cyclemanip.workcell import EE_NAMES, JOINT_NAMES

FPS = 20
ROBOT_TYPE = "bi_piper"
VIDEO_KEY = "observation.images.head"
LABEL_KEYS = ("cycle.count", "cycle.target", "cycle.progress", "object.pose")


OBSERVATIONS = ("all", "state", "cloud")  # what a dataset observes: everything, object state only, cloud only


def dataset_features(task, image_size: int = 224, n_points: int = 1024, observations: str = "all") -> dict:
    """The columns of a generated dataset of `task` (name, gym id or class: it sizes environment_state);
    `observations="state"` leaves out the video and the point cloud, `"cloud"` the video and the object state."""
    if observations not in OBSERVATIONS:
        raise ValueError(f"observations={observations!r}: choose one of {OBSERVATIONS}")
    feats = {
        "observation.state": {"dtype": "float32", "shape": (14,), "names": list(JOINT_NAMES)},
        "observation.ee_pose": {"dtype": "float32", "shape": (16,), "names": list(EE_NAMES)},
    }
    if observations != "cloud":
        feats["observation.environment_state"] = {"dtype": "float32", "shape": (environment_state_dim(task),),
                                                  "names": environment_state_names(task)}
    if observations == "all":
        feats[VIDEO_KEY] = {"dtype": "video", "shape": (image_size, image_size, 3),
                            "names": ["height", "width", "channels"]}
    if observations != "state":
        feats["observation.point_cloud"] = {"dtype": "float32", "shape": (n_points, 6), "names": ["points", "xyzrgb"]}
    return feats | {
        "action": {"dtype": "float32", "shape": (14,), "names": list(JOINT_NAMES)},
        "cycle.count": {"dtype": "int64", "shape": (1,), "names": ["cycles_done"]},
        "cycle.target": {"dtype": "int64", "shape": (1,), "names": ["target_cycles"]},
        "cycle.progress": {"dtype": "float32", "shape": (1,), "names": ["progress"]},
        "object.pose": {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qw", "qx", "qy", "qz"]},
    }


class EpisodeWriter:
    """Write recorded episodes (RecordedEpisode) into one LeRobotDataset at `root`, finalized on exit."""

    def __init__(self, root: Path, repo_id: str, task, image_size: int, n_points: int, observations: str = "all"):
        self.root, self.repo_id = Path(root), repo_id
        self.features = dataset_features(task, image_size, n_points, observations)
        self.vision = VIDEO_KEY in self.features
        self._ds = None

    def __enter__(self) -> "EpisodeWriter":
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        # Streaming encoding feeds frames to the AV1 encoder as they come instead of writing PNGs first.
        # Its queue is unbounded (0): LeRobot drops a frame when a bounded queue stays full for 0.1 s, which
        # a loaded machine hits (CI did, under 2 workers on 2 cores), and a dropped frame desynchronizes the
        # video from its rows. Our producer replays an episode already in memory, not a live camera, so
        # waiting costs at most one more copy of one episode's images.
        self._ds = LeRobotDataset.create(repo_id=self.repo_id, fps=FPS, features=self.features, root=self.root,
                                         robot_type=ROBOT_TYPE, use_videos=self.vision,
                                         streaming_encoding=self.vision, encoder_queue_maxsize=0)
        return self

    def add(self, episode) -> None:
        for t in range(episode.length):
            # a recorded frame may hold more than this dataset keeps (the object state of a cloud-only one)
            frame = {key: values[t] for key, values in episode.frames.items() if key in self.features}
            frame["task"] = episode.instruction
            self._ds.add_frame(frame)
        self._ds.save_episode()

    def __exit__(self, *exc) -> None:
        self._ds.finalize()
