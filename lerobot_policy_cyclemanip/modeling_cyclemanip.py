"""The `cyclemanip` policy: CycleManip (paper §3) as a LeRobot policy.

    high-overhead frames  K x (B, N, C) clouds or images --PointCloudEncoder/ResNet--> K x F_high --+
    dense history         all past ee-pose differences  --DenseHistoryEncoder (CLS)-> F_hist ------+-> fusion MLP -> f_lh
    recent states         the last R joint states       --RecentStateEncoder-------> F_recent ----+       |
                                                                                         progress head <---+  (10-way CE, x0.1)
    instruction           frozen text encoder (cached) --> projection -> F_lang --+
    global condition = [f_lh, F_lang] --> LeRobot's FiLM 1-D UNet, DDIM (100 train / 10 inference steps)
                                      or  an MLP regressing the chunk (--policy.head=regression, MSE)

The high-overhead input may also be a 1-D low-dim key (the simulator's `observation.environment_state`),
encoded per sampled frame by a small MLP: the CPU-scale preset `cpu_state`. With `relative_actions` the
chunk is a[t+k] - q[t], z-scored per (k, joint) with statistics of the training set; with
`temporal_ensemble_coeff` a chunk is predicted every step and overlapping chunks are averaged (as LeRobot's
ACT does); with `ema_decay` an exponential moving average of the weights (`ema_model`, saved in the
checkpoint beside the trained weights) is what acts once the policy is in eval mode.

Training batches carry the per-sample history that `CycleManipHistoryStep` (processor_cyclemanip.py)
attaches; `select_action` keeps the episode's history itself: every new frame's high-overhead input is
encoded once and the feature cached, so a step costs the same at t = 10 and t = 1000 except for the small
dense-history Transformer. Cycle counts and progress labels are training targets only; nothing at inference
reads them.
"""

from __future__ import annotations

import copy
from collections import deque

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.diffusion.modeling_diffusion import (
    DiffusionConditionalUnet1d,
    DiffusionRgbEncoder,
    _make_noise_scheduler,
)
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from lerobot.utils.import_utils import require_package
from torch import Tensor, nn

from lerobot_cyclemanip.history_sampling import history_indices
from lerobot_policy_cyclemanip import language
from lerobot_policy_cyclemanip.configuration_cyclemanip import CycleManipConfig
from lerobot_policy_cyclemanip.distributed import mean_over_processes
from lerobot_policy_cyclemanip.encoders import (
    DenseHistoryEncoder,
    LowDimFrameEncoder,
    PointCloudEncoder,
    RecentStateEncoder,
    RegressionHead,
    pose_differences_recent_first,
)
from lerobot_policy_cyclemanip.history_store import pose_difference_std, relative_action_stats
from lerobot_policy_cyclemanip.processor_cyclemanip import PROGRESS_LABEL, frames_key, pad_key
from lerobot_policy_cyclemanip.weight_average import warmed_decay


def _camera_size(dataset_meta) -> int | None:
    """The head camera's side in px of a dataset: its generation plan's, else its first camera feature's."""
    import json
    from pathlib import Path

    record = Path(dataset_meta.root) / "meta" / "cyclemanip.json"
    if record.exists():
        return int(json.loads(record.read_text())["plan"]["image_size"])
    shapes = [f["shape"] for k, f in dataset_meta.features.items() if k.startswith("observation.images.")]
    return int(shapes[0][0]) if shapes else None


def position_dims(dataset_meta, key: str, dim: int) -> list[int]:
    """Indices of `key`'s positions, by the names the dataset gives its values: those ending in _x, _y or _z
    that are not a direction (`*_zaxis_x`)."""
    names = (dataset_meta.features.get(key, {}).get("names") if dataset_meta is not None else None) or []
    if isinstance(names, dict):  # LeRobot also writes {"axes": [...]} for some features
        names = next(iter(names.values()), [])
    if len(names) != dim:
        raise ValueError(f"lowdim_position_scale needs the names of {key!r}'s {dim} values in the dataset's "
                         f"info.json to find its positions, found {len(names)}; regenerate the dataset with "
                         "`cyclemanip generate` or leave --policy.lowdim_position_scale unset")
    return [i for i, n in enumerate(names) if n[-2:] in ("_x", "_y", "_z") and "axis" not in n]


