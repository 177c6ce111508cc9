"""`act_cyclemanip`: LeRobot's ACT with CycleManip's dense history as one more encoder token.

    ACT encoder input  [latent, joints, object state, image patches...]  (LeRobot's ACT, unchanged)
                     + [history token]      <- DenseHistoryEncoder(all past ee-pose differences)  (shared with cyclemanip)
                     + [instruction token]  <- frozen text encoder (the count) -> projection       (as cyclemanip's)
    ACT encoder output at the history token -> progress head (10-way CE, x progress_loss_weight)

ACT's own forward is not copied: three module hooks put the tokens in. A pre-hook on ACT's transformer
encoder appends the tokens (and their learned position embeddings) to the encoder input; a pre-hook on the
decoder appends the same position embeddings to the encoder positions that its cross-attention reads; a
hook on the encoder's output keeps the history token's output for the progress head. The VAE encoder (training only)
is a separate module and is left alone: the latent still encodes the action chunk only.

Training batches carry the per-sample history that `CycleManipHistoryStep` (the `cyclemanip` policy's step,
with `n_recent=0` and no sparse key) attaches, with the action chunk and the progress label. At inference
`select_action` keeps the episode's history itself (reset() forgets it); the progress label is never read.

With `relative_actions`, ACT's targets become (a[t+k] - q[t] - mean[k]) / std[k] (the statistics of the
training set, saved with the policy); `predict_action_chunk` turns its output back into absolute joint targets,
so LeRobot's temporal ensembling and the action queue work on absolute actions as before.

With `ema_decay`, a moving average of the weights (weight_average.py) acts in eval mode, as the `cyclemanip`
policy's does; training updates the live weights as ACT does.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.configs import NormalizationMode
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.policies.act.modeling_act import ACTPolicy
from torch import Tensor, nn

from lerobot_policy_cyclemanip import language
from lerobot_policy_cyclemanip.configuration_act_cyclemanip import ACTCycleManipConfig
from lerobot_policy_cyclemanip.distributed import mean_over_processes
from lerobot_policy_cyclemanip.encoders import DenseHistoryEncoder, pose_differences_recent_first
from lerobot_policy_cyclemanip.history_store import pose_difference_std, relative_action_stats
from lerobot_policy_cyclemanip.processor_cyclemanip import PROGRESS_LABEL, pad_key
from lerobot_policy_cyclemanip.weight_average import WeightAverage


class ACTCycleManipPolicy(ACTPolicy):
    config_class = ACTCycleManipConfig
    name = "act_cyclemanip"

    def __init__(self, config: ACTCycleManipConfig, dataset_stats: dict | None = None, dataset_meta=None,
                 **kwargs):
        super().__init__(config)
        if dataset_meta is not None and getattr(dataset_meta, "root", None) is not None:
            # as for cyclemanip: the processor factory finds the training dataset through the config
            config.dataset_root, config.dataset_repo_id = str(dataset_meta.root), dataset_meta.repo_id
        c = config
        dim = c.input_features[c.history_key].shape[0]
        self.history_encoder = DenseHistoryEncoder(dim, c.dim_model, c.history_d_model, c.history_layers,
                                                   c.history_heads, c.history_ff, c.history_dropout,
                                                   c.history_patch, c.max_history)
        text_dim = language.embedding_dim(c.language_encoder, c.language_model)
        self.language_proj = (nn.Sequential(nn.Linear(text_dim, c.dim_model), nn.ReLU(),
                                            nn.Linear(c.dim_model, c.dim_model)) if text_dim else None)
        self.history_pos_embed = nn.Embedding(2 if self.language_proj is not None else 1, c.dim_model)
        self.progress_head = nn.Linear(c.dim_model, c.progress_bins) if c.use_progress_head else None
        # Within-episode std of the differences, in the units the preprocessor delivers (set from the dataset;
        # a loaded checkpoint overwrites it with the saved one).
        self.register_buffer("history_diff_scale", torch.ones(dim))
        self._set_history_scale(dataset_stats, dataset_meta)
        if c.relative_actions:
            # mean/std of a[t+k] - q[t] per (k, joint), and of the joints themselves (to undo LeRobot's
            # normalisation of observation.state); from the dataset, then from a loaded checkpoint
            action_dim = c.action_feature.shape[0]
            self.register_buffer("relative_mean", torch.zeros(c.chunk_size, action_dim))
            self.register_buffer("relative_std", torch.ones(c.chunk_size, action_dim))
            self.register_buffer("state_mean", torch.zeros(action_dim))
            self.register_buffer("state_std", torch.ones(action_dim))
            self._set_relative_scales(dataset_stats, dataset_meta)
        self._history_inputs: tuple[Tensor, Tensor] | None = None
        self._tasks: list[str] | None = None
        self._history_out: Tensor | None = None
        self._remembered = False
        self.model.encoder.register_forward_pre_hook(self._append_history_token, with_kwargs=True)
        self.model.encoder.register_forward_hook(self._keep_history_output)
        self.model.decoder.register_forward_pre_hook(self._extend_encoder_positions, with_kwargs=True)
        # built last: it averages every trainable parameter above
        self.weight_average = WeightAverage(self, c.ema_decay) if c.ema_decay is not None else None

    def train(self, mode: bool = True):
        super().train(mode)
        if getattr(self, "weight_average", None) is not None:  # nn.Module.__init__ calls train() before it exists
            self.weight_average.use_average(not mode)
        return self

    def _set_history_scale(self, dataset_stats, dataset_meta) -> None:
        """LeRobot's normaliser has already scaled the poses by their global statistics (ACT's STATE mode), so
        the differences arrive divided by std (or half the range); dividing them by the within-episode std
        in those same units gives what the cyclemanip policy's encoder sees."""
        root = getattr(dataset_meta, "root", None) if dataset_meta is not None else None
        if root is None:
            return
        c = self.config
        scale = pose_difference_std(root, c.history_key)
        mode = c.normalization_mapping.get("STATE", NormalizationMode.IDENTITY)
        stats = (dataset_stats or {}).get(c.history_key)
        if mode is NormalizationMode.MEAN_STD and stats is not None:
            scale = scale / (np.asarray(stats["std"], dtype=np.float32).reshape(-1) + 1e-8)
        elif mode is NormalizationMode.MIN_MAX and stats is not None:
            span = np.asarray(stats["max"], dtype=np.float32) - np.asarray(stats["min"], dtype=np.float32)
            scale = scale * 2 / np.maximum(span.reshape(-1), 1e-8)
        elif mode is not NormalizationMode.IDENTITY:
            raise ValueError(f"act_cyclemanip supports STATE normalisation MEAN_STD, MIN_MAX or IDENTITY, not {mode}")
        self.history_diff_scale.copy_(torch.as_tensor(scale, dtype=torch.float32))

    def _set_relative_scales(self, dataset_stats, dataset_meta) -> None:
        c = self.config
        mode = c.normalization_mapping.get("STATE", NormalizationMode.IDENTITY)
        if mode not in (NormalizationMode.MEAN_STD, NormalizationMode.IDENTITY):
            raise ValueError(f"act_cyclemanip's relative_actions supports STATE normalisation MEAN_STD or IDENTITY, "
                             f"not {mode}")
        stats = (dataset_stats or {}).get(OBS_STATE)
        if mode is NormalizationMode.MEAN_STD and stats is not None:
            self.state_mean.copy_(torch.as_tensor(np.asarray(stats["mean"], dtype=np.float32).reshape(-1)))
            # LeRobot's normaliser divides by std + 1e-8
            self.state_std.copy_(torch.as_tensor(np.asarray(stats["std"], dtype=np.float32).reshape(-1) + 1e-8))
        root = getattr(dataset_meta, "root", None) if dataset_meta is not None else None
        if root is not None:
            mean, std = relative_action_stats(root, OBS_STATE, c.chunk_size)
            self.relative_mean.copy_(torch.as_tensor(mean))
            self.relative_std.copy_(torch.as_tensor(std))

    def _joints(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, A) the current joints in radians, from the normalised observation.state."""
        return batch[OBS_STATE] * self.state_std + self.state_mean

    # ---- the hooks that put the history token into ACT ------------------------------------------------
    def _extra_tokens(self) -> Tensor:
        """(n_extra, B, dim_model): the history token, then the instruction token."""
        if self._history_inputs is None:
            raise RuntimeError("act_cyclemanip ran ACT without a history: call forward() with a batch from its "
                               "preprocessor, or select_action()/predict_action_chunk()")
        c = self.config
        history, pad = self._history_inputs
        diffs = pose_differences_recent_first(history, pad) / self.history_diff_scale
        tokens = [self.history_encoder(diffs, pad)]
        if self.language_proj is not None:
            if self._tasks is None:
                raise ValueError("act_cyclemanip reads the commanded count from batch['task'], which is missing; "
                                 "pass it, or train with --policy.language_encoder=none")
            text = language.encode(list(self._tasks), c.language_encoder, c.language_model, c.language_text)
            tokens.append(self.language_proj(text.to(history.device)))
        return torch.stack(tokens)

    def _position(self, like: Tensor) -> Tensor:
        n = self.history_pos_embed.num_embeddings
        return self.history_pos_embed.weight.unsqueeze(1).to(like.dtype).expand(n, like.shape[1], -1)

    def _append_history_token(self, module, args, kwargs):
        tokens = torch.cat([args[0], self._extra_tokens().to(args[0].dtype)], dim=0)
        if kwargs.get("pos_embed") is not None:
            kwargs = {**kwargs, "pos_embed": torch.cat([kwargs["pos_embed"], self._position(kwargs["pos_embed"])])}
        return (tokens, *args[1:]), kwargs

    def _keep_history_output(self, module, args, output: Tensor) -> None:
        # (B, dim_model): the encoder's output at the history token
        self._history_out = output[-self.history_pos_embed.num_embeddings]

    def _extend_encoder_positions(self, module, args, kwargs):
        if kwargs.get("encoder_pos_embed") is not None:
            pos = kwargs["encoder_pos_embed"]
            kwargs = {**kwargs, "encoder_pos_embed": torch.cat([pos, self._position(pos)])}
        return args, kwargs

    # ---- training ---------------------------------------------------------------------------------------
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        c = self.config
        if PROGRESS_LABEL not in batch or batch[c.history_key].dim() != 3:
            raise KeyError("this batch has no per-sample history: act_cyclemanip trains on batches from its own "
                           "preprocessor (make_act_cyclemanip_pre_post_processors with the dataset's metadata), "
                           "which lerobot-train builds for --policy.type=act_cyclemanip")
        if self.training and self.weight_average is not None:
            self.weight_average.update()  # follows the weights of the previous optimizer step
        self._history_inputs = (batch[c.history_key], batch[pad_key(c.history_key)])
        self._tasks = batch.get("task")
        if c.relative_actions:  # raw actions (the normaliser passes them), relative and z-scored per offset
            rel = (batch[ACTION] - self._joints(batch).unsqueeze(1) - self.relative_mean) / self.relative_std
            batch = {**batch, ACTION: rel}
        try:
            loss, info = super().forward(batch)
            if self.progress_head is not None:
                logits = self.progress_head(self._history_out)
                label = batch[PROGRESS_LABEL].long().to(logits.device)
                progress_loss = F.cross_entropy(logits, label)
                loss = loss + c.progress_loss_weight * progress_loss
                info["progress_loss"] = float(progress_loss.detach())
                info["progress_accuracy"] = float((logits.argmax(-1) == label).float().mean())
        finally:
            self._history_inputs, self._tasks = None, None
        return loss, mean_over_processes(info, loss.device)

    # ---- inference ---------------------------------------------------------------------------------------
    def reset(self):
        """Forget the episode: call at every env reset (lerobot-eval and rollout do)."""
        super().reset()
        self._frames: deque[Tensor] = deque(maxlen=self.config.max_history)

    def _remember(self, batch: dict[str, Tensor]) -> None:
        key = self.config.history_key
        if key not in batch:
            raise KeyError(f"act_cyclemanip needs {key!r} in the observation (got {sorted(batch)})")
        self._frames.append(batch[key])

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        self._remember(batch)
        self._remembered = True  # predict_action_chunk (called by ACT's select_action, or not) must not add it again
        try:
            return super().select_action(batch)
        finally:
            self._remembered = False

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor]) -> Tensor:
        if not self._remembered:
            self._remember(batch)
        history = torch.stack(list(reversed(self._frames)), dim=1)  # most recent first
        self._history_inputs = (history, torch.zeros(history.shape[:2], dtype=torch.bool, device=history.device))
        self._tasks = batch.get("task")
        try:
            chunk = super().predict_action_chunk(batch)
            if self.config.relative_actions:
                chunk = chunk * self.relative_std + self.relative_mean + self._joints(batch).unsqueeze(1)
            return chunk
        finally:
            self._history_inputs, self._tasks = None, None

    @torch.no_grad()
    def current_progress(self) -> Tensor | None:
        """(B,) the progress head's estimate after the last predicted chunk (expected bin centre in [0, 1]);
        None without the head. For visualisation: actions never depend on it."""
        if self.progress_head is None or self._history_out is None:
            return None
        c = self.config
        probs = self.progress_head(self._history_out).softmax(-1)
        return probs @ ((torch.arange(c.progress_bins, device=probs.device) + 0.5) / c.progress_bins)
