"""Cost-aware sampling of the high-overhead history frames (CycleManip §3, "Effective Historical
Perception"): which K past frames of an episode a policy looks at, when it has seen t frames; plus
the two label/feature helpers of the same section (`progress_bins`, `pose_differences`).

    history_indices(t, k=6, strategy="binary")   -> k frame indices in [0, t), relative to episode start

Strategies:

* "binary" (the paper's): the first half (k // 2) is right-sided binary sampling of [0, t): frame 0,
  then repeatedly the midpoint of what is left to the right (0, (t-1)//2, ...), so the samples reach
  back to the episode's start however long it is; the second half is exponential back from the current
  frame c = t - 1: c - (2^j - 1) for j = 0, 1, 2 (c, c-1, c-3), i.e. the frames "t - 2^j" of the
  paper with t counted in frames. Each half is ascending; the halves are concatenated, not merged.
* "uniform": k indices evenly spread over [0, t) (ablation).
* "recent": the last k frames (the short-window baseline; DP3's obs window).

Edge cases (t < k), written down because the policy meets them at every episode start:
* binary: when the remaining interval is no longer than the remaining slots, the whole interval is
  taken and the rest padded with the current frame; short offsets whose 2^j >= t are dropped and
  replaced by the smallest unused offsets, then by offset 0. So t = 1 gives all zeros, and
  t = 2 gives [0, 0, 1, 0, 1, 1].
* uniform: indices repeat (t = 2, k = 6 -> [0, 0, 0, 1, 1, 1]).
* recent: the valid frames, then the current frame repeated (t = 3 -> [0, 1, 2, 2, 2, 2]).

The "binary" outputs match the authors' `long_short_sample_indices` exactly (notes/reference-
implementation.md §4.3; tests/test_history_sampling.py checks their published table), e.g.
t = 8 -> [0, 3, 5, 4, 6, 7], t = 100 -> [0, 49, 74, 96, 98, 99].
"""

from __future__ import annotations

import numpy as np

STRATEGIES = ("binary", "uniform", "recent")


def _binary_long(t: int, n: int) -> list[int]:
    """Right-sided binary sampling of [0, t) into n slots: 0, then midpoints toward the present."""
    right = t - 1
    out = [0]
    left = 0
    while len(out) < n:
        slots = n - len(out)
        if right - left + 1 <= slots:
            out += list(range(left, right + 1))
            out += [right] * (n - len(out))
            break
        mid = left + (right - left) // 2
        out.append(mid)
        left = mid + 1
    return out[:n]


def _exponential_short(t: int, n: int) -> list[int]:
    """The current frame and frames 2^j - 1 back from it; unreachable offsets fall back as documented."""
    current = t - 1
    offsets = [2**j - 1 for j in range(n) if 2**j < t]
    for o in range(t):  # too few: the smallest unused offsets
        if len(offsets) >= n:
            break
        if o not in offsets:
            offsets.append(o)
    offsets += [0] * (n - len(offsets))  # still too few (t < n): the current frame again
    return sorted(current - o for o in offsets)


def history_indices(t: int, k: int = 6, strategy: str = "binary") -> np.ndarray:
    """Indices (relative to the episode start) of the k high-overhead frames to use after t frames."""
    if t < 1:
        raise ValueError(f"need at least one frame of history, got t={t}")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if strategy == "binary":
        n_long = k // 2
        idx = (_binary_long(t, n_long) if n_long else []) + _exponential_short(t, k - n_long)
    elif strategy == "uniform":
        # Evenly from the start to the current frame (a single sample is the current frame).
        idx = np.floor(np.linspace(0 if k > 1 else t - 1, t - 1, k) + 1e-9).astype(int).tolist()
    elif strategy == "recent":
        idx = [max(0, min(t - 1, t - k + i)) for i in range(k)]
        if t < k:
            idx = list(range(t)) + [t - 1] * (k - t)
    else:
        raise ValueError(f"unknown history strategy {strategy!r}; choose one of {STRATEGIES}")
    return np.asarray(idx, dtype=np.int64)


def progress_bins(frame_index, episode_length, n_bins: int = 10) -> np.ndarray:
    """Progress class of frames for the auxiliary head: floor(n_bins * (c + 1) / T), clamped to
    [0, n_bins - 1], for frame c of an episode of T frames (the per-frame progress the paper describes;
    notes/reference-implementation.md §4.5 recommends exactly this over the authors' per-episode
    `loop_now` artefact)."""
    c = np.asarray(frame_index, dtype=np.int64)
    length = np.asarray(episode_length, dtype=np.int64)
    if np.any(length < 1) or np.any(c < 0) or np.any(c >= length):
        raise ValueError("need 0 <= frame_index < episode_length")
    return np.minimum(n_bins * (c + 1) // length, n_bins - 1)


def pose_differences(poses: np.ndarray) -> np.ndarray:
    """First-order differences of a (T, D) low-dim history with a zero row first (same length T):
    what the low-overhead history encoder sees, so that it is invariant to where the episode started."""
    poses = np.asarray(poses, dtype=np.float32)
    if poses.ndim != 2 or len(poses) == 0:
        raise ValueError(f"need a (T, D) history with T >= 1, got shape {poses.shape}")
    return np.concatenate([np.zeros_like(poses[:1]), np.diff(poses, axis=0)], axis=0)