class CycleManipModel(nn.Module):
    """Encoders, fusion, progress head and the diffusion head; knows nothing about episodes."""

    def __init__(self, config: CycleManipConfig):
        super().__init__()
        self.config = c = config
        if c.uses_image_history:
            self.high_encoder = DiffusionRgbEncoder(c)
            high_dim = self.high_encoder.feature_dim
        elif c.uses_lowdim_history:
            dim = c.input_features[c.high_overhead_key].shape[0]
            self.high_encoder = LowDimFrameEncoder(dim, c.lowdim_feature_dim)
            high_dim = c.lowdim_feature_dim
            # Mean/std of the low-dim key, from the dataset stats (set by the policy; saved with it).
            self.register_buffer("high_mean", torch.zeros(dim))
            self.register_buffer("high_std", torch.ones(dim))
        else:
            channels = 6 if c.use_pc_color else 3
            self.high_encoder = PointCloudEncoder(channels, c.point_feature_dim, tuple(c.point_mlp_dims), c.point_norm)
            high_dim = c.point_feature_dim
            # Per-channel range of the clouds, from the dataset stats (set by the policy; saved with it).
            self.register_buffer("points_low", -torch.ones(channels))
            self.register_buffer("points_high", torch.ones(channels))
        fused_in = c.n_high_frames * high_dim
        recent_dim = c.input_features[c.recent_key].shape[0]
        self.recent_encoder = RecentStateEncoder(recent_dim, c.recent_feature_dim)
        # Min/max of the recent-state key, from the dataset stats (set by the policy; saved with it).
        self.register_buffer("recent_low", -torch.ones(recent_dim))
        self.register_buffer("recent_high", torch.ones(recent_dim))
        fused_in += c.recent_feature_dim
        if c.use_history:
            hist_dim = c.input_features[c.history_key].shape[0]
            self.history_encoder = DenseHistoryEncoder(
                hist_dim, c.history_feature_dim, c.history_d_model, c.history_layers, c.history_heads,
                c.history_ff, c.history_dropout, c.history_patch, c.max_history)
            # Within-episode std of the differences (set by the policy from the dataset; saved with it).
            self.register_buffer("history_diff_std", torch.ones(hist_dim))
            fused_in += c.history_feature_dim
        self.fusion = nn.Sequential(nn.Linear(fused_in, c.fusion_dim), nn.Mish(), nn.Linear(c.fusion_dim, c.fusion_dim))
        self.progress_head = nn.Linear(c.fusion_dim, c.progress_bins) if c.use_progress_head else None
        text_dim = language.embedding_dim(c.language_encoder, c.language_model)
        self.language_proj = (nn.Sequential(nn.Linear(text_dim, c.language_dim), nn.ReLU(),
                                            nn.Linear(c.language_dim, c.language_dim)) if text_dim else None)
        cond_dim = c.fusion_dim + (c.language_dim if text_dim else 0)
        action_dim = c.action_feature.shape[0]
        if c.head == "regression":
            self.regression_head = RegressionHead(cond_dim, c.horizon, action_dim, c.regression_hidden)
        else:
            self.unet = DiffusionConditionalUnet1d(c, global_cond_dim=cond_dim)
            self.noise_scheduler = _make_noise_scheduler(
                c.noise_scheduler_type, num_train_timesteps=c.num_train_timesteps, beta_start=c.beta_start,
                beta_end=c.beta_end, beta_schedule=c.beta_schedule, clip_sample=c.clip_sample,
                clip_sample_range=c.clip_sample_range, prediction_type=c.prediction_type)
        if c.relative_actions:
            # Mean/std of a[t+k] - q[t] per (k, joint), from the training set (set by the policy; saved with it).
            self.register_buffer("action_mean", torch.zeros(c.horizon, action_dim))
            self.register_buffer("action_std", torch.ones(c.horizon, action_dim))

    # ---- encoders ----------------------------------------------------------------------------------------
    def encode_high(self, x: Tensor) -> Tensor:
        """(B, N, C) clouds, (B, C, H, W) normalised images or (B, D) low-dim vectors -> (B, F_high). Leading
        dims may be extra."""
        if self.config.uses_lowdim_history:  # a per-frame MLP takes any leading dims as they are
            return self.high_encoder((x - self.high_mean) / self.high_std)
        if self.config.uses_image_history:
            lead = x.shape[:-3]
            feats = self.high_encoder(x.reshape(-1, *x.shape[-3:]))
        else:
            lead = x.shape[:-2]
            pts = x[..., : self.config.num_points, : self.points_low.shape[0]]
            mid, half = (self.points_high + self.points_low) / 2, (self.points_high - self.points_low) / 2
            pts = (pts - mid) / half.clamp_min(1e-6)
            feats = self.high_encoder(pts.reshape(-1, *pts.shape[-2:]))
        return feats.reshape(*lead, -1)

    def condition(self, high_feats: Tensor, recent: Tensor, history: Tensor | None, history_pad: Tensor | None,
                  tasks: list[str] | None) -> tuple[Tensor, Tensor]:
        """(global condition for the UNet, f_lh for the progress head)."""
        span = (self.recent_high - self.recent_low).clamp_min(1e-6)
        recent = 2 * (recent - self.recent_low) / span - 1
        parts = [high_feats.flatten(1), self.recent_encoder(recent)]
        if self.config.use_history:
            diffs = pose_differences_recent_first(history, history_pad) / self.history_diff_std
            parts.append(self.history_encoder(diffs, history_pad))
        f_lh = self.fusion(torch.cat(parts, dim=-1))
        cond = [f_lh]
        if self.language_proj is not None:
            if tasks is None:
                raise ValueError("the cyclemanip policy reads the instruction from batch['task'], which is "
                                 "missing; pass it, or train with --policy.language_encoder=none")
            text = language.encode(list(tasks), self.config.language_encoder, self.config.language_model,
                                   self.config.language_text).to(f_lh.device)
            cond.append(self.language_proj(text))
        return torch.cat(cond, dim=-1), f_lh

    # ---- action heads ---------------------------------------------------------------------------------------
    def predict_chunk(self, cond: Tensor, noise: Tensor | None = None) -> Tensor:
        """(B, horizon, action_dim) normalised chunk: DDIM sampling or one regression pass."""
        if self.config.head == "regression":
            return self.regression_head(cond)
        return self.sample(cond, noise)

    def head_loss(self, cond: Tensor, actions: Tensor, action_pad: Tensor | None) -> Tensor:
        """The head's training loss on a normalised (B, horizon, action_dim) chunk."""
        if self.config.head == "regression":
            return self._masked_mse(self.regression_head(cond), actions, action_pad)
        return self.diffusion_loss(cond, actions, action_pad)

    def actions_to_model(self, actions: Tensor, current: Tensor) -> Tensor:
        """The head's target from a chunk as the preprocessor delivers it: unchanged (LeRobot's min/max
        normalisation) or, with relative actions, (a[t+k] - q[t] - mean[k]) / std[k] from raw actions."""
        if not self.config.relative_actions:
            return actions
        return (actions - current.unsqueeze(1) - self.action_mean) / self.action_std

    def actions_from_model(self, chunk: Tensor, current: Tensor) -> Tensor:
        """Inverse of `actions_to_model`: what the postprocessor expects (normalised, or raw with relative)."""
        if not self.config.relative_actions:
            return chunk
        return chunk * self.action_std[: chunk.shape[1]] + self.action_mean[: chunk.shape[1]] + current.unsqueeze(1)

    def _masked_mse(self, pred: Tensor, target: Tensor, action_pad: Tensor | None) -> Tensor:
        loss = F.mse_loss(pred, target, reduction="none")
        if self.config.do_mask_loss_for_padding and action_pad is not None:
            mask = (~action_pad).unsqueeze(-1).to(loss.dtype)
            return (loss * mask).sum() / (mask.sum() * loss.shape[-1]).clamp_min(1)
        return loss.mean()

    def sample(self, cond: Tensor, noise: Tensor | None = None) -> Tensor:
        """DDIM sampling of a (B, horizon, action_dim) normalised action chunk."""
        shape = (cond.shape[0], self.config.horizon, self.config.action_feature.shape[0])
        x = noise if noise is not None else torch.randn(shape, dtype=cond.dtype, device=cond.device)
        self.noise_scheduler.set_timesteps(self.config.num_inference_steps or self.config.num_train_timesteps)
        for t in self.noise_scheduler.timesteps:
            out = self.unet(x, torch.full(x.shape[:1], t, dtype=torch.long, device=x.device), global_cond=cond)
            x = self.noise_scheduler.step(out, t, x).prev_sample
        return x

    def diffusion_loss(self, cond: Tensor, actions: Tensor, action_pad: Tensor | None) -> Tensor:
        eps = torch.randn_like(actions)
        steps = torch.randint(0, self.noise_scheduler.config.num_train_timesteps, (actions.shape[0],),
                              device=actions.device).long()
        pred = self.unet(self.noise_scheduler.add_noise(actions, eps, steps), steps, global_cond=cond)
        target = eps if self.config.prediction_type == "epsilon" else actions
        return self._masked_mse(pred, target, action_pad)


