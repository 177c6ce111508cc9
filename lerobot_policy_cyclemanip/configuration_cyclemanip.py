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
    lerobot-train --policy.type=cyclemanip --policy.preset=cpu_state ...     # CPU scale: object state in,
                                                                             # regression head (docs/policy.md)
    lerobot-train --policy.type=cyclemanip --policy.preset=cpu_cloud ...     # CPU scale from what a robot has:
                                                                             # point clouds, no object state
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

from lerobot_cyclemanip.history_sampling import STRATEGIES
from lerobot_policy_cyclemanip.lr_schedule import CosineHorizonSchedulerConfig

LANGUAGE_ENCODERS = ("minilm", "clip", "none")
HEADS = ("diffusion", "regression")
# Relative actions are z-scored per (chunk offset, joint), so a DDIM sample clipped at +-1 (LeRobot's default
# for min/max-normalised actions) would cut off real motions; the diffusion head clips them here instead.
RELATIVE_CLIP = 4.0
LANGUAGE_TEXTS = ("count", "full")
PROGRESS_TARGETS = ("episode", "cycles")

# The small preset: every entry replaces a field that is still at its paper default and was not named on the
# command line (`--policy.X=...` wins, even when it gives the paper default back: `_cli_fields`). About 2 M
# parameters; a training step at batch 32 takes well under a second on 2 CPU cores (docs/policy.md).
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

# The CPU-scale preset of issue 11 / notes/learning-in-sim.md: the simulator's object state
# (`observation.environment_state`, K past frames) instead of point clouds, a deterministic chunk head, actions
# relative to the current joints, overlapping chunks smoothed, EMA weights. The study on this CPU found each of
# these necessary for a policy that grasps and stops at the count within ~20 minutes of training.
CPU_STATE_PRESET = {
    **{k: v for k, v in CPU_PRESET.items() if k not in ("num_points", "point_feature_dim")},
    "high_overhead_key": "observation.environment_state",
    "head": "regression",
    "relative_actions": True,
    "n_action_steps": 1,
    "temporal_ensemble_coeff": 0.01,
    "ema_decay": 0.999,
    "fusion_dim": 256,
    "history_ff": 128,
    # One token per 10 frames (0.5 s; a shake lasts 16 frames, a strike 12) and no dropout: together 2.6x cheaper per step on one core than 5 frames with dropout 0.1 (most of the
    # history encoder's time was the attention over 60 tokens and dropout's random masks), measured at batch
    # 128 on this CPU; the dense history still sees every frame through the strided convolution.
    "history_patch": 10,
    "history_dropout": 0.0,
    "lowdim_feature_dim": 64,
    "scheduler_warmup_steps": 500,
    "optimizer_lr": 3e-4,
    "optimizer_weight_decay": 1e-4,
}
# The CPU-scale preset of what a robot has (issue 27): CPU_STATE_PRESET's head, relative actions, temporal ensembling,
# EMA and history sizes, with the head camera's point cloud (gym_cyclemanip/point_cloud.py: above the table, the arms'
# points removed, farthest-point sampled) as the high-overhead input instead of the simulator's object state.
# The DP3 encoder at 32-64-128 without its per-point LayerNorm on 128 points and K_high = 4 clouds per decision
# (binary: frame 0 and the midpoint of the episode so far; exponential: the current frame and the one before): DP3's 64-128-256 with
# LayerNorm on 6 clouds of 128 points cost 0.72 s of encoder per step at batch 64 on one core, this 0.07 s.
CPU_CLOUD_PRESET = {
    **{k: v for k, v in CPU_STATE_PRESET.items() if k not in ("high_overhead_key", "lowdim_feature_dim")},
    "high_overhead_key": "observation.point_cloud",
    "num_points": 128,
    "point_mlp_dims": (32, 64, 128),
    "point_norm": False,
    "point_feature_dim": 64,
    "n_high_frames": 4,
}
PRESETS = {"cpu": CPU_PRESET, "cpu_state": CPU_STATE_PRESET, "cpu_cloud": CPU_CLOUD_PRESET}


