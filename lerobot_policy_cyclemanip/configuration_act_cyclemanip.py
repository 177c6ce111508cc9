"""Configuration of `act_cyclemanip`: LeRobot's ACT plus CycleManip's dense history (paper §4, "Plug and Play").

ACT keeps everything it sees and does today (the current frame: joints, `observation.environment_state`,
images if any; its CVAE, chunking and temporal ensembling are LeRobot's, with LeRobot's defaults). Added:
- every past difference of `history_key` (the end-effector poses) since the episode start, through the same
  `DenseHistoryEncoder` the `cyclemanip` policy uses, read at its CLS token and entering ACT's transformer
  encoder as one extra input token (with its own learned position embedding);
- the instruction, which ACT cannot read and which says how many cycles to make: the `cyclemanip` policy's
  frozen text encoder (MiniLM on the count, "3") and a trainable projection, as a second extra token;
- optionally the progress head (10-way classification of how far the episode is, weight 0.1) on the
  encoder's output at the history token.

    lerobot-train --policy.type=act_cyclemanip --dataset.repo_id=ORG/NAME --dataset.root=DIR ...
    lerobot-train --policy.type=act_cyclemanip --policy.use_progress_head=false ...
    lerobot-train --policy.type=act_cyclemanip --policy.relative_actions=true ...   # chunks relative to q[t]
    lerobot-train --policy.type=act_cyclemanip --policy.ema_decay=0.999 ...         # act with a weight average

With `relative_actions` ACT predicts a[t+k] - q[t] (q = the current joints, `observation.state`), z-scored per
(chunk offset k, joint) from the training set, as the `cyclemanip` policy's cpu_state preset does; the CPU
study (notes/learning-in-sim.md) found absolute joint targets stall at home. Off by default: ACT unchanged.

The same adapter attaches to any policy that conditions on a set of tokens or one global vector: for SmolVLA
or pi0 the history token would be appended to the action expert's prefix (the paper feeds ALL past joints
through a Transformer to pi0's action expert). Their pretrained weights cannot be downloaded here, so that
path is neither built nor claimed to work.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig


@PreTrainedConfig.register_subclass("act_cyclemanip")
@dataclass
class ACTCycleManipConfig(ACTConfig):
    history_key: str = "observation.ee_pose"  # dense history: ALL past differences of this low-dim key
    max_history: int = 1024  # frames kept (the most recent); tokens = ceil(max_history / history_patch)
    # The history encoder's sizes: those of the `cyclemanip` policy's cpu_state preset.
    history_patch: int = 10
    history_d_model: int = 64
    history_layers: int = 2
    history_heads: int = 4
    history_ff: int = 128
    history_dropout: float = 0.0
    # The instruction (batch["task"]), encoded as for `cyclemanip`; "none": no instruction token (ACT then
    # cannot know the commanded count, which is what this option is for: measuring that).
    language_encoder: str = "minilm"
    language_model: str = "openai/clip-vit-base-patch32"  # for language_encoder=clip
    language_text: str = "count"
    use_progress_head: bool = True
    progress_bins: int = 10
    progress_loss_weight: float = 0.1
    # Predict the chunk relative to the current joints (see the module docstring); LeRobot's normaliser then
    # passes actions through and the policy scales them itself.
    relative_actions: bool = False
    # Keep an exponential moving average of the weights and act with it in eval mode (weight_average.py);
    # None: ACT's weights as trained, as LeRobot's ACT.
    ema_decay: float | None = None

    # The training dataset, recorded by the policy when LeRobot builds it with the dataset's metadata
    # (lerobot-train gives the metadata to the policy but not to the processor factory, which reads it here).
    dataset_root: str | None = None
    dataset_repo_id: str | None = None

    def __post_init__(self):
        if self.relative_actions:
            from lerobot.configs import NormalizationMode

            self.normalization_mapping = {**self.normalization_mapping, "ACTION": NormalizationMode.IDENTITY}
        super().__post_init__()
        from lerobot_policy_cyclemanip.configuration_cyclemanip import LANGUAGE_ENCODERS, LANGUAGE_TEXTS

        if self.language_encoder not in LANGUAGE_ENCODERS:
            raise ValueError(f"language_encoder={self.language_encoder!r}: choose one of {LANGUAGE_ENCODERS}")
        if self.language_text not in LANGUAGE_TEXTS:
            raise ValueError(f"language_text={self.language_text!r}: choose one of {LANGUAGE_TEXTS}")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1) or None, got {self.ema_decay}")
        for name in ("max_history", "history_patch", "progress_bins"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")

    @property
    def action_delta_indices(self) -> None:
        # The chunk (frames t..t+chunk_size-1, with `action_is_pad`) is attached from memory by the history
        # step, as for `cyclemanip`: LeRobot's delta query costs ~3 ms per sample on this CPU. Same values.
        return None

    def validate_features(self) -> None:
        super().validate_features()
        if self.history_key not in self.input_features:
            raise ValueError(f"act_cyclemanip reads its dense history from {self.history_key!r}, which is not among "
                             f"the dataset's input features {sorted(self.input_features)}; set "
                             "--policy.history_key=... to a low-dim key that moves with the robot")
        if self.relative_actions:
            state = self.robot_state_feature
            if state is None or state.shape != self.action_feature.shape:
                raise ValueError("relative_actions predicts actions relative to 'observation.state', which must have "
                                 f"the action's shape {self.action_feature.shape} (got "
                                 f"{None if state is None else state.shape}); train with "
                                 "--policy.relative_actions=false")
        if len(self.input_features[self.history_key].shape) != 1:
            raise ValueError(f"{self.history_key!r} has shape {self.input_features[self.history_key].shape}; the dense "
                             "history needs a 1-D low-dim key")
