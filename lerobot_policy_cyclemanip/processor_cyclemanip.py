"""Pre/post-processors of the `cyclemanip` policy.

Preprocessor: Rename -> AddBatchDim -> CycleManipHistory -> Device -> Normalizer. Postprocessor:
Unnormalizer -> Device(cpu). The standard steps keep their standard names, which `lerobot-eval` and
`lerobot-train --resume` override (notes/lerobot-0.6.1.md §2a). The normaliser handles images (mean/std)
and actions (min/max); STATE features pass it unchanged and the model scales them itself.

`CycleManipHistoryStep` is the policy's own data path for training (and `act_cyclemanip`'s, which takes only
the dense history, the progress label and the chunk: `n_recent=0`, `high_overhead_key=None`). A training batch from `lerobot-train`
holds the current frame of every key plus each sample's global `index`; the step replaces
    history_key        (B, D)        -> (B, L, D)   all frames back to the episode start, most recent first,
                                                    with `<history_key>_is_pad` (B, L)
    recent_key         (B, D)        -> (B, R, D)   the last R frames, oldest first
    high_overhead_key  (B, N, C), (B, C, H, W) or (B, D)
                                     -> (B, K, ...) the K frames `history_indices(t, K)` of the sample's episode;
                                        a cloud key -> (U, N, C), the batch's U distinct clouds, with
                                        `<key>_frames` (B, K) saying which, so the model encodes each once
    action             (B, A)        -> (B, H, A)   the next H = horizon actions, with `action_is_pad` (B, H)
and adds `progress_label` (B,), floor(10 (c + 1) / T). It runs in the training process after the
DataLoader, so it works with any `--num_workers`, and it is stateless (its config names the dataset), so
`--resume=true` reloads it from the checkpoint like any other step. At inference there is no `index` in
the batch and the step passes everything through: the policy keeps the episode's history itself, and
cycle/progress labels are never read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import ProcessorStep, ProcessorStepRegistry, TransitionKey
from lerobot.processor.factory import (
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import ACTION

from lerobot_cyclemanip import depth_cloud  # noqa: F401  (registers cyclemanip_depth_to_cloud, which a saved
# preprocessor of a policy trained from depth names: loading it needs the step in LeRobot's registry)
from lerobot_policy_cyclemanip.configuration_cyclemanip import CycleManipConfig
from lerobot_policy_cyclemanip.history_store import EpisodeHistoryStore, VideoHistory

PROGRESS_LABEL = "progress_label"


def pad_key(key: str) -> str:
    return f"{key}_is_pad"


def frames_key(key: str) -> str:
    """The (B, K) index into a batch's distinct clouds: which of them each sample's K history frames are."""
    return f"{key}_frames"


@ProcessorStepRegistry.register(name="cyclemanip_history")
@dataclass
class CycleManipHistoryStep(ProcessorStep):
    """Attach each training sample's cost-aware history (see the module docstring)."""

    dataset_root: str | None = None  # the dataset being trained on; None: pass everything through
    repo_id: str | None = None
    history_key: str = "observation.ee_pose"
    recent_key: str | None = "observation.state"
    high_overhead_key: str | None = "observation.point_cloud"  # None: no sparse history (act_cyclemanip)
    high_is_image: bool = False
    high_is_lowdim: bool = False  # a 1-D key (observation.environment_state): gathered from memory like the rest
    use_history: bool = True
    n_high_frames: int = 6
    high_sampling: str = "binary"
    max_history: int = 1024
    n_recent: int = 6  # 0: leave recent_key as the current frame (act_cyclemanip)
    num_points: int = 1024
    point_channels: int = 3
    progress_bins: int = 10
    progress_target: str = "episode"  # CycleManipConfig.progress_target
    horizon: int = 0  # > 0: also attach the action chunk (the config asks the loader for the current frame only)
    depth_key: str | None = None  # the clouds are made from this depth video (recorded RGB-D datasets)
    cloud_robot_margin: float = 0.01  # ... with this robot-mask margin (CycleManipConfig.cloud_robot_margin)

    def __post_init__(self):
        self._store: EpisodeHistoryStore | None = None
        self._video: VideoHistory | None = None

    @classmethod
    def from_policy_config(cls, config: CycleManipConfig, dataset_root=None, repo_id=None) -> "CycleManipHistoryStep":
        return cls(dataset_root=None if dataset_root is None else str(dataset_root), repo_id=repo_id,
                   history_key=config.history_key, recent_key=config.recent_key,
                   high_overhead_key=config.high_overhead_key, high_is_image=config.uses_image_history,
                   high_is_lowdim=config.uses_lowdim_history,
                   use_history=config.use_history, n_high_frames=config.n_high_frames,
                   high_sampling=config.high_sampling, max_history=config.max_history,
                   n_recent=config.n_recent, num_points=config.num_points,
                   point_channels=6 if config.use_pc_color else 3, progress_bins=config.progress_bins,
                   progress_target=config.progress_target, horizon=config.horizon, depth_key=config.depth_key,
                   cloud_robot_margin=config.cloud_robot_margin)

    def store(self) -> EpisodeHistoryStore:
        if self._store is None:
            from_depth = self.depth_key is not None
            self._store = EpisodeHistoryStore(
                self.dataset_root, self.history_key, self.recent_key if self.n_recent > 0 else None,
                None if self.high_is_image or from_depth else self.high_overhead_key, self.num_points,
                self.point_channels, ACTION if self.horizon > 0 else None, high_is_lowdim=self.high_is_lowdim,
                cycle_counts=self.progress_target == "cycles")
            if from_depth:  # every frame's cloud, made once from the depth video
                from lerobot_cyclemanip.depth_cloud import clouds_from_depth_video

                clouds = clouds_from_depth_video(self.dataset_root, self.repo_id or "local/dataset",
                                                 depth_cloud_step(self.dataset_root, self.depth_key, self.num_points,
                                                                  self.cloud_robot_margin))
                self._store.points = np.ascontiguousarray(clouds[:, :, : self.point_channels])
            if self.high_is_image:
                self._video = VideoHistory(self.dataset_root, self.repo_id or "local/dataset",
                                           self.high_overhead_key)
        return self._store

    def __call__(self, transition):
        comp = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        if self.dataset_root is None or comp.get("index") is None:
            return transition  # inference, or a pipeline built without a dataset
        store = self.store()
        index = torch.as_tensor(comp["index"]).reshape(-1).cpu().numpy().astype(np.int64)
        store.check(index)
        obs = dict(transition[TransitionKey.OBSERVATION])
        comp = dict(comp)
        if self.use_history:
            hist, pad = store.dense_history(index, self.max_history)
            obs[self.history_key] = torch.from_numpy(hist)
            comp[pad_key(self.history_key)] = torch.from_numpy(pad)
        if self.n_recent > 0:
            obs[self.recent_key] = torch.from_numpy(store.recent(index, self.n_recent))
        if self.high_overhead_key is not None:
            rows = store.high_rows(index, self.n_high_frames, self.high_sampling)
            if self.high_is_image:
                obs[self.high_overhead_key] = self._video.frames(rows, store)
            elif self.high_is_lowdim:
                obs[self.high_overhead_key] = torch.from_numpy(store.columns[self.high_overhead_key][rows])
            else:  # early in an episode its K frames repeat (t = 1: all frame 0); encode each cloud once
                distinct, which = np.unique(rows, return_inverse=True)
                obs[self.high_overhead_key] = torch.from_numpy(store.points[distinct])
                comp[frames_key(self.high_overhead_key)] = torch.from_numpy(which.reshape(rows.shape))
        comp[PROGRESS_LABEL] = torch.from_numpy(store.progress(index, self.progress_bins, self.progress_target))
        new = dict(transition)
        if self.horizon > 0:
            chunk, chunk_pad = store.action_chunk(index, self.horizon)
            new[TransitionKey.ACTION] = torch.from_numpy(chunk)
            comp["action_is_pad"] = torch.from_numpy(chunk_pad)
        new[TransitionKey.OBSERVATION] = obs
        new[TransitionKey.COMPLEMENTARY_DATA] = comp
        return new

    def get_config(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features  # per-frame features are unchanged; only a time axis is added in training


def depth_cloud_step(root, depth_key: str, n_points: int, robot_margin: float = 0.01):
    """The depth -> cloud step of a recorded RGB-D dataset: its camera calibration, its colour video of the same
    camera if it has one (`<camera>` for `<camera>_depth`)."""
    from lerobot_cyclemanip.depth_cloud import DepthToCloudStep, dataset_calibration

    color = depth_key[: -len("_depth")] if depth_key.endswith("_depth") else None
    return DepthToCloudStep(calibration=dataset_calibration(root).to_dict(), depth_key=depth_key, color_key=color,
                            n_points=n_points, robot_margin=robot_margin, depth_unit="mm")


def make_cyclemanip_pre_post_processors(config: CycleManipConfig, dataset_stats=None, dataset_meta=None):
    steps = make_default_policy_processor_steps(config, dataset_stats)
    root = getattr(dataset_meta, "root", None) or config.dataset_root
    repo_id = getattr(dataset_meta, "repo_id", None) or config.dataset_repo_id
    history = CycleManipHistoryStep.from_policy_config(config, dataset_root=root, repo_id=repo_id)
    # With depth_key, depth frames become clouds where the policy meets them outside training (in training the
    # history step has put the clouds in already; the depth step leaves a batch with clouds alone).
    depth = [depth_cloud_step(root, config.depth_key, config.num_points)] if config.depth_key and root else []
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, history, *depth, steps.to_device,
                     steps.normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
