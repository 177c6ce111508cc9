"""`cyclemanip merge`: join the K shards of `cyclemanip generate --shard I/K` into the dataset that the
same command without `--shard` writes.

Shard I holds the episodes i = I, I + K, I + 2K, ... of the whole dataset: its episode j is episode
i = I + j K. The merge writes i = 0, 1, 2, ... (shard i mod K, position i // K) and renumbers what
LeRobot numbers while recording: episode_index, the global frame `index`, the task indices (in order of
first appearance, as `save_episode` assigns them), the per-episode statistics of those three columns, the
data and video file pointers. The result has the whole run's episodes, frames, labels, tasks, info.json,
statistics, generation record and card (see `merge_shards` for what differs: the file layout of the
videos and the record's timing).

What LeRobot 0.6.1's own aggregation (`lerobot.datasets.aggregate.aggregate_datasets`) can and cannot do
here (checked on shards of this package):
  * it appends whole datasets one after the other (all of dataset 0's episodes, then dataset 1's, ...):
    it cannot interleave episodes, so shards would come out as episodes 0, K, 2K, ..., 1, K + 1, ..., and
    it numbers the tasks in that order too;
  * its data step (`aggregate_data`) round-trips each data file through pandas and fails on the 2-D
    point-cloud column (HF `Array2D`), in `to_parquet_one_row_group_per_episode`:
    `pyarrow.lib.ArrowTypeError: ('Did not pass numpy.dtype object', 'Conversion failed for column
    observation.point_cloud with type array[float32]')`. State-only shards (no 2-D column) pass, in
    shard order: for shards 0/2 and 1/2 of 5 episodes, the lengths came out in the order of episodes
    0, 2, 4, 1, 3 and the five tasks numbered differently;
  * its statistics (`aggregate_stats` of the datasets' stats.json) combine the episodes in another order
    than recording does (one episode at a time, `stats = aggregate_stats([stats, episode_stats])`), so
    they differ from the whole run's in the last bits (up to 4e-16 there).
So the merge writes the data and episode-metadata parquet files itself, with pyarrow (which keeps the
column types, the 2-D one included), one episode at a time in order of i, and takes the rest from LeRobot:
the metadata checks (`validate_all_metadata`, `features_equal_for_merge`), the merged video info
(`merge_video_feature_info_for_aggregate`), the video files (`aggregate_videos`: shard files copied and
concatenated without re-encoding, whose offsets the merge applies to each episode's timestamps), the
statistics of the renumbered columns (`compute_episode_stats`), the running aggregation of all statistics
in order of i (`aggregate_stats`, which makes stats.json equal the whole run's bit for bit), and the
writers of info.json, stats.json and tasks.parquet.

Nothing half-written looks like a dataset: a merge is checked completely before anything is written (a
refused merge writes nothing), then written to OUT.partial/ and renamed to OUT at the end.
"""

from __future__ import annotations

import copy
import json
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Plan fields that may differ between the shards: the shard itself, and the repo id, which the merge's
# --repo-id replaces (it names the merged dataset and changes none of its contents).
PLAN_FIELDS_NOT_COMPARED = ("shard", "repo_id")
_FLAGS = {"noise_sigma": "--noise"}  # plan field -> generate flag, where it is not --field-name


class MergeError(ValueError):
    """The shards cannot be merged (the message says why); nothing was written."""


@dataclass
class Shard:
    root: Path
    record: dict
    index: int  # I
    count: int  # K
    meta: object = None  # LeRobotDatasetMetadata

    @property
    def name(self) -> str:
        return f"shard {self.index}/{self.count} ({self.root})"


def _flag(field: str) -> str:
    return _FLAGS.get(field, "--" + field.replace("_", "-"))


def unsharded_command(command: str | None, task: str, root: Path, repo_id: str) -> str | None:
    """The generate command that writes the merged dataset whole: a shard's command without --shard, with
    the merge's --root and --repo-id (and --task all narrowed to the one task)."""
    if not command:
        return command
    from lerobot_cyclemanip.generate import with_flags

    out = with_flags(shlex.split(command), {"--task": task, "--root": str(root), "--repo-id": repo_id},
                     drop=("--shard",))
    return " ".join(shlex.quote(a) for a in out)