class TemporalEnsemble:
    """Average the overlapping predictions of chunks predicted at every step (ACT's temporal ensembling):
    the action for now is sum_i w_i a_i / sum_i w_i over the chunks that cover now, w_i = exp(-m i), i = 0 the
    oldest. Written here rather than reusing ACT's ensembler because that one is tied to ACT's config."""

    def __init__(self, coeff: float, horizon: int):
        self.coeff, self.horizon = coeff, horizon
        self.chunks: deque[Tensor] = deque(maxlen=horizon)  # newest last; chunk j (from newest) covers now at j

    def update(self, chunk: Tensor) -> Tensor:
        """chunk (B, H, A) predicted now -> the (B, A) action to execute now."""
        self.chunks.append(chunk)
        n = len(self.chunks)
        actions = torch.stack([c[:, n - 1 - i] for i, c in enumerate(self.chunks)])  # oldest first
        w = torch.exp(-self.coeff * torch.arange(n, dtype=chunk.dtype, device=chunk.device))
        return (w[:, None, None] * actions).sum(0) / w.sum()


class _EpisodeHistory:
    """What select_action remembers of the current episodes (a batch of envs reset together)."""

    def __init__(self, max_history: int):
        self.history: deque[Tensor] = deque(maxlen=max_history)  # raw low-dim frames
        self.recent: list[Tensor] = []  # normalised recent-key frames (only the last few are kept)
        self.high: list[Tensor] = []  # encoded high-overhead features, one per frame of the episode
        self.frames = 0


