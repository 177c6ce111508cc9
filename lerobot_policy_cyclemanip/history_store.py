"""Per-sample history for training: what the policy saw up to a dataset frame, read from the dataset on disk.

LeRobot 0.6.1 asks a policy for history through one list of delta indices shared by every observation key,
fixed for all samples. CycleManip needs per-sample indices instead: ALL past low-dim frames back to the
sample's own episode start, and K high-overhead frames whose positions depend on how far into its episode
the sample is (`history_indices`). So the policy's preprocessor (processor_cyclemanip.CycleManipHistoryStep)
looks the history up here from each training sample's `index`, which LeRobot's batches keep.

The action chunk (the next `horizon` actions) comes from here too: LeRobot's loader answers a delta query
through HF datasets' per-column indexing, about 17 ms per sample and key on this CPU, which made the loader,
not the model, the cost of a training step; a numpy gather is microseconds.

The low-dim columns (and the point clouds, trimmed to the points and channels the policy uses) are read
once into memory with pyarrow: about 12 B/frame/dim, e.g. 60 MB for 20k frames of 256-point xyz clouds.
Image history is decoded from the dataset's videos on demand with LeRobot's own decoder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lerobot_cyclemanip.history_sampling import history_indices, progress_bins

CYCLE_COUNT = "cycle.count"  # cycles completed before the frame (cyclemanip generate / annotate)


def column_to_numpy(table: pa.Table, key: str, dtype=np.float32) -> np.ndarray:
    """A fixed-size-list or (nested) list column as a dense (rows, values) array, in `dtype` (None: the
    column's own, so that integers stay exact)."""
    col = table[key].combine_chunks()
    values = getattr(col, "storage", col)  # HF datasets' Array2D extension type wraps plain lists
    while pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type):
        values = values.flatten()
    dense = values.to_numpy(zero_copy_only=False)
    if dtype is not None:
        dense = dense.astype(dtype, copy=False)
    return dense.reshape(len(col), -1)