def _load_shards(roots: list[Path]) -> list[Shard]:
    from lerobot_cyclemanip.cards import load_generation_record

    if not roots:
        raise MergeError("give the shard folders to merge (SHARD_ROOT...)")
    shards = []
    for root in map(Path, roots):
        try:
            record = load_generation_record(root)
        except FileNotFoundError as err:
            raise MergeError(str(err)) from None
        shard = record.get("plan", {}).get("shard")
        if shard is None:
            raise MergeError(f"{root} is not a shard: it was generated without --shard I/K")
        shards.append(Shard(root, record, int(shard[0]), int(shard[1])))
    return shards


def check_shards(roots: list[Path]) -> list[Shard]:
    """Load and check the shards; returns them in order of I, with their LeRobot metadata. Raises MergeError
    naming the first problem: not a shard, different K, a missing or duplicated I, different settings,
    incomplete shards, different LeRobot metadata (fps, robot type, features, video encoding)."""
    shards = _load_shards(roots)
    first = shards[0]
    for s in shards[1:]:
        if s.count != first.count:
            raise MergeError(f"the shards come from different splits: {first.root} is shard "
                             f"{first.index}/{first.count} but {s.root} is shard {s.index}/{s.count}")
    count = first.count
    by_index: dict[int, Shard] = {}
    for s in shards:
        if s.index in by_index:
            raise MergeError(f"shard {s.index}/{count} is given twice: {by_index[s.index].root} and {s.root}")
        by_index[s.index] = s
    missing = [i for i in range(count) if i not in by_index]
    if missing:
        given = ", ".join(f"{i}/{count}" for i in sorted(by_index))
        raise MergeError(f"shard{'s' if len(missing) > 1 else ''} {', '.join(f'{i}/{count}' for i in missing)} "
                         f"missing: a merge needs all {count} shards (given: {given})")
    shards = [by_index[i] for i in range(count)]
    first = shards[0]

    ref = {k: v for k, v in first.record["plan"].items() if k not in PLAN_FIELDS_NOT_COMPARED}
    for s in shards[1:]:
        plan = {k: v for k, v in s.record["plan"].items() if k not in PLAN_FIELDS_NOT_COMPARED}
        diffs = [f"{_flag(k)} is {ref.get(k)!r} in {first.root} but {plan.get(k)!r} in {s.root}"
                 for k in sorted(set(ref) | set(plan)) if ref.get(k) != plan.get(k)]
        if diffs:
            raise MergeError("the shards were generated with different settings: " + "; ".join(diffs))

    episodes = int(ref["episodes"])
    for s in shards:
        got = [int(e["episode_index"]) for e in s.record["episodes"]]
        want = list(range(s.index, episodes, count))
        if got != want:
            raise MergeError(f"{s.name} does not hold the episodes {want[:4]}... of shard {s.index}/{count} "
                             f"of {episodes} episodes (its record lists {got[:4]}...): incomplete or altered")
    _check_lerobot_metadata(shards)
    return shards


