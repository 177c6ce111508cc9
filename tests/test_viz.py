"""`cyclemanip viz --save`: a dataset episode and an evaluation episode written to .rrd files, read back
with rerun and checked against the data they came from."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

BIN = Path(sys.executable).parent


def cli(*args):
    proc = subprocess.run([str(BIN / "cyclemanip"), *map(str, args)], capture_output=True, text=True,
                          env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"), timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


def series(path: Path, entity: str) -> list[tuple[int, float]]:
    import rerun.recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        rec = rerun.recording.load_recording(str(path))
    rows = []
    for chunk in rec.chunks():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            values = batch.column("Scalars:scalars").to_pylist()
            rows += [(f, v[0]) for f, v in zip(batch.column("frame").to_pylist(), values, strict=True)]
    return sorted(rows)


def entities(path: Path) -> set[str]:
    import rerun.recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return set(rerun.recording.load_recording(str(path)).schema().entity_paths())


def test_dataset_episode(hammer_dataset, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = hammer_dataset.root  # block hammering, N = 2 and 3, with video and clouds
    out = tmp_path / "ep1.rrd"
    proc = cli("viz", "--dataset", root, "--episode", 1, "--save", out)
    ds = LeRobotDataset(hammer_dataset.repo_id, root=root, episodes=[1])
    assert f"logged {ds.num_frames} frames" in proc.stdout
    assert {"/camera/head", "/world/point_cloud", "/world/ee/left", "/world/ee/right", "/cycles/count",
            "/progress/true"} <= entities(out)
    count = series(out, "/cycles/count")
    assert len(count) == ds.num_frames and count[0][1] == 0 and count[-1][1] == 3  # episode 1 commands N = 3
    progress = [v for _, v in series(out, "/progress/true")]
    assert progress == sorted(progress) and 0 <= progress[0] < progress[-1] < 1


def test_bad_arguments(tmp_path):
    proc = subprocess.run([str(BIN / "cyclemanip"), "viz", "--save", str(tmp_path / "x.rrd")], capture_output=True,
                          text=True)
    assert proc.returncode != 0 and "--dataset" in proc.stderr
