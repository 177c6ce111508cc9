"""`cyclemanip generate --shard I/K` and `cyclemanip merge`, end to end through the real CLI: the merged
shards equal the dataset the same command writes whole, field by field, and bad shards are refused
without writing anything."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

BIN = Path(sys.executable).parent
REPO = "local/shard_test"
# 7 episodes: K = 2 gives shards of 4 and 3 episodes (K = 3's shard 1/3: episodes 1 and 4); half of them noisy.
STATE = ["--task", "bottle_shaking", "--episodes", 7, "--cycles", "1-3", "--state-only", "--noise", 0.02,
         "--noise-fraction", 0.5, "--repo-id", REPO, "--workers", 1]
VISION = ["--task", "bottle_shaking", "--episodes", 3, "--cycles", "1-2", "--image-size", 32, "--n-points", 64,
          "--repo-id", REPO, "--workers", 1]


def cli(*args, check=True, timeout=1800):
    proc = subprocess.run([str(BIN / "cyclemanip"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"cyclemanip {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def generate_whole_and_shards(base: Path, common: list, counts: tuple[int, ...]) -> dict:
    """The whole run at base/whole and, for each K in counts, its K shards at base/k{K}_{I}."""
    cli("generate", *common, "--root", base / "whole")
    out = {"whole": base / "whole"}
    for k in counts:
        out[k] = [base / f"k{k}_{i}" for i in range(k)]
        for i, root in enumerate(out[k]):
            cli("generate", *common, "--root", root, "--shard", f"{i}/{k}")  # --shard last: see the card test
    return out


def read_dir(root: Path, sub: str) -> pa.Table:
    return pa.concat_tables([pq.read_table(f) for f in sorted((root / sub).glob("chunk-*/file-*.parquet"))])


def meta_json(root: Path, name: str) -> dict:
    return json.loads((root / "meta" / name).read_text())


def assert_same_dataset(whole: Path, merged: Path, vision: bool = False) -> None:
    """Everything the merge promises equal to the whole run (merge.py: merge_shards)."""
    assert not merged.with_name(merged.name + ".partial").exists()
    assert meta_json(merged, "info.json") == meta_json(whole, "info.json")  # totals, features, video info

    # every frame of every column (2-D point cloud included), renumbered index/episode_index/task_index too
    data_w, data_m = read_dir(whole, "data"), read_dir(merged, "data")
    assert data_m.schema.equals(data_w.schema, check_metadata=True)
    assert data_m.equals(data_w)
    tasks_w, tasks_m = (pd.read_parquet(root / "meta" / "tasks.parquet") for root in (whole, merged))
    assert tasks_m.equals(tasks_w)

    # episode metadata: lengths, tasks, frame ranges, data files, every per-episode statistic; the videos
    # are concatenated in shard order, so their file offsets differ (their frames are compared below)
    eps_w, eps_m = read_dir(whole, "meta/episodes"), read_dir(merged, "meta/episodes")
    assert eps_m.column_names == eps_w.column_names
    for col in eps_w.column_names:
        if not col.startswith("videos/"):
            assert eps_m.column(col).to_pylist() == eps_w.column(col).to_pylist(), col
    assert eps_m.column("episode_index").to_pylist() == list(range(eps_w.num_rows))

    # The merge repeats recording's running aggregation (one episode at a time, in order of i) on the
    # same per-episode statistics, so stats.json is equal bit for bit: no tolerance needed.
    assert meta_json(merged, "stats.json") == meta_json(whole, "stats.json")

    rec_w, rec_m = meta_json(whole, "cyclemanip.json"), meta_json(merged, "cyclemanip.json")
    assert "shard" not in rec_m["plan"] and rec_m["plan"] == rec_w["plan"]
    assert rec_m["episodes"] == rec_w["episodes"]
    assert [e["episode_index"] for e in rec_m["episodes"]] == list(range(len(rec_w["episodes"])))
    assert rec_m["command"] == rec_w["command"].replace(str(whole), str(merged))
    assert rec_m["seconds"] is None and rec_m["workers"] is None  # no single run's time
    assert [m["shard"][0] for m in rec_m["merged_from"]] == list(range(len(rec_m["merged_from"])))
    same = {k for k in rec_w if k not in ("command", "seconds", "workers")}
    assert {k: rec_m[k] for k in same} == {k: rec_w[k] for k in same}

    # the card, regenerated from the merged record: equal but for the --root in the command it quotes
    assert (merged / "README.md").read_text() == (whole / "README.md").read_text().replace(str(whole), str(merged))

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds_w, ds_m = LeRobotDataset(REPO, root=whole), LeRobotDataset(REPO, root=merged)
    assert len(ds_m) == len(ds_w) and ds_m.meta.total_episodes == ds_w.meta.total_episodes
    starts = [int(x) for x in ds_w.meta.episodes["dataset_from_index"]]
    ends = [int(x) for x in ds_w.meta.episodes["dataset_to_index"]]
    frames = sorted({f for s, e in zip(starts, ends) for f in (s, (s + e) // 2, e - 1)})
    for f in frames:  # decoded through LeRobot: video frames (when there are any) and every other column
        a, b = ds_w[f], ds_m[f]
        assert a.keys() == b.keys()
        for key in a:
            if hasattr(a[key], "shape"):
                assert (a[key] == b[key]).all(), (f, key)
            else:
                assert a[key] == b[key], (f, key)
        if vision:
            assert tuple(b["observation.images.head"].shape) == (3, 32, 32)
            assert tuple(b["observation.point_cloud"].shape) == (64, 6)


@pytest.fixture(scope="module")
def state(tmp_path_factory):
    base = tmp_path_factory.mktemp("state")
    runs = generate_whole_and_shards(base, STATE, (2,))
    # one shard of another split, for the refusals (a whole K = 3 split would add two more generations)
    runs["1/3"] = base / "k3_1"
    cli("generate", *STATE, "--root", runs["1/3"], "--shard", "1/3")
    return runs


def test_a_shard_holds_every_kth_episode_of_the_whole_run(state):
    whole = meta_json(state["whole"], "cyclemanip.json")
    for k, shards in ((2, enumerate(state[2])), (3, [(1, state["1/3"])])):
        for i, root in shards:
            rec = meta_json(root, "cyclemanip.json")
            assert rec["plan"]["shard"] == [i, k]
            assert {key: v for key, v in rec["plan"].items() if key != "shard"} == whole["plan"]
            # each episode with its index i in the whole dataset, and as the whole run recorded it
            assert [e["episode_index"] for e in rec["episodes"]] == list(range(i, 7, k))
            assert rec["episodes"] == whole["episodes"][i::k]
            assert meta_json(root, "info.json")["total_episodes"] == len(range(i, 7, k))
            assert f"--shard {i}/{k}" in rec["command"]


def test_merged_shards_equal_the_whole_run(state, tmp_path):
    merged = tmp_path / "merged"
    proc = cli("merge", "--root", merged, "--repo-id", REPO, *reversed(state[2]))  # any order
    assert f"merged 2 shards into {merged}" in proc.stdout
    assert "bottle_shaking: 7 episodes" in proc.stdout and "evaluator agreement 100.0%" in proc.stdout
    assert_same_dataset(state["whole"], merged)


def test_merge_refuses_what_is_not_one_split_of_one_dataset(state, tmp_path):
    out = tmp_path / "out"
    k2, k3_1 = state[2], state["1/3"]
    other = tmp_path / "other_episodes"  # --episodes 3 instead of 7: one episode (i = 1)
    cli("generate", *[3 if a == 7 else a for a in STATE], "--root", other, "--shard", "1/2")

    def refused(*shards, overwrite=False):
        p = cli("merge", "--root", out, "--repo-id", REPO, *shards, *(["--overwrite"] if overwrite else []),
                check=False)
        assert p.returncode != 0, p.stdout
        assert not out.exists() and not out.with_name("out.partial").exists()  # nothing written
        return p.stderr

    err = refused(k2[0], other)
    assert "different settings" in err and "--episodes is 7" in err and "but 3 in" in err and str(other) in err
    err = refused(k2[0])
    assert "shard 1/2 missing" in err and "given: 0/2" in err
    err = refused(k3_1)
    assert "shards 0/3, 2/3 missing" in err
    err = refused(k2[0], k2[1], k2[0], overwrite=True)
    assert "shard 0/2 is given twice" in err
    err = refused(k2[0], k3_1)
    assert "different splits" in err and "0/2" in err and "1/3" in err
    err = refused(state["whole"], k2[1])
    assert f"{state['whole']} is not a shard" in err and "without --shard" in err
    err = refused(tmp_path / "nowhere", k2[1])
    assert "no meta/cyclemanip.json" in err

    out.mkdir()  # an existing --root is kept unless --overwrite
    (out / "keep").write_text("x")
    p = cli("merge", "--root", out, "--repo-id", REPO, *k2, check=False)
    assert p.returncode != 0 and "already exists" in p.stderr and "--overwrite" in p.stderr
    assert [f.name for f in out.iterdir()] == ["keep"]


def test_bad_shard_arguments_are_clear_errors(tmp_path):
    root = tmp_path / "x"
    for shard, message in [("3/2", "--shard 3/2: the part I must be one of 0..1"),
                           ("x", "--shard must look like I/K"),
                           ("1", "--shard must look like I/K"),
                           ("0/0", "--shard 0/0: K, the number of parts, must be at least 1"),
                           ("-1/2", "the part I must be one of 0..1"),
                           ("0/9", "--shard 0/9 with --episodes 7: K = 9 parts of 7 episodes")]:
        p = cli("generate", *STATE, "--root", root, f"--shard={shard}", check=False)  # = : "-1/2" is no flag
        assert p.returncode != 0 and message in p.stderr, (shard, p.stderr)
        assert not root.exists()
    p = cli("generate", *STATE, "--root", root, "--shard", "0/2", "--push-to-hub", check=False)
    assert p.returncode != 0 and "cyclemanip merge" in p.stderr and not root.exists()


def test_unsharded_command():
    from lerobot_cyclemanip.merge import unsharded_command

    cmd = "cyclemanip generate --task all --episodes 8 --root /m/a --repo-id o/n --shard 1/4 --workers 2"
    assert unsharded_command(cmd, "bottle_shaking", Path("/out/b"), "o/n_bottle_shaking") == (
        "cyclemanip generate --task bottle_shaking --episodes 8 --root /out/b --repo-id o/n_bottle_shaking "
        "--workers 2")
    cmd = "cyclemanip generate --task=x --shard=0/2 --repo-id=a/b"
    assert unsharded_command(cmd, "x", Path("/o"), "c/d") == "cyclemanip generate --task=x --repo-id=c/d --root /o"
    assert unsharded_command(None, "x", Path("/o"), "c/d") is None


def test_vision_shards_merge_with_videos_and_point_clouds(tmp_path):
    # where LeRobot's own aggregation fails (the 2-D point-cloud column) and the videos are concatenated
    runs = generate_whole_and_shards(tmp_path, VISION, (2,))
    merged = tmp_path / "merged"
    cli("merge", "--root", merged, "--repo-id", REPO, *runs[2])
    assert_same_dataset(runs["whole"], merged, vision=True)
    eps = read_dir(merged, "meta/episodes").to_pylist()
    # shard 0's video (episodes 0, 2) then shard 1's (episode 1), concatenated into one file
    key = "videos/observation.images.head"
    assert [e[f"{key}/file_index"] for e in eps] == [0, 0, 0]
    assert eps[0][f"{key}/from_timestamp"] == 0 and eps[2][f"{key}/from_timestamp"] == eps[0][f"{key}/to_timestamp"]
    assert eps[1][f"{key}/from_timestamp"] == pytest.approx(eps[2][f"{key}/to_timestamp"])