class EpisodeHistoryStore:
    """Columns of one LeRobotDataset (v3) in memory, indexed by the global frame `index`."""

    def __init__(self, root: str | Path, history_key: str, recent_key: str, high_key: str | None,
                 num_points: int = 1024, point_channels: int = 3, action_key: str | None = None,
                 high_is_lowdim: bool = False, cycle_counts: bool = False):
        self.root = Path(root)
        files = sorted((self.root / "data").glob("*/*.parquet"))
        if not files:
            raise FileNotFoundError(
                f"the cyclemanip policy reads its training history from the dataset at {self.root}, but there "
                "is no data/*/*.parquet there. Was the dataset moved? Train with --dataset.root pointing at it "
                "(or, when resuming, fix `dataset_root` in the checkpoint's policy_preprocessor.json).")
        keys = [k for k in dict.fromkeys([history_key, recent_key, high_key, action_key]) if k]
        schema = pq.read_schema(files[0])
        missing = [k for k in keys if k not in schema.names]
        if missing:
            raise KeyError(f"dataset {self.root} has no column(s) {missing}; it has {schema.names}")
        labels = [CYCLE_COUNT] if cycle_counts else []
        if cycle_counts and CYCLE_COUNT not in schema.names:
            raise KeyError(f"--policy.progress_target=cycles trains the progress head on the dataset's per-frame "
                           f"{CYCLE_COUNT!r}, which {self.root} does not have: label it with `cyclemanip annotate` "
                           "(datasets from `cyclemanip generate` have it), or train with progress_target=episode")
        table = pa.concat_tables([pq.read_table(f, columns=["index", "episode_index", "frame_index", *keys, *labels])
                                  for f in files])
        index = table["index"].to_numpy()
        order = np.argsort(index, kind="stable")
        if not np.array_equal(index[order], np.arange(len(index))):
            raise ValueError(f"dataset {self.root}: frame indices are not 0..{len(index) - 1}")
        self.frame_index = table["frame_index"].to_numpy()[order]
        episode = table["episode_index"].to_numpy()[order]
        self.episode_start = np.arange(len(index)) - self.frame_index
        _, inverse, counts = np.unique(episode, return_inverse=True, return_counts=True)
        self.episode_length = counts[inverse]
        self.cycle_count = None
        if cycle_counts:  # the column's own integers, not through float32
            self.cycle_count = column_to_numpy(table, CYCLE_COUNT, dtype=None)[order, 0].astype(np.int64)
        lowdim = (history_key, recent_key, action_key) + ((high_key,) if high_is_lowdim else ())
        self.columns = {k: column_to_numpy(table, k)[order] for k in lowdim if k}
        self.history_key, self.recent_key, self.action_key = history_key, recent_key, action_key
        self.points = None
        if high_key is not None and not high_is_lowdim:  # a point-cloud column; images come from VideoHistory
            flat = column_to_numpy(table, high_key)[order]
            channels_stored = 6 if flat.shape[1] % 6 == 0 else 3
            cloud = flat.reshape(len(flat), -1, channels_stored)
            self.points = np.ascontiguousarray(cloud[:, :num_points, :point_channels])

    def __len__(self) -> int:
        return len(self.frame_index)

    def check(self, index: np.ndarray) -> None:
        if index.min() < 0 or index.max() >= len(self):
            raise IndexError(f"sample index {int(index.max())} is outside the dataset at {self.root} "
                             f"({len(self)} frames): the preprocessor is reading a different dataset than the "
                             "one being trained on")

    def dense_history(self, index: np.ndarray, max_len: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, L, D) low-dim frames, most recent first, back to each sample's episode start (at most
        max_len), zero-padded; and the (B, L) pad mask (True = padding). L = the longest in the batch."""
        n = np.minimum(self.frame_index[index] + 1, max_len)
        lag = np.arange(int(n.max()))
        valid = lag[None, :] < n[:, None]
        rows = np.where(valid, index[:, None] - lag[None, :], index[:, None])
        out = self.columns[self.history_key][rows]
        out[~valid] = 0.0
        return out, ~valid

    def recent(self, index: np.ndarray, n_recent: int) -> np.ndarray:
        """(B, R, D) the last R frames of `recent_key`, oldest first; before the episode start the first
        frame repeats (as LeRobot pads its delta frames)."""
        offsets = np.arange(-(n_recent - 1), 1)
        rows = np.maximum(index[:, None] + offsets[None, :], self.episode_start[index][:, None])
        return self.columns[self.recent_key][rows]

    def action_chunk(self, index: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, H, A) the actions at frames t..t+H-1 and the (B, H) pad mask; past the episode end the last
        action repeats and is marked as padding, as LeRobot pads its delta frames."""
        ahead = index[:, None] + np.arange(horizon)[None, :]
        last = (self.episode_start[index] + self.episode_length[index] - 1)[:, None]
        return self.columns[self.action_key][np.minimum(ahead, last)], ahead > last

    def high_rows(self, index: np.ndarray, k: int, strategy: str) -> np.ndarray:
        """(B, K) global rows of the high-overhead frames each sample's policy would look at."""
        t = self.frame_index[index] + 1
        rel = np.stack([history_indices(int(ti), k, strategy) for ti in t])
        return self.episode_start[index][:, None] + rel

    def progress(self, index: np.ndarray, n_bins: int, target: str = "episode") -> np.ndarray:
        """The progress head's classes (CycleManipConfig.progress_target)."""
        if target == "cycles":
            if self.cycle_count is None:
                raise ValueError("this store was built without cycle counts (cycle_counts=True)")
            return np.clip(self.cycle_count[index], 0, n_bins - 1)
        return progress_bins(self.frame_index[index], self.episode_length[index], n_bins)