def _check_lerobot_metadata(shards: list[Shard]) -> None:
    from lerobot.datasets.aggregate import validate_all_metadata
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.feature_utils import features_equal_for_merge

    for s in shards:
        try:
            s.meta = LeRobotDatasetMetadata(s.record["plan"]["repo_id"], root=s.root)
        except Exception as err:  # a shard folder without (or with broken) LeRobot metadata
            raise MergeError(f"{s.name}: cannot read its LeRobot metadata ({type(err).__name__}: {err})") from None
        lengths = [int(e["length"]) for e in s.record["episodes"]]
        if s.meta.total_episodes != len(lengths) or s.meta.total_frames != sum(lengths):
            raise MergeError(f"{s.name}: info.json has {s.meta.total_episodes} episodes and "
                             f"{s.meta.total_frames} frames, its generation record {len(lengths)} and "
                             f"{sum(lengths)}: incomplete or altered")
    first = shards[0]
    for s in shards[1:]:
        for what in ("codebase_version", "fps", "robot_type"):
            a, b = getattr(first.meta.info, what), getattr(s.meta.info, what)
            if a != b:
                raise MergeError(f"the shards differ in {what}: {a!r} in {first.root} but {b!r} in {s.root}")
        fa, fb = first.meta.features, s.meta.features
        for key in sorted(set(fa) | set(fb)):
            if key not in fa or key not in fb:
                where = s.root if key not in fa else first.root
                raise MergeError(f"the shards have different columns: {key!r} is only in {where}")
            if not features_equal_for_merge({key: fa[key]}, {key: fb[key]}):
                raise MergeError(f"the shards differ in column {key!r}: {_feature_text(fa[key])} in "
                                 f"{first.root} but {_feature_text(fb[key])} in {s.root}")
            if fa[key]["dtype"] == "video":
                ia, ib = fa[key].get("info") or {}, fb[key].get("info") or {}
                diff = sorted(k for k in set(ia) | set(ib) if ia.get(k) != ib.get(k))
                # compared in full, not only where LeRobot requires it: files encoded differently could not
                # be concatenated without re-encoding, nor share one info
                if diff:
                    raise MergeError(f"the shards' videos of {key!r} are encoded differently: "
                                     + "; ".join(f"{k} is {ia.get(k)!r} in {first.root} but {ib.get(k)!r} in "
                                                 f"{s.root}" for k in diff))
    try:
        validate_all_metadata([s.meta for s in shards])  # LeRobot's own check, after ours named the difference
    except ValueError as err:
        raise MergeError(f"LeRobot refuses to merge the shards: {err}") from None


def _feature_text(feature: dict) -> str:
    return f"{feature.get('dtype')} {list(feature.get('shape', ()))}"


def _episode_stats(row: dict) -> dict:
    """Unflatten an episodes-parquet row's `stats/<key>/<stat>` columns into numpy statistics, as they were
    in memory when the episode was recorded, as far as `aggregate_stats` can tell the difference.

    The parquet stores every statistic as float64. In memory, LeRobot's statistics of a float32 column are
    float32 (RunningQuantileStats keeps result_type(column, float32)) and those of int64 columns, of the
    timestamps (Python floats) and so on are float64. Only `std` needs its dtype back: `aggregate_stats`
    squares it before anything promotes it to float64; min, max, mean and quantiles enter it exactly the
    same as float32 or float64. A float32 std is exactly a float32 after its round trip, a float64 one
    almost never is, and where it is (0, a constant column) its square is exact in float32 as well; so the
    float32 ones are recognised by their values."""
    stats: dict[str, dict] = {}
    for column, value in row.items():
        if not column.startswith("stats/") or value is None:
            continue
        key, stat = column[len("stats/"):].rsplit("/", 1)
        if stat == "count":
            arr = np.asarray(value, dtype=np.int64)
        else:
            arr = np.asarray(value, dtype=np.float64)
            if stat == "std" and np.array_equal(arr.astype(np.float32).astype(np.float64), arr):
                arr = arr.astype(np.float32)
        stats.setdefault(key, {})[stat] = arr
    return stats