def _cli_fields() -> set[str]:
    """The policy fields named on this process's command line (`--policy.X=...`, as lerobot-train parses them).

    A dataclass cannot tell a value the user gave from its default, so without this `--policy.preset=cpu_state
    --policy.relative_actions=false` would train relative actions (False is the default the preset replaces).
    Only the command line is seen: in Python, `CycleManipConfig(preset=..., relative_actions=False)` still gets
    the preset's value, so build such a config without the preset."""
    from lerobot.configs.parser import get_cli_overrides

    return {arg[2:].split("=", 1)[0] for arg in get_cli_overrides("policy") or [] if arg.startswith("--")}


@PreTrainedConfig.register_subclass("cyclemanip")
@dataclass
class CycleManipConfig(DiffusionConfig):
    # ---- which dataset keys play which role ----------------------------------------------------------
    # sparse history: a (N, 3+) cloud, an image key, or a 1-D low-dim key (observation.environment_state)
    high_overhead_key: str = "observation.point_cloud"
    history_key: str = "observation.ee_pose"  # dense history: ALL past differences of this low-dim key
    recent_key: str = "observation.state"  # local feature: an MLP on its last `n_recent` frames
    # A depth video of the dataset (a recorded RGB-D dataset: "observation.images.head_depth"): the clouds of
    # high_overhead_key are made from it with the dataset's camera calibration (lerobot_cyclemanip/depth_cloud.py),
    # in training and wherever the policy meets depth instead of clouds. None: the dataset has the clouds.
    depth_key: str | None = None
    # The robot-mask margin (m) of the clouds the policy learns from: wherever clouds are made for it from depth
    # (a recorded RGB-D dataset, `cyclemanip deploy`) points this near the rig's kinematic model are the rig's.
    # 0.02 for a camera whose calibration is off by about a degree (docs/results.md); the env's and generate's
    # clouds take theirs from --env.cloud_robot_margin / --cloud-robot-margin.
    cloud_robot_margin: float = 0.01

    # ---- cost-aware history sampling (paper §3, "Effective Historical Perception") -----------------
    use_history: bool = True  # False: a short window only, no low-dim history, no progress head (DP3-like)
    short_window: int = 2  # frames that the use_history=false baseline sees (DP3's n_obs_steps)
    n_high_frames: int = 6  # K_high: high-overhead frames per decision
    high_sampling: str = "binary"  # binary (the paper's) | uniform | recent (ablations)
    max_history: int = 1024  # low-dim frames kept (the most recent); tokens = ceil(max_history / patch)
    n_recent: int = 6  # frames seen by the local MLP (the authors' `short_state`)

    # ---- encoders --------------------------------------------------------------------------------------
    num_points: int = 1024  # points per cloud used (the first N: stored clouds are in random order)
    use_pc_color: bool = False  # xyz only, as the authors' final configs
    point_feature_dim: int = 128  # DP3 encoder output per frame
    point_mlp_dims: tuple[int, ...] = (64, 128, 256)  # the per-point MLP's widths (DP3's)
    point_norm: bool = True  # LayerNorm after each per-point layer (DP3's)
    lowdim_feature_dim: int = 64  # per-frame MLP output when the high-overhead key is a 1-D low-dim key
    # m; set: the low-dim key's positions (the features named *_x, *_y, *_z, axes excepted) are divided by this one
    # length instead of each by its own std. Where layouts mirror (a tool left or right of the bowl), a position's
    # x spreads 5-15x wider than its y, so z-scoring each apart leaves a centimetre of x a fifth of a centimetre of
    # y's input change. Tried where the chemical-mixing policy's reach fell 1-2 cm short of the dropper's x: no gain
    # (62.5% against 64.6%, egg beating 43.8% against 54.2%; docs/results_all_tasks.md), so no preset sets it.
    lowdim_position_scale: float | None = None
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
    # What the head predicts. episode: the paper's "current frame number divided by the maximum frame number",
    # floor(bins (c + 1) / T) for frame c of an episode of T frames (a per-frame fraction of time, which for a
    # count N also encodes how long N cycles take); cycles: the cycles completed before the frame (the dataset's
    # `cycle.count`, clamped to bins - 1), the authors' `multi_task_counter` variant: the count itself.
    progress_target: str = "episode"
    diffusion_loss_weight: float = 1.0
    progress_loss_weight: float = 0.1

    # ---- the action head ------------------------------------------------------------------------------
    # diffusion (the paper's: LeRobot's FiLM UNet + DDIM) | regression (MLP, MSE on the chunk). Unset (None): the
    # preset's head, else diffusion. None rather than "diffusion" as the default so that an explicit
    # --policy.head=diffusion is not taken for "left at the default" and replaced by a preset's regression head.
    head: str | None = None
    regression_hidden: int = 512  # width of the regression head's two hidden layers
    relative_actions: bool = False  # predict a[t+k] - q[t] (q = recent_key now), z-scored per (k, joint)
    temporal_ensemble_coeff: float | None = None  # ACT's m: predict every step, average overlapping chunks
    # with weights exp(-m i) (i = 0 the oldest; m < 0 weights the newest most); needs n_action_steps = 1.
    # None: execute n_action_steps actions of each chunk
    ema_decay: float | None = None  # keep an exponential moving average of the weights and act with it
    # The learning rate's cosine reaches zero at this step, which may lie beyond the run's last one (the cpu
    # bench preset stops at half the peak rate: lr_schedule.py). None: LeRobot's diffusion schedule
    # (`scheduler_name`, zero at the last step).
    scheduler_horizon_steps: int | None = None

    # The training dataset, recorded by the policy when LeRobot builds it with the dataset's metadata:
    # lerobot-train gives the metadata to the policy but not to the processor factory, which reads it here.
    dataset_root: str | None = None
    dataset_repo_id: str | None = None
    # The head camera's resolution (px) the training clouds or images were made at, recorded from the dataset so
    # that an env or a twin can be built to match (cyclemanip viz, demo, the twin bench); None: unknown.
    camera_size: int | None = None

    preset: str | None = None  # "cpu": CPU_PRESET's small sizes; "cpu_state" / "cpu_cloud": CPU_STATE_PRESET / CPU_CLOUD_PRESET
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
        "ENV": NormalizationMode.IDENTITY,  # a low-dim high-overhead key is z-scored by the model (same reason)
        "ACTION": NormalizationMode.MIN_MAX,
    })

    def __post_init__(self):
        if self.preset is not None and self.preset_applied != self.preset:
            self._apply_preset()
            self.preset_applied = self.preset
        if self.head is None:
            self.head = "diffusion"
        if not self.use_history:
            # The baseline sees a short window: the last `short_window` frames of every input.
            self.n_high_frames, self.high_sampling, self.n_recent = self.short_window, "recent", self.short_window
            self.use_progress_head = False
        if self.relative_actions:
            # The model scales relative actions itself (per chunk offset, from the dataset): LeRobot's
            # normaliser only knows per-joint statistics of absolute actions.
            self.normalization_mapping = {**self.normalization_mapping, "ACTION": NormalizationMode.IDENTITY}
            if self.head == "diffusion" and self.clip_sample_range == 1.0:
                self.clip_sample_range = RELATIVE_CLIP
        super().__post_init__()
        if self.head not in HEADS:
            raise ValueError(f"head={self.head!r}: choose one of {HEADS}")
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(f"temporal_ensemble_coeff needs n_action_steps=1 (a chunk predicted every step), "
                             f"got n_action_steps={self.n_action_steps}; pass --policy.n_action_steps=1")
        if self.scheduler_horizon_steps is not None and self.scheduler_horizon_steps <= self.scheduler_warmup_steps:
            raise ValueError(f"scheduler_horizon_steps ({self.scheduler_horizon_steps}) must exceed "
                             f"scheduler_warmup_steps ({self.scheduler_warmup_steps})")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1) or None, got {self.ema_decay}")
        if self.high_sampling not in STRATEGIES:
            raise ValueError(f"high_sampling={self.high_sampling!r}: choose one of {STRATEGIES}")
        if self.language_encoder not in LANGUAGE_ENCODERS:
            raise ValueError(f"language_encoder={self.language_encoder!r}: choose one of {LANGUAGE_ENCODERS}")
        if self.language_text not in LANGUAGE_TEXTS:
            raise ValueError(f"language_text={self.language_text!r}: choose one of {LANGUAGE_TEXTS}")
        if self.progress_target not in PROGRESS_TARGETS:
            raise ValueError(f"progress_target={self.progress_target!r}: choose one of {PROGRESS_TARGETS}")
        for name in ("n_high_frames", "max_history", "n_recent", "num_points", "history_patch", "progress_bins"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.n_action_steps > self.horizon:
            raise ValueError(f"n_action_steps ({self.n_action_steps}) cannot exceed horizon ({self.horizon})")

    def get_scheduler_preset(self):
        if self.scheduler_horizon_steps is None:
            return super().get_scheduler_preset()
        return CosineHorizonSchedulerConfig(num_warmup_steps=self.scheduler_warmup_steps,
                                            horizon_steps=self.scheduler_horizon_steps)

    def _apply_preset(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose one of {sorted(PRESETS)} (or leave it unset)")
        defaults = {f.name: f.default for f in fields(CycleManipConfig) if f.default is not MISSING}
        given = _cli_fields()
        for name, value in PRESETS[self.preset].items():
            if name not in given and getattr(self, name) == defaults[name]:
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

    @property
    def uses_lowdim_history(self) -> bool:
        """The high-overhead key is a 1-D vector (e.g. the simulator's object state), not a cloud or image."""
        feature = self.input_features.get(self.high_overhead_key)
        return feature is not None and feature.type is not FeatureType.VISUAL and len(feature.shape) == 1

    def validate_features(self) -> None:
        if self.normalization_mapping.get("STATE", NormalizationMode.IDENTITY) is not NormalizationMode.IDENTITY:
            raise ValueError("normalization_mapping['STATE'] must be IDENTITY for the cyclemanip policy: it scales "
                             "its low-dim inputs itself (see the comment on normalization_mapping)")
        if self.depth_key is not None:
            if self.depth_key not in self.input_features:
                raise ValueError(f"depth_key={self.depth_key!r} is not among the dataset's input features "
                                 f"{sorted(self.input_features)}; it names the depth video the clouds come from")
            if self.high_overhead_key not in self.input_features:  # made from depth by the preprocessor
                self.input_features[self.high_overhead_key] = PolicyFeature(type=FeatureType.STATE,
                                                                            shape=(self.num_points, 6))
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
        elif len(high.shape) != 1 and (len(high.shape) != 2 or high.shape[1] < 3):
            raise ValueError(f"{self.high_overhead_key!r} has shape {high.shape}: a point cloud must be (N, 3+), a "
                             "low-dim key 1-D, and anything else an image feature")
        if self.relative_actions and self.input_features[self.recent_key].shape != self.action_feature.shape:
            raise ValueError(f"relative_actions predicts actions relative to {self.recent_key!r}, which must have "
                             f"the action's shape {self.action_feature.shape}, not "
                             f"{self.input_features[self.recent_key].shape}; set --policy.recent_key or "
                             "--policy.relative_actions=false")
        if self.action_feature is None:
            raise ValueError("the dataset has no 'action' feature")
