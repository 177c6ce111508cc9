"""Observation encoders of the cyclemanip policy (paper §3; sizes from notes/reference-implementation.md §4.4).

* `PointCloudEncoder`: DP3's encoder: a shared per-point MLP 3 -> 64 -> 128 -> 256 (LayerNorm + ReLU after
  each layer), max-pooled over points, then Linear -> out + LayerNorm. One feature per sampled frame.
  The widths and the per-point LayerNorm are options (`point_mlp_dims`, `point_norm`).
* `DenseHistoryEncoder`: ALL past low-dim differences, most recent first, cut into tokens of `patch` frames
  by a strided Conv1d, a CLS token and learned positional embeddings (position = lag), a small Transformer
  encoder; the global feature is read at CLS. A token counts when it holds at least one real frame, so even
  the first frames of an episode contribute (the authors' mask drops up to 4 of the oldest frames and all of
  a history shorter than 5).
* `LowDimFrameEncoder`: a per-frame MLP for a 1-D high-overhead key (the simulator's object state): the
  CPU-scale stand-in for the point cloud, one feature per sampled frame like the cloud encoder.
* `RecentStateEncoder`: a per-frame MLP on the last few frames, max- plus mean-pooled: the local feature.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def _mlp_ln(dims: list[int], norm: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), *([nn.LayerNorm(b)] if norm else []), nn.ReLU()]
    return nn.Sequential(*layers)


class PointCloudEncoder(nn.Module):
    """DP3's encoder by default; `widths` and `norm` make it cheaper (the cpu_cloud preset: 32-64-128 without the
    per-point LayerNorm, which was half of the encoder's time at batch 64 on one core)."""

    def __init__(self, in_channels: int = 3, out_dim: int = 128, widths: tuple[int, ...] = (64, 128, 256),
                 norm: bool = True):
        super().__init__()
        self.point_mlp = _mlp_ln([in_channels, *widths], norm)
        self.out = nn.Sequential(nn.Linear(widths[-1], out_dim), nn.LayerNorm(out_dim))
        self.out_dim = out_dim
        self.norm = norm

    def forward(self, points: Tensor) -> Tensor:
        """(..., N, C) points (already normalised) -> (..., out_dim)."""
        if self.norm or not torch.is_grad_enabled():
            # max, not amax: the same values and (past the ReLU) the same gradients, and its backward is a
            # scatter to the arg-max instead of amax's full-size comparison mask
            return self.out(self.point_mlp(points).max(dim=-2).values)
        return self.out(self._pooled_with_sparse_backward(points))

    def _pooled_with_sparse_backward(self, points: Tensor) -> Tensor:
        """max over points of ReLU(last layer), computed for training so that only the points the max picks enter
        the graph of the last (widest) layer: its output over every point is taken without autograd to find
        each channel's arg-max point, then recomputed with autograd for that point alone. Without a LayerNorm
        ReLU and max commute (ReLU is monotonic), so the value is the max's, and so is the gradient: max's own
        backward sends each channel's gradient to its arg-max point only. It skips the last layer's full-size
        weight and input gradients, the zero-filled (..., N, width) gradient of max and the ReLU over every
        point: that layer holds most of the encoder's multiply-adds (64 x 128 of 3-32-64-128)."""
        *body, last, _ = self.point_mlp  # Linear, ReLU, ..., Linear, ReLU (no LayerNorm)
        h = points
        for layer in body:
            h = layer(h)
        lead, (n, d) = h.shape[:-2], h.shape[-2:]
        with torch.no_grad():
            pick = last(h).max(dim=-2).indices  # (..., width): each channel's arg-max point
            clouds = torch.arange(pick[..., 0].numel(), device=h.device).reshape(*lead, 1)
            rows = (clouds * n + pick).reshape(-1)
        # whole rows of the flattened input (a gather of contiguous d-vectors, and its backward an index_add)
        picked = h.reshape(-1, d)[rows].reshape(*pick.shape, d)  # (..., width, d)
        return torch.relu((picked * last.weight).sum(-1) + last.bias)