def _read_parquet_dir(folder: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted(folder.glob("chunk-*/file-*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")


def _read_episode_frames(path: Path, episode_index: int):
    import pyarrow.parquet as pq

    return pq.read_table(path, filters=[("episode_index", "==", episode_index)])


def _set(table, name: str, values: np.ndarray):
    import pyarrow as pa

    i = table.schema.get_field_index(name)
    return table.set_column(i, table.schema.field(i), pa.array(values, type=table.schema.field(i).type))


def merge_shards(roots: list[Path], out: Path, repo_id: str, overwrite: bool = False) -> Path:
    """Merge the shards at `roots` (any order) into the whole dataset at `out`, named `repo_id`.

    Equal to the unsharded run: info.json, every frame of data/ (episode by episode in order of i, with the
    whole run's episode_index, index and task_index), tasks.parquet, the episodes' metadata (lengths, tasks,
    frame ranges, per-episode statistics), stats.json (bit for bit: the same running aggregation), the
    record's plan and episodes, and the card (regenerated by cards.write_card from the merged record).
    Different: the video files hold the episodes in shard order (shard 0's file(s), then shard 1's, ...,
    concatenated by LeRobot without re-encoding), so each episode's video chunk/file/timestamps differ
    while its decoded frames do not; the record's `command` is the equivalent unsharded command
    (`unsharded_command` of shard 0's), `seconds` and `workers` are None (no single run took a time; the
    card shows neither), and the record adds `merged_from`: each shard's root, command, seconds and workers.
    """
    from lerobot_cyclemanip.generate import quiet_libraries

    quiet_libraries()
    out = Path(out)
    shards = check_shards(roots)
    for s in shards:
        if s.root.resolve() == out.resolve():
            raise MergeError(f"--root {out} is one of the shards; merge into another folder")
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} already exists; pass --overwrite to replace it or choose another --root")
    work = out.with_name(out.name + ".partial")
    shutil.rmtree(work, ignore_errors=True)  # a previous merge was interrupted: its output is incomplete
    work.mkdir(parents=True)
    try:
        _write_merged(shards, work / "dataset", out, repo_id)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    if out.exists():  # --overwrite: the old dataset goes only once the new one is complete
        shutil.rmtree(out)
    (work / "dataset").rename(out)
    shutil.rmtree(work)
    return out


def _write_merged(shards: list[Shard], dst: Path, out: Path, repo_id: str) -> None:
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.aggregate import aggregate_videos, merge_video_feature_info_for_aggregate
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.io_utils import get_file_size_in_mb, write_info, write_stats, write_tasks
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH, update_chunk_file_indices

    from lerobot_cyclemanip.cards import kept_fractions, write_card
    from lerobot_cyclemanip.generate import GenerationPlan

    count, metas = len(shards), [s.meta for s in shards]
    info0 = metas[0].info
    features = merge_video_feature_info_for_aggregate(metas)
    video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
    plan_json = {k: v for k, v in shards[0].record["plan"].items() if k != "shard"} | {"repo_id": repo_id}
    n_episodes = int(plan_json["episodes"])
    order = [(i % count, i // count) for i in range(n_episodes)]  # episode i = shard i mod K, position i // K

    dst_meta = LeRobotDatasetMetadata.create(
        repo_id=repo_id, fps=info0.fps, features=features, robot_type=info0.robot_type, root=dst,
        use_videos=bool(video_keys), chunks_size=info0.chunks_size,
        data_files_size_in_mb=info0.data_files_size_in_mb, video_files_size_in_mb=info0.video_files_size_in_mb)

    # Videos: LeRobot copies/concatenates each shard's files; keep each shard's (file -> file, offset) map.
    video_maps = []
    videos_idx = {k: {"chunk": 0, "file": 0, "latest_duration": 0, "episode_duration": 0} for k in video_keys}
    for meta in metas:
        if video_keys:
            videos_idx = aggregate_videos(meta, dst_meta, videos_idx, info0.video_files_size_in_mb,
                                          info0.chunks_size, concatenate_videos=True)
        video_maps.append({k: (dict(v["src_to_dst"]), dict(v["src_to_offset"])) for k, v in videos_idx.items()})

    episode_tables = [_read_parquet_dir(s.root / "meta" / "episodes").sort_by("episode_index") for s in shards]
    episode_rows = [t.to_pylist() for t in episode_tables]
    src_task_names = [list(meta.tasks.sort_values("task_index").index) for meta in metas]
    tasks: dict[str, int] = {}  # in order of first appearance in order of i, as LeRobot assigns them
    for s, j in order:
        for task in episode_rows[s][j]["tasks"]:
            tasks.setdefault(task, len(tasks))

    bookkeeping = {k: features[k] for k in ("index", "episode_index", "task_index")}
    new_rows, stats = [], None
    writer, path, chunk, file, file_frames, frame = None, None, 0, 0, 0, 0
    try:
        for i, (s, j) in enumerate(order):
            row = dict(episode_rows[s][j])
            length = int(row["length"])
            src = shards[s].root / info0.data_path.format(chunk_index=row["data/chunk_index"],
                                                          file_index=row["data/file_index"])
            table = _read_episode_frames(src, j)
            if table.num_rows != length:
                raise MergeError(f"{shards[s].name}: episode {j} has {table.num_rows} frames in {src}, "
                                 f"its metadata says {length}")
            names = src_task_names[s]
            columns = {"index": np.arange(frame, frame + length, dtype=np.int64),
                       "episode_index": np.full(length, i, dtype=np.int64),
                       "task_index": np.array([tasks[names[t]] for t in table["task_index"].to_pylist()],
                                              dtype=np.int64)}
            for name, values in columns.items():
                table = _set(table, name, values)
            if writer is not None:  # LeRobot's writer's rule: start a new file before it would pass the limit
                size = get_file_size_in_mb(path)
                if size + size / file_frames * length >= info0.data_files_size_in_mb:
                    writer.close()
                    writer, file_frames = None, 0
                    chunk, file = update_chunk_file_indices(chunk, file, info0.chunks_size)
            if writer is None:
                path = dst / info0.data_path.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, schema=table.schema, compression="snappy", use_dictionary=True)
            writer.write_table(table.replace_schema_metadata(writer.schema.metadata))
            file_frames += length

            ep_bookkeeping = compute_episode_stats(columns, bookkeeping)  # as save_episode computes them
            row.update({"episode_index": i, "data/chunk_index": chunk, "data/file_index": file,
                        "dataset_from_index": frame, "dataset_to_index": frame + length})
            for key, key_stats in ep_bookkeeping.items():
                for stat, value in key_stats.items():
                    row[f"stats/{key}/{stat}"] = value.tolist()
            for key in video_keys:
                src_file = (row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"])
                to_dst, to_offset = video_maps[s][key]
                row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"] = to_dst[src_file]
                row[f"videos/{key}/from_timestamp"] += to_offset[src_file]
                row[f"videos/{key}/to_timestamp"] += to_offset[src_file]
            new_rows.append(row)

            ep_stats = _episode_stats(row) | ep_bookkeeping
            stats = aggregate_stats([stats, ep_stats]) if stats is not None else ep_stats  # as save_episode
            frame += length
    finally:
        if writer is not None:
            writer.close()

    # Episode metadata: one table, split into files under LeRobot's size limit (in-memory size: generous).
    schema = episode_tables[0].schema
    table = pa.Table.from_pylist(new_rows, schema=schema)
    per_file = max(1, int(info0.data_files_size_in_mb * 2**20 / max(1, table.nbytes / len(new_rows))))
    for start in range(0, len(new_rows), per_file):
        m_chunk, m_file = 0, 0
        for _ in range(start // per_file):
            m_chunk, m_file = update_chunk_file_indices(m_chunk, m_file, info0.chunks_size)
        part = table.slice(start, per_file)
        part = _set(part, "meta/episodes/chunk_index", np.full(part.num_rows, m_chunk, dtype=np.int64))
        part = _set(part, "meta/episodes/file_index", np.full(part.num_rows, m_file, dtype=np.int64))
        m_path = dst / DEFAULT_EPISODES_PATH.format(chunk_index=m_chunk, file_index=m_file)
        m_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(part, m_path, compression="snappy", use_dictionary=True)

    write_tasks(pd.DataFrame({"task_index": list(tasks.values())}, index=pd.Index(list(tasks), name="task")), dst)
    info = copy.deepcopy(info0)
    info.features = features
    info.total_episodes, info.total_frames, info.total_tasks = n_episodes, frame, len(tasks)
    info.splits = {"train": f"0:{n_episodes}"}
    write_info(info, dst)
    write_stats(stats, dst)

    episodes = [shards[s].record["episodes"][j] for s, j in order]
    command = unsharded_command(shards[0].record.get("command"), plan_json["task"], out, repo_id)
    record = dict(shards[0].record)  # the generate record's keys, in its order
    record.update(plan=plan_json, command=command, seconds=None, workers=None,
                  kept_fraction=kept_fractions(episodes), episodes=episodes)
    record["merged_from"] = [{"shard": [s.index, s.count], "root": str(s.root), "command": s.record.get("command"),
                              "seconds": s.record.get("seconds"), "workers": s.record.get("workers")}
                             for s in shards]
    (dst / "meta" / "cyclemanip.json").write_text(json.dumps(record, indent=1))
    plan = GenerationPlan(**(plan_json | {"cycles": tuple(plan_json["cycles"])}))
    write_card(dst, plan, episodes, command)
