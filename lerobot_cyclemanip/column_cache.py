"""Faster delta-timestamp queries for LeRobot's own dataset loader, with the same samples.

LeRobot 0.6.1 answers a delta query (`observation.state` at t-1 and t, the next `horizon` actions, ...) with
`hf_dataset[key][indices]` per key and sample. Each `hf_dataset[key]` builds an HF datasets Column, which
deep-copies the dataset's Features: measured on the cpu preset's state-only data, 8.6 ms per sample for stock
diffusion's queries, most of a training step (benchmarks/loader_bench.py, docs/benchmarks.md). `install()` replaces that one method of
LeRobot's DatasetReader with a gather from the non-video columns read once into memory (about 4 B per value:
20 MB for 115k frames of 14 + 16 + 14 values), 0.5 ms per sample, and returns exactly the tensors LeRobot's
path does (dtype, shape, values; tested). Video keys, the per-frame row and everything else stay LeRobot's.

Used by `cyclemanip bench` for every method's training (so that no method pays more for its loader than
another), and by hand as `python -m lerobot_cyclemanip.column_cache <lerobot-train arguments>`.
"""

from __future__ import annotations

import sys

import pyarrow as pa
import torch

from lerobot_policy_cyclemanip.history_store import _column_to_numpy

_ORIGINAL = None


def _columns(reader, key: str) -> torch.Tensor | None:
    """`key`'s whole column as one tensor shaped and typed as LeRobot's path returns rows; None when the
    column is not a dense numeric array (LeRobot's own path answers it then)."""
    cache = reader.__dict__.setdefault("_cyclemanip_column_cache", {})
    hf = reader.hf_dataset
    if cache.get("_dataset") is not hf:  # built per loaded hf_dataset (a reload starts afresh)
        cache.clear()
        cache["_dataset"] = hf
    if key not in cache:
        cache[key] = None
        one = torch.stack(hf[key][[0]])  # what LeRobot's transform makes of a row
        if one.dtype == torch.float32:  # the float features; anything else stays on LeRobot's path
            table = hf.data.table.select([key])  # this column only (an episode subset: its rows only)
            if hf._indices is not None:
                table = table.take(hf._indices.column(0))
            try:
                values = torch.tensor(_column_to_numpy(table, key)).reshape(len(table), *one.shape[1:])
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError, ValueError, RuntimeError):
                values = None  # not a dense array (ragged lists, strings): LeRobot's path answers
            if values is not None and torch.equal(values[:1], one):
                cache[key] = values
    return cache[key]


def _query_hf_dataset(self, query_indices: dict[str, list[int]]) -> dict:
    result, rest = {}, {}
    for key, q_idx in query_indices.items():
        if key in self._meta.video_keys:
            continue
        column = _columns(self, key)
        if column is None:
            rest[key] = q_idx
            continue
        rows = q_idx if self._absolute_to_relative_idx is None else [self._absolute_to_relative_idx[i] for i in q_idx]
        result[key] = column[rows]
    if rest:
        result.update(_ORIGINAL(self, rest))
    return result


def install() -> None:
    """Replace LeRobot's DatasetReader._query_hf_dataset in this process (idempotent)."""
    global _ORIGINAL
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is None:
        _ORIGINAL = DatasetReader._query_hf_dataset
        DatasetReader._query_hf_dataset = _query_hf_dataset


def uninstall() -> None:
    """Put LeRobot's own method back."""
    global _ORIGINAL
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is not None:
        DatasetReader._query_hf_dataset = _ORIGINAL
        _ORIGINAL = None


def main() -> None:
    """`lerobot-train` with the column cache installed (the arguments are lerobot-train's)."""
    install()
    from lerobot.scripts.lerobot_train import main as lerobot_train

    sys.argv[0] = "lerobot-train"
    lerobot_train()


if __name__ == "__main__":
    main()