class LowDimFrameEncoder(nn.Module):
    def __init__(self, in_dim: int, out_dim: int = 64, hidden: int = 128):
        super().__init__()
        self.mlp = nn.Sequential(*_mlp_ln([in_dim, hidden]), nn.Linear(hidden, out_dim), nn.LayerNorm(out_dim))
        self.out_dim = out_dim

    def forward(self, x: Tensor) -> Tensor:
        """(..., D) standardised vectors -> (..., out_dim)."""
        return self.mlp(x)


class RegressionHead(nn.Module):
    """A deterministic chunk head: condition -> MLP -> (horizon, action_dim), trained with MSE (the CPU-scale
    alternative to the diffusion UNet: one forward pass per chunk instead of 10 denoising steps)."""

    def __init__(self, cond_dim: int, horizon: int, action_dim: int, hidden: int = 512):
        super().__init__()
        self.horizon, self.action_dim = horizon, action_dim
        self.mlp = nn.Sequential(nn.Linear(cond_dim, hidden), nn.Mish(), nn.Linear(hidden, hidden), nn.Mish(),
                                 nn.Linear(hidden, horizon * action_dim))

    def forward(self, cond: Tensor) -> Tensor:
        return self.mlp(cond).reshape(-1, self.horizon, self.action_dim)


class DenseHistoryEncoder(nn.Module):
    def __init__(self, in_dim: int, out_dim: int = 128, d_model: int = 64, n_layers: int = 2, n_heads: int = 4,
                 ff_dim: int = 256, dropout: float = 0.1, patch: int = 5, max_frames: int = 1024):
        super().__init__()
        self.patch = patch
        self.max_tokens = -(-max_frames // patch)
        self.tokenize = nn.Conv1d(in_dim, d_model, kernel_size=patch, stride=patch)
        self.token_norm = nn.LayerNorm(d_model)
        self.cls = nn.Parameter(torch.zeros(1, 1, d_model))
        self.pos = nn.Parameter(torch.randn(1, self.max_tokens + 1, d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(d_model, n_heads, ff_dim, dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)
        self.out = nn.Sequential(nn.LayerNorm(d_model), nn.Linear(d_model, out_dim))
        self.out_dim = out_dim

    def forward(self, diffs: Tensor, pad: Tensor) -> Tensor:
        """diffs (B, L, D), most recent first, zero where padded; pad (B, L) True = no frame."""
        b, length, _ = diffs.shape
        n_tok = min(-(-length // self.patch), self.max_tokens)
        length_used = n_tok * self.patch
        if length_used > length:  # pad the oldest end to whole tokens
            diffs = nn.functional.pad(diffs, (0, 0, 0, length_used - length))
            pad = nn.functional.pad(pad, (0, length_used - length), value=True)
        diffs, pad = diffs[:, :length_used], pad[:, :length_used]
        tokens = self.token_norm(self.tokenize(diffs.transpose(1, 2)).transpose(1, 2))  # (B, n_tok, d)
        token_pad = pad.reshape(b, n_tok, self.patch).all(dim=-1)
        x = torch.cat([self.cls.expand(b, -1, -1), tokens], dim=1) + self.pos[:, : n_tok + 1]
        key_pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=pad.device), token_pad], dim=1)
        x = self.transformer(x, src_key_padding_mask=key_pad)
        return self.out(x[:, 0])


class RecentStateEncoder(nn.Module):
    def __init__(self, in_dim: int, out_dim: int = 64):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(in_dim, out_dim), nn.ReLU(), nn.Linear(out_dim, out_dim))
        self.out_dim = out_dim

    def forward(self, recent: Tensor) -> Tensor:
        """(B, R, D) -> (B, out_dim)."""
        h = self.mlp(recent)
        return h.amax(dim=1) + h.mean(dim=1)


def pose_differences_recent_first(history: Tensor, pad: Tensor) -> Tensor:
    """First-order differences of a most-recent-first history: d[j] = h[j] - h[j + 1], and 0 at each
    sample's oldest real frame (the torch twin of `lerobot_cyclemanip.history_sampling.pose_differences`)."""
    older = torch.cat([history[:, 1:], history[:, -1:]], dim=1)
    older_valid = torch.cat([~pad[:, 1:], torch.zeros_like(pad[:, :1])], dim=1)
    d = (history - older) * older_valid.unsqueeze(-1)
    return d * (~pad).unsqueeze(-1)

