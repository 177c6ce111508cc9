"""Faster delta-timestamp queries for LeRobot's own dataset loader, with the same samples.

LeRobot 0.6.1 answers a delta query (`observation.state` at t-1 and t, the next `horizon` actions, ...) with
`hf_dataset[key][indices]` per key and sample. Each `hf_dataset[key]` builds an HF datasets Column, which
deep-copies the dataset's Features: measured on the cpu preset's state-only data, 8.6 ms per sample for stock
diffusion's queries, most of a training step (benchmarks/loader_bench.py, docs/benchmarks.md). `install()` replaces that one method of
LeRobot's DatasetReader with a gather from the non-video columns read once into memory (about 4 B per value:
20 MB for 115k frames of 14 + 16 + 14 values), 0.5 ms per sample, and returns exactly the tensors LeRobot's
path does (dtype, shape, values; tested).

The per-frame row (`hf_dataset[idx]`, every sample's first read) goes the same way: HF datasets formats it through
Python lists and LeRobot's transform makes one tensor per value, 2 ms per sample of the cpu_cloud preset's data
(128 x 6 cloud values per frame), 0.13 s of a 0.25 s training step at batch 64. The loaded HF dataset then answers
integer indices from the same in-memory columns (all numeric columns, about 4 B per value: 0.4 GB for the 122k
frames of a 128-point cloud dataset; a dataset whose columns would pass ROW_CACHE_MAX_BYTES stays on LeRobot's
path). Video keys and everything else stay LeRobot's.

Used by `cyclemanip bench` for every method's training (so that no method pays more for its loader than
another), and by hand as `python -m lerobot_cyclemanip.column_cache <lerobot-train arguments>`.
"""

from __future__ import annotations

import sys

import datasets
import numpy as np
import pyarrow as pa
import torch

from lerobot_policy_cyclemanip.history_store import column_to_numpy

_ORIGINAL = None
_ORIGINAL_GET_ITEM = None
ROW_CACHE_MAX_BYTES = 4 * 2**30  # per dataset; larger ones keep LeRobot's row path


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
                values = torch.tensor(column_to_numpy(table, key)).reshape(len(table), *one.shape[1:])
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


def _row_columns(hf: datasets.Dataset, first: dict) -> dict[str, torch.Tensor] | None:
    """Every column of `hf`, shaped and typed as LeRobot's row `first` holds it; None when one of them is not a
    dense numeric array or they would take more than ROW_CACHE_MAX_BYTES."""
    if not all(isinstance(v, torch.Tensor) for v in first.values()):
        return None
    table = hf.data.table
    if sum(table[k].nbytes for k in first) > ROW_CACHE_MAX_BYTES:
        return None
    if hf._indices is not None:  # an episode subset: its rows only
        table = table.take(hf._indices.column(0))
    columns = {}
    for key, like in first.items():
        try:
            dense = column_to_numpy(table.select([key]), key, dtype=None)  # own dtype: integers stay exact
            dense = np.require(dense, requirements="W")  # Arrow's buffers are read-only
            values = torch.from_numpy(dense).to(like.dtype)
            columns[key] = values.reshape(len(table), *like.shape)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, ValueError, RuntimeError, TypeError):
            return None
    return columns


class _RowsFromMemory(datasets.Dataset):
    """A loaded HF dataset whose integer rows come from `_cyclemanip_rows` (set by `_serve_rows`)."""

    def __getitem__(self, key):
        rows = self.__dict__.get("_cyclemanip_rows")
        if rows is not None and isinstance(key, (int, np.integer)):
            n = len(next(iter(rows.values())))
            if -n <= key < n:  # out of range: HF's own error
                return {k: v[key].clone() for k, v in rows.items()}  # a copy: callers may change it in place
        return super().__getitem__(key)


def _serve_rows(reader) -> None:
    hf = reader.hf_dataset
    if hf is None or type(hf) is not datasets.Dataset or len(hf) == 0:
        return  # not loaded, already served, or something else
    first = hf[0]
    rows = _row_columns(hf, first)
    checks = [0, len(hf) // 2, len(hf) - 1]  # the layout must give LeRobot's rows exactly
    if rows is None or not all(_same(hf[i], {k: v[i] for k, v in rows.items()}) for i in checks):
        return
    hf._cyclemanip_rows = rows
    hf.__class__ = _RowsFromMemory  # the same object (identity, attributes); only integer rows change


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]) for k in a)


def _get_item(self, idx) -> dict:
    _serve_rows(self)
    return _ORIGINAL_GET_ITEM(self, idx)


def install() -> None:
    """Replace LeRobot's DatasetReader._query_hf_dataset and route its row reads through memory, in this process
    (idempotent)."""
    global _ORIGINAL, _ORIGINAL_GET_ITEM
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is None:
        _ORIGINAL = DatasetReader._query_hf_dataset
        DatasetReader._query_hf_dataset = _query_hf_dataset
        _ORIGINAL_GET_ITEM = DatasetReader.get_item
        DatasetReader.get_item = _get_item


def uninstall() -> None:
    """Put LeRobot's own methods back (datasets already served keep their rows; they are the same rows)."""
    global _ORIGINAL, _ORIGINAL_GET_ITEM
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is not None:
        DatasetReader._query_hf_dataset = _ORIGINAL
        DatasetReader.get_item = _ORIGINAL_GET_ITEM
        _ORIGINAL = _ORIGINAL_GET_ITEM = None


def main() -> None:
    """`lerobot-train` with the column cache installed (the arguments are lerobot-train's)."""
    install()
    from lerobot.scripts.lerobot_train import main as lerobot_train

    sys.argv[0] = "lerobot-train"
    lerobot_train()


if __name__ == "__main__":
    main()