class VideoHistory:
    """Decode the high-overhead image frames (global rows) of a LeRobotDataset's video key on demand."""

    def __init__(self, root: str | Path, repo_id: str, key: str):
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

        self.root, self.key = Path(root), key
        self.meta = LeRobotDatasetMetadata(repo_id, root=self.root)
        if key not in self.meta.video_keys:
            raise KeyError(f"{key!r} is not a video of the dataset at {root} (videos: {self.meta.video_keys})")

    def frames(self, rows: np.ndarray, store: EpisodeHistoryStore):
        import torch
        from lerobot.datasets.video_utils import decode_video_frames

        out = []
        for sample_rows in rows:
            start = int(store.episode_start[sample_rows[0]])
            ep = self._episode_of(start)
            info = self.meta.episodes[ep]
            unique, where = np.unique(sample_rows, return_inverse=True)  # early on, frames repeat
            ts = [float(info[f"videos/{self.key}/from_timestamp"]) + (int(r) - start) / self.meta.fps
                  for r in unique]
            # pyav, not torchcodec: this runs in the training process while DataLoader workers may hold
            # torchcodec decoders of the same files.
            frames = decode_video_frames(self.root / self.meta.get_video_file_path(ep, self.key), ts,
                                         1e-4, "pyav")
            out.append(frames[torch.as_tensor(where)])
        return torch.stack(out)

    def _episode_of(self, start_row: int) -> int:
        starts = np.asarray(self.meta.episodes["dataset_from_index"])
        return int(np.searchsorted(starts, start_row, side="right") - 1)


def _sorted_columns(root: str | Path, keys: list[str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Columns `keys` of a dataset on disk, in frame-index order, and each frame's episode index."""
    files = sorted((Path(root) / "data").glob("*/*.parquet"))
    table = pa.concat_tables([pq.read_table(f, columns=["index", "episode_index", *keys]) for f in files])
    order = np.argsort(table["index"].to_numpy(), kind="stable")
    return {k: column_to_numpy(table, k)[order] for k in keys}, table["episode_index"].to_numpy()[order]


def relative_action_stats(root: str | Path, state_key: str, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Per (chunk offset k, joint) mean and std of a[t+k] - q[t] over the dataset, with the episode's last
    action repeated past its end (as the training chunks are padded): the scale of relative-action targets.
    A std of ~0 (a joint that never moves at that offset) is floored so that the target stays finite."""
    cols, episode = _sorted_columns(root, [state_key, "action"])
    q, a = cols[state_key], cols["action"]
    if q.shape[1] != a.shape[1]:
        raise ValueError(f"relative actions need {state_key!r} ({q.shape[1]} values) and 'action' ({a.shape[1]}) "
                         "to have the same size")
    last = np.searchsorted(episode, episode, side="right") - 1  # each frame's episode end (episodes are sorted)
    t = np.arange(len(a))
    rel = np.stack([a[np.minimum(t + k, last)] - q for k in range(horizon)], axis=1)  # (T, H, A)
    return rel.mean(0).astype(np.float32), np.maximum(rel.std(0), 1e-3).astype(np.float32)


def pose_difference_std(root: str | Path, key: str) -> np.ndarray:
    """Per-dimension std of frame-to-frame differences of `key` within episodes: the scale the dense history
    encoder divides by (raw differences are 1e-3..1e-2 m; notes/learning-prototype.md §7.5)."""
    files = sorted((Path(root) / "data").glob("*/*.parquet"))
    table = pa.concat_tables([pq.read_table(f, columns=["index", "frame_index", key]) for f in files])
    order = np.argsort(table["index"].to_numpy(), kind="stable")
    values = column_to_numpy(table, key)[order]
    same_episode = table["frame_index"].to_numpy()[order][1:] > 0
    diffs = np.diff(values, axis=0)[same_episode]
    if len(diffs) == 0:
        return np.ones(values.shape[1], dtype=np.float32)
    return np.maximum(diffs.std(axis=0), 1e-6).astype(np.float32)
