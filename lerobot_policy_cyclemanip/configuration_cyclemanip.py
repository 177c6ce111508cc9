"""Configuration of the `cyclemanip` policy (CycleManip, paper §3): a diffusion policy whose condition
comes from cost-aware history (all past low-dim pose differences + K sparsely sampled past point clouds
or images) and which learns an auxiliary 10-way progress classification.

It extends LeRobot's `DiffusionConfig`, so every UNet, noise-scheduler and optimizer field of LeRobot's
diffusion policy (`down_dims`, `kernel_size`, `noise_scheduler_type`, `optimizer_lr`, ...) exists here
with the same meaning, and the UNet itself is LeRobot's. Defaults are the paper's (the authors'
`cycleplus` config, notes/reference-implementation.md §4); `--policy.preset=cpu` selects the small
sizes documented in `CPU_PRESET` for training on a laptop-class CPU.

    lerobot-train --policy.type=cyclemanip --dataset.repo_id=ORG/NAME --dataset.root=DIR ...
    lerobot-train --policy.type=cyclemanip --policy.preset=cpu ...           # small sizes
    lerobot-train --policy.type=cyclemanip --policy.use_progress_head=false  # "w/o Task" ablation
    lerobot-train --policy.type=cyclemanip --policy.use_history=false        # DP3-like baseline
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

from lerobot_cyclemanip.history_sampling import STRATEGIES

LANGUAGE_ENCODERS = ("minilm", "clip", "none")
LANGUAGE_TEXTS = ("count", "full")

# The small preset: every entry replaces a field that is still at its paper default (a field given on the
# command line with another value wins). About 2 M parameters; a training step at batch 32 takes well under
# a second on 2 CPU cores (docs/policy.md has the measured numbers).
CPU_PRESET = {
    "down_dims": (64, 128, 256),
    "diffusion_step_embed_dim": 32,
    "num_points": 256,
    "point_feature_dim": 64,
    "history_feature_dim": 64,
    "recent_feature_dim": 32,
    "fusion_dim": 128,
    "language_dim": 32,
}


@PreTrainedConfig.register_subclass("cyclemanip")
@dataclass
class CycleManipConfig(DiffusionConfig):
    # ---- which dataset keys play which role ----------------------------------------------------------
    high_overhead_key: str = "observation.point_cloud"  # sparse history: a (N, 3+) cloud, or an image key
    history_key: str = "observation.ee_pose"  # dense history: ALL past differences of this low-dim key
    recent_key: str = "observation.state"  # local feature: an MLP on its last `n_recent` frames

    # ---- cost-aware history sampling (paper §3, "Effective Historical Perception") -----------------
    use_history: bool = True  # False: current frames only, no low-dim history, no progress head (DP3-like)
    n_high_frames: int = 6  # K_high: high-overhead frames per decision
    high_sampling: str = "binary"  # binary (the paper's) | uniform | recent (ablations)
    max_history: int = 1024  # low-dim frames kept (the most recent); tokens = ceil(max_history / patch)
    n_recent: int = 6  # frames seen by the local MLP (the authors' `short_state`)

    # ---- encoders --------------------------------------------------------------------------------------
    num_points: int = 1024  # points per cloud used (the first N: stored clouds are in random order)
    use_pc_color: bool = False  # xyz only, as the authors' final configs
    point_feature_dim: int = 128  # DP3 encoder output per frame
    history_patch: int = 5  # frames per Transformer token (Conv1d kernel = stride)
    history_d_model: int = 64
    history_layers: int = 2
    history_heads: int = 4
    history_ff: int = 256
    history_dropout: float = 0.1
    history_feature_dim: int = 128  # the global feature read at the CLS token
    recent_feature_dim: int = 64  # the local feature (max + mean pooled MLP)
    fusion_dim: int = 512  # f_lh, output of the fusion MLP
    language_encoder: str = "minilm"  # minilm (frozen, ships in a PyPI wheel) | clip (transformers) | none
    language_model: str = "openai/clip-vit-base-patch32"  # the CLIP checkpoint, for language_encoder=clip
    language_text: str = "count"  # count: only the number ("3"), as the authors' final configs; full: text
    language_dim: int = 64  # trainable projection of the frozen text embedding

    # ---- the auxiliary progress head (paper §3, "Effective Historical Understanding") --------------
    use_progress_head: bool = True  # False: the "w/o Task" ablation
    progress_bins: int = 10  # classes of floor(10 (c + 1) / T)
    diffusion_loss_weight: float = 1.0
    progress_loss_weight: float = 0.1

    # The training dataset, recorded by the policy when LeRobot builds it with the dataset's metadata:
    # lerobot-train gives the metadata to the policy but not to the processor factory, which reads it here.
    dataset_root: str | None = None
    dataset_repo_id: str | None = None

    preset: str | None = None  # "cpu": the small sizes of CPU_PRESET
    preset_applied: str | None = None  # set when a preset was applied, so a saved config is not re-applied

    # ---- LeRobot diffusion fields whose defaults differ here (the paper's values) -------------------
    n_obs_steps: int = 1  # history comes from the sampling above, not from stacked delta frames
    horizon: int = 8  # predicted actions, from the current frame on
    n_action_steps: int = 6  # executed per prediction
    drop_n_last_frames: int = 0  # the last frames teach stopping: keep them (actions pad with the last one)
    diffusion_step_embed_dim: int = 64
    noise_scheduler_type: str = "DDIM"
    num_inference_steps: int | None = 10
    prediction_type: str = "sample"
    pretrained_backbone_weights: str | None = None  # image option: nothing is downloaded at run time
    use_group_norm: bool = True
    # STATE passes LeRobot's normaliser unchanged: the model scales its low-dim inputs itself (recent state
    # by its min/max, the dense history by its difference std, clouds by their per-channel range), because
    # lerobot-train's resume/finetune path re-targets the normaliser at every input feature, and per-point
    # min/max of an (N, 6) cloud or min/max of raw poses are not what these encoders want.
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=lambda: {
        "VISUAL": NormalizationMode.MEAN_STD,
        "STATE": NormalizationMode.IDENTITY,
        "ACTION": NormalizationMode.MIN_MAX,
    })

    def __post_init__(self):
        if self.preset is not None and self.preset_applied != self.preset:
            self._apply_preset()
            self.preset_applied = self.preset
        if not self.use_history:
            # The baseline sees the current frame only.
            self.n_high_frames, self.high_sampling, self.n_recent = 1, "recent", 1
            self.use_progress_head = False
        super().__post_init__()
        if self.high_sampling not in STRATEGIES:
            raise ValueError(f"high_sampling={self.high_sampling!r}: choose one of {STRATEGIES}")
        if self.language_encoder not in LANGUAGE_ENCODERS:
            raise ValueError(f"language_encoder={self.language_encoder!r}: choose one of {LANGUAGE_ENCODERS}")
        if self.language_text not in LANGUAGE_TEXTS:
            raise ValueError(f"language_text={self.language_text!r}: choose one of {LANGUAGE_TEXTS}")
        for name in ("n_high_frames", "max_history", "n_recent", "num_points", "history_patch", "progress_bins"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.n_action_steps > self.horizon:
            raise ValueError(f"n_action_steps ({self.n_action_steps}) cannot exceed horizon ({self.horizon})")

    def _apply_preset(self) -> None:
        if self.preset != "cpu":
            raise ValueError(f"unknown preset {self.preset!r}; the only preset is 'cpu' (or leave it unset)")
        defaults = {f.name: f.default for f in fields(CycleManipConfig)}
        for name, value in CPU_PRESET.items():
            if getattr(self, name) == defaults[name]:
                setattr(self, name, value)

    # ---- LeRobot's contract ----------------------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> None:
        # The stock loader gives the current frame; the policy's preprocessor adds the per-sample history
        # (processor_cyclemanip.CycleManipHistoryStep), which delta indices cannot express.
        return None

    @property
    def action_delta_indices(self) -> None:
        # The action chunk (frames t..t+horizon-1) is attached by the same preprocessor step, from memory:
        # LeRobot's delta query costs ~17 ms per sample on a 2-core CPU (history_store.py).
        return None

    @property
    def uses_image_history(self) -> bool:
        return self.high_overhead_key in self.image_features

    def validate_features(self) -> None:
        if self.normalization_mapping.get("STATE", NormalizationMode.IDENTITY) is not NormalizationMode.IDENTITY:
            raise ValueError("normalization_mapping['STATE'] must be IDENTITY for the cyclemanip policy: it scales "
                             "its low-dim inputs itself (see the comment on normalization_mapping)")
        needed = {"recent_key": self.recent_key, "high_overhead_key": self.high_overhead_key}
        if self.use_history:
            needed["history_key"] = self.history_key
        for role, key in needed.items():
            if key not in self.input_features:
                have = sorted(self.input_features)
                raise ValueError(f"the cyclemanip policy needs {key!r} ({role}) among the dataset's input "
                                 f"features, which are {have}; set --policy.{role}=... to one of them")
        high = self.input_features[self.high_overhead_key]
        if high.type is FeatureType.VISUAL:
            if len(self.image_features) > 1:
                # LeRobot's RGB encoder sizes itself from the first image feature.
                shapes = {k: f.shape for k, f in self.image_features.items()}
                if len(set(shapes.values())) > 1:
                    raise ValueError(f"all image features must have the same shape, got {shapes}")
        elif len(high.shape) != 2 or high.shape[1] < 3:
            raise ValueError(f"{self.high_overhead_key!r} has shape {high.shape}: a point cloud must be (N, 3+) "
                             "and anything else must be an image feature")
        if self.action_feature is None:
            raise ValueError("the dataset has no 'action' feature")