class CycleManipPolicy(PreTrainedPolicy):
    config_class = CycleManipConfig
    name = "cyclemanip"

    def __init__(self, config: CycleManipConfig, dataset_stats: dict | None = None, dataset_meta=None, **kwargs):
        if config.head == "diffusion":
            require_package("diffusers", extra="diffusion")
        super().__init__(config)
        config.validate_features()
        self.config = config
        if dataset_meta is not None and getattr(dataset_meta, "root", None) is not None:
            # make_policy runs before make_pre_post_processors in lerobot-train and only the policy gets the
            # metadata; the history step of the preprocessor finds the dataset through the config.
            config.dataset_root, config.dataset_repo_id = str(dataset_meta.root), dataset_meta.repo_id
            if config.camera_size is None and not config.uses_lowdim_history:
                config.camera_size = _camera_size(dataset_meta)
        self.model = CycleManipModel(config)
        self._set_scales(dataset_stats, dataset_meta)
        self.ema_model = None
        if config.ema_decay is not None:
            # A frozen copy whose weights follow the trained ones; a submodule, so checkpoints and --resume keep
            # it, and the optimizer never sees it (get_optim_params takes trainable parameters only).
            self.ema_model = copy.deepcopy(self.model).requires_grad_(False)
            self.register_buffer("ema_updates", torch.zeros((), dtype=torch.long))
        self.reset()

    def _set_scales(self, dataset_stats, dataset_meta) -> None:
        """Scales of the STATE/ENV inputs (which LeRobot's normaliser passes unchanged) and of relative actions,
        from the dataset; a loaded checkpoint then overwrites them with the saved ones."""
        c, m = self.config, self.model
        if dataset_stats and c.recent_key in dataset_stats:
            st = dataset_stats[c.recent_key]
            m.recent_low.copy_(torch.as_tensor(np.asarray(st["min"]), dtype=torch.float32).reshape(-1))
            m.recent_high.copy_(torch.as_tensor(np.asarray(st["max"]), dtype=torch.float32).reshape(-1))
        if c.uses_lowdim_history and dataset_stats and c.high_overhead_key in dataset_stats:
            st = dataset_stats[c.high_overhead_key]
            m.high_mean.copy_(torch.as_tensor(np.asarray(st["mean"]), dtype=torch.float32).reshape(-1))
            # a constant entry (a quaternion component that never changes) must not blow up
            m.high_std.copy_(torch.as_tensor(np.asarray(st["std"]), dtype=torch.float32).reshape(-1).clamp_min(1e-3))
            if c.lowdim_position_scale is not None:
                for i in position_dims(dataset_meta, c.high_overhead_key, m.high_std.shape[0]):
                    m.high_std[i] = c.lowdim_position_scale
        elif not c.uses_image_history and not c.uses_lowdim_history and c.depth_key is not None \
                and not (dataset_stats and c.high_overhead_key in dataset_stats):
            # clouds made from depth have no dataset statistics: the crop box bounds them
            from gym_cyclemanip.point_cloud import WORKCELL_CROP

            n = m.points_low.shape[0]
            box = torch.tensor(WORKCELL_CROP, dtype=torch.float32)
            m.points_low.copy_(torch.cat([box[:, 0], torch.zeros(3)])[:n])
            m.points_high.copy_(torch.cat([box[:, 1], torch.ones(3)])[:n])
        elif not c.uses_image_history and not c.uses_lowdim_history and dataset_stats \
                and c.high_overhead_key in dataset_stats:
            low, high = (np.asarray(dataset_stats[c.high_overhead_key][k], dtype=np.float32) for k in ("min", "max"))
            channels = 6 if low.size % 6 == 0 else 3  # stats are per point: (N, C)
            n = m.points_low.shape[0]
            m.points_low.copy_(torch.from_numpy(low.reshape(-1, channels).min(0)[:n]))
            m.points_high.copy_(torch.from_numpy(high.reshape(-1, channels).max(0)[:n]))
        root = getattr(dataset_meta, "root", None) if dataset_meta is not None else None
        if c.use_history and root is not None:
            m.history_diff_std.copy_(torch.as_tensor(pose_difference_std(root, c.history_key)))
        if c.relative_actions and root is not None:
            mean, std = relative_action_stats(root, c.recent_key, c.horizon)
            m.action_mean.copy_(torch.as_tensor(mean))
            m.action_std.copy_(torch.as_tensor(std))

    def get_optim_params(self):
        """Trainable parameters in two groups: the instruction's projection without weight decay, the rest with it.

        The projection sees one input per count (eight, nearly parallel: cosine 0.6-0.9) and its gradient stays
        small until the policy has learned the motion. Adam's weight decay is an L2 term in the gradient that
        Adam rescales to a full-size step, so it drove the projection to zero within 3,500 steps on carrot
        cutting, dual-knife chopping and egg beating (weights 1e-6, then 1e-38: dead ReLUs that never recover),
        and those policies made the same number of cuts for every commanded count."""
        language = {id(p) for p in self.model.language_proj.parameters()} if self.model.language_proj else set()
        trainable = [p for p in self.parameters() if p.requires_grad]
        groups = [{"params": [p for p in trainable if id(p) not in language]}]
        if language:
            groups.append({"params": [p for p in trainable if id(p) in language], "weight_decay": 0.0})
        return groups

    def _net(self) -> CycleManipModel:
        """The weights that act: the moving average once in eval mode (lerobot-eval, rollouts), else the model."""
        return self.ema_model if self.ema_model is not None and not self.training else self.model

    @torch.no_grad()
    def _update_ema(self) -> None:
        decay = warmed_decay(self.config.ema_decay, int(self.ema_updates))
        for avg, p in zip(self.ema_model.parameters(), self.model.parameters(), strict=True):
            avg.lerp_(p.detach(), 1 - decay)
        for avg, b in zip(self.ema_model.buffers(), self.model.buffers(), strict=True):
            avg.copy_(b)
        self.ema_updates += 1

    def reset(self):
        """Forget the episode: call at every env reset (lerobot-eval and rollout do)."""
        self._episode = _EpisodeHistory(self.config.max_history)
        self._actions: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self._ensemble = (TemporalEnsemble(self.config.temporal_ensemble_coeff, self.config.horizon)
                          if self.config.temporal_ensemble_coeff is not None else None)

    # ---- training -----------------------------------------------------------------------------------------
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        c = self.config
        if PROGRESS_LABEL not in batch:
            raise KeyError("this batch has no per-sample history: the cyclemanip policy trains on batches from "
                           "its own preprocessor (make_cyclemanip_pre_post_processors with the dataset's "
                           "metadata), which lerobot-train builds for --policy.type=cyclemanip")
        if self.training and self.ema_model is not None:
            self._update_ema()  # follows the weights of the previous optimizer step
        model = self.model
        cond, f_lh = self._condition(model, self._encode_batch_high(model, batch), batch)
        target = model.actions_to_model(batch[ACTION], batch[c.recent_key][:, -1])
        head_loss = model.head_loss(cond, target, batch.get("action_is_pad"))
        loss = c.diffusion_loss_weight * head_loss
        info = {f"{c.head}_loss": float(head_loss.detach())}
        if model.progress_head is not None:
            logits = model.progress_head(f_lh)
            label = batch[PROGRESS_LABEL].long().to(logits.device)
            progress_loss = F.cross_entropy(logits, label)
            loss = loss + c.progress_loss_weight * progress_loss
            info["progress_loss"] = float(progress_loss.detach())
            info["progress_accuracy"] = float((logits.argmax(-1) == label).float().mean())
        return loss, mean_over_processes(info, loss.device)

    # ---- inference ----------------------------------------------------------------------------------------
    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """(B, n_action_steps, action_dim) from a batch in the training layout (histories attached)."""
        c, net = self.config, self._net()
        cond, _ = self._condition(net, self._encode_batch_high(net, batch), batch)
        chunk = net.actions_from_model(net.predict_chunk(cond, noise), batch[c.recent_key][:, -1])
        return chunk[:, : c.n_action_steps]

    @torch.no_grad()
    def current_progress(self) -> Tensor | None:
        """(B,) the progress head's estimate for the current episode so far: the expected bin centre in [0, 1]
        (progress_target=episode) or the expected number of completed cycles (progress_target=cycles); None
        without the head or before the first frame. For visualisation: actions never depend on it."""
        net = self._net()
        if net.progress_head is None or self._episode.frames == 0:
            return None
        c = self.config
        _, f_lh = self._condition(net, *self._episode_batch(self._last_tasks))
        probs = net.progress_head(f_lh).softmax(-1)
        classes = torch.arange(c.progress_bins, device=probs.device, dtype=probs.dtype)
        if c.progress_target == "cycles":
            return probs @ classes
        return probs @ ((classes + 0.5) / c.progress_bins)

    def _encode_batch_high(self, net: CycleManipModel, batch: dict) -> Tensor:
        """(B, K, F) features of a training-layout batch's high-overhead frames: (B, K, ...) frames, or a batch's
        distinct clouds with the index of each sample's K frames among them (`frames_key`)."""
        feats = net.encode_high(batch[self.config.high_overhead_key])
        which = batch.get(frames_key(self.config.high_overhead_key))
        return feats if which is None else feats[which.to(feats.device).long()]

    def _remember(self, batch: dict[str, Tensor]) -> None:
        c, ep = self.config, self._episode
        for key in {c.recent_key, c.high_overhead_key} | ({c.history_key} if c.use_history else set()):
            if key not in batch:
                raise KeyError(f"select_action needs {key!r} in the observation (got {sorted(batch)})")
        ep.high.append(self._net().encode_high(batch[c.high_overhead_key]))
        ep.recent = (ep.recent + [batch[c.recent_key]])[-c.n_recent:]
        if c.use_history:
            ep.history.append(batch[c.history_key])
        ep.frames += 1

    def _condition(self, net: CycleManipModel, high_feats: Tensor, inputs: dict) -> tuple[Tensor, Tensor]:
        """(head condition, f_lh) from encoded high-overhead frames and the rest of a training-layout batch."""
        c = self.config
        history = inputs.get(c.history_key) if c.use_history else None
        pad = inputs.get(pad_key(c.history_key)) if c.use_history else None
        return net.condition(high_feats, inputs[c.recent_key], history, pad, inputs.get("task"))

    def _episode_batch(self, tasks) -> tuple[Tensor, dict]:
        """The current decision's encoded high-overhead frames and the rest of its inputs in the training
        layout, from the remembered episode."""
        c, ep = self.config, self._episode
        idx = history_indices(ep.frames, c.n_high_frames, c.high_sampling)
        recent = [ep.recent[0]] * (c.n_recent - len(ep.recent)) + ep.recent
        high = torch.stack([ep.high[i] for i in idx], dim=1)
        out = {c.recent_key: torch.stack(recent, dim=1), "task": tasks}
        if c.use_history:
            hist = torch.stack(list(reversed(ep.history)), dim=1)  # most recent first
            out[c.history_key] = hist
            out[pad_key(c.history_key)] = torch.zeros(hist.shape[:2], dtype=torch.bool, device=hist.device)
        return high, out

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One (B, action_dim) action: a new chunk every n_action_steps calls, or with temporal ensembling a
        chunk every call, averaged with the earlier chunks' predictions for now."""
        c, net = self.config, self._net()
        self._remember(batch)
        self._last_tasks = batch.get("task")
        if self._ensemble is None and self._actions:
            return self._actions.popleft()
        high, inputs = self._episode_batch(batch.get("task"))
        cond, _ = self._condition(net, high, inputs)
        chunk = net.actions_from_model(net.predict_chunk(cond, noise), batch[c.recent_key])
        if self._ensemble is not None:
            return self._ensemble.update(chunk)
        self._actions.extend(chunk[:, : c.n_action_steps].transpose(0, 1))
        return self._actions.popleft()
