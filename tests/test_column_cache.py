"""The column cache (lerobot_cyclemanip/column_cache.py) gives LeRobot's own samples: every key, dtype and value
of LeRobotDataset items with delta timestamps (padding at both episode ends included), for the whole dataset
and for an episode subset, and the per-frame rows of a dataset with clouds and video; and
`python -m lerobot_cyclemanip.column_cache` is lerobot-train with it."""

import sys
from pathlib import Path

import pytest
import torch
from conftest import CLOUD_REPO, STATE_REPO, run

BIN = Path(sys.executable).parent
REPO = STATE_REPO


@pytest.fixture(scope="module")
def dataset(state_dataset):
    return state_dataset.root


def _items(root, episodes, indices, cached):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_cyclemanip import column_cache

    fps = 20
    delta = {"observation.state": [-2 / fps, -1 / fps, 0], "observation.environment_state": [-1 / fps, 0],
             "action": [i / fps for i in range(-1, 9)]}
    ds = LeRobotDataset(REPO, root=root, delta_timestamps=delta, episodes=episodes)
    assert ds.meta.fps == fps
    if cached:
        column_cache.install()
    try:
        return [ds[i] for i in indices(len(ds))], ds
    finally:
        column_cache.uninstall()


def assert_same_items(stock, cached):
    """Every key, dtype, shape and value of LeRobot's items, in the cache's."""
    for a, b in zip(stock, cached, strict=True):
        assert a.keys() == b.keys()
        for key, value in a.items():
            if isinstance(value, torch.Tensor):
                assert value.dtype == b[key].dtype and value.shape == b[key].shape, key
                assert torch.equal(value, b[key]), key
            else:
                assert value == b[key], key


@pytest.mark.parametrize("episodes", [None, [0, 2]])
def test_cached_queries_return_lerobots_samples(dataset, episodes):
    def indices(n):  # both ends of the (selected) data, where the queries pad, and the middle
        return [0, 1, 2, n // 2, n - 3, n - 2, n - 1]

    stock, _ = _items(dataset, episodes, indices, cached=False)
    cached, ds = _items(dataset, episodes, indices, cached=True)
    assert sorted(k for k, v in ds.reader._cyclemanip_column_cache.items() if v is not None and k != "_dataset") == [
        "action", "observation.environment_state", "observation.state"]  # the cache answered every query
    assert type(ds.reader.hf_dataset).__name__ == "_RowsFromMemory"  # ... and every row
    assert_same_items(stock, cached)
    assert any(bool(item["action_is_pad"].any()) for item in stock)  # the ends really were padded
    assert stock[0]["observation.state"].shape == (3, 14)


def test_rows_of_a_cloud_and_video_dataset_are_lerobots(cloud_dataset):
    """No delta queries: each item is the per-frame row (a 256 x 6 cloud, ints, floats) plus the decoded video."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_cyclemanip import column_cache

    ds = LeRobotDataset(CLOUD_REPO, root=cloud_dataset.root)
    n = len(ds)
    indices = [0, 1, n // 3, n - 1, -1]
    stock = [ds[i if i >= 0 else n + i] for i in indices]
    column_cache.install()
    try:
        cached = [ds[i if i >= 0 else n + i] for i in indices]
        assert type(ds.reader.hf_dataset).__name__ == "_RowsFromMemory"
        changed = ds[0]["observation.point_cloud"]
        changed += 1.0  # a caller changing its sample in place ...
        again = ds[0]
    finally:
        column_cache.uninstall()
    assert torch.equal(again["observation.point_cloud"], stock[0]["observation.point_cloud"])  # ... not the cache
    assert stock[0]["observation.point_cloud"].shape == (256, 6) and "observation.images.head" in stock[0]
    assert_same_items(stock, cached)
    with pytest.raises(IndexError):
        ds.reader.hf_dataset[n]  # past the end: HF's own error, as without the cache


def test_uninstall_restores_lerobots_method():
    from lerobot.datasets.dataset_reader import DatasetReader

    from lerobot_cyclemanip import column_cache

    original, row = DatasetReader._query_hf_dataset, DatasetReader.get_item
    column_cache.install()
    column_cache.install()  # idempotent
    assert DatasetReader._query_hf_dataset is not original and DatasetReader.get_item is not row
    column_cache.uninstall()
    assert DatasetReader._query_hf_dataset is original and DatasetReader.get_item is row


def test_lerobot_train_through_the_cache_trains_stock_diffusion(dataset, tmp_path):
    out = tmp_path / "diffusion"
    proc = run(sys.executable, "-m", "lerobot_cyclemanip.column_cache", "--policy.type=diffusion",
               "--policy.down_dims=[16,32]", "--policy.n_obs_steps=2", "--policy.horizon=8",
               "--policy.n_action_steps=4", "--policy.push_to_hub=false", "--policy.device=cpu",
               f"--dataset.repo_id={REPO}", f"--dataset.root={dataset}", f"--output_dir={out}", "--batch_size=4",
               "--steps=3", "--save_freq=3", "--log_freq=1", "--num_workers=0")
    assert "step:3" in proc.stdout + proc.stderr
    assert (out / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors").exists()
