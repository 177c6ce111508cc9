"""Simulation, evaluator and dataset benchmarks for gym_cyclemanip; writes docs/benchmarks.{md,json}.

    .venv/bin/python benchmarks/sim_bench.py                 # everything (about 10 minutes here)
    .venv/bin/python benchmarks/sim_bench.py --quick         # smaller counts, for a smoke check

Measured, each the same way for every task:
  1. control steps per second of expert episodes without rendering (obs_type="state");
  2. the same with the head camera at 224x224 and the 1024-point cloud (obs_type="point_cloud");
  3. evaluator agreement: counted == commanded over many expert episodes spread over N = 1..8;
  4. the wall time of `cyclemanip generate` for 100 demonstrations of one task with 2 workers,
     and the dataset's size per episode;
  5. the storage choice for point clouds: the stored cloud's bytes in the data parquet against a
     lossless 16-bit depth PNG per frame plus the cost of rebuilding the cloud from it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402  (opencv ships with LeRobot; used only to size PNG depth frames)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import gym_cyclemanip  # noqa: E402
from gym_cyclemanip.expert import ExpertPlanningError  # noqa: E402
from gym_cyclemanip.instructions import count_phrase  # noqa: E402
from gym_cyclemanip.point_cloud import CloudSpec  # noqa: E402
from gym_cyclemanip.tasks import TASKS  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
OTHER_SCRIPTS = "<!-- below: sections measured by other scripts (scaling_bench.py, loader_bench.py) -->"


def expert_rollouts(task: str, episodes: int, obs_type: str, seed0: int = 50_000):
    """Run expert episodes; return (control steps, seconds stepping, per-episode rows)."""
    env = gym.make(gym_cyclemanip.gym_id(task), obs_type=obs_type)
    base = env.unwrapped
    steps, seconds, rows = 0, 0.0, []
    for i in range(episodes):
        base.reset(seed=seed0 + i, options={"target_cycles": 1 + i % 8})
        n = base.target_cycles  # a task may fix its count (MorseTapping: nine taps)
        try:
            expert = base.expert()
        except ExpertPlanningError as err:
            rows.append({"n": n, "planned": False, "success": False, "counted": None, "why": str(err)})
            continue
        t0 = time.perf_counter()
        for _ in range(env.spec.max_episode_steps):
            *_, terminated, _, _ = base.step(expert.act())
            steps += 1
            if terminated:
                break
        seconds += time.perf_counter() - t0
        rep = base.cycle_report()
        rows.append({"n": n, "planned": True, "success": rep.success, "counted": rep.counted_cycles,
                     "length": rep.steps})
    env.close()
    return steps, seconds, rows


def speed(task: str, episodes: int) -> dict:
    s0, t0, _ = expert_rollouts(task, episodes, "state")
    s1, t1, _ = expert_rollouts(task, max(2, episodes // 4), "point_cloud")
    return {"steps_per_s_state": s0 / t0, "steps_per_s_point_cloud_224": s1 / t1}


def agreement(task: str, episodes: int) -> dict:
    _, _, rows = expert_rollouts(task, episodes, "state", seed0=90_000)
    planned = [r for r in rows if r["planned"]]
    per_n = {}
    for n in sorted({r["n"] for r in rows}):
        rn = [r for r in rows if r["n"] == n]
        per_n[n] = {"episodes": len(rn), "success": sum(r["success"] for r in rn),
                    "exact": sum(r["counted"] == n for r in rn),
                    "mean_length": float(np.mean([r["length"] for r in rn if r["planned"]] or [0]))}
    return {"episodes": len(rows), "planned": len(planned),
            "exact": sum(r["counted"] == r["n"] for r in planned),
            "success": sum(r["success"] for r in rows), "per_n": per_n}


def generation(task: str, episodes: int, workers: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="cm_bench_"))
    root = tmp / "ds"
    cmd = [str(Path(sys.executable).parent / "cyclemanip"), "generate", "--task", task, "--episodes",
           str(episodes), "--cycles", "1-8", "--root", str(root), "--repo-id", "local/bench",
           "--workers", str(workers)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    info = json.loads((root / "meta" / "info.json").read_text())
    sizes = {p.relative_to(root).parts[0]: 0 for p in root.rglob("*") if p.is_file()}
    for p in root.rglob("*"):
        if p.is_file():
            sizes[p.relative_to(root).parts[0]] += p.stat().st_size
    total = sum(sizes.values())
    result = {"episodes": episodes, "workers": workers, "wall_s": wall, "frames": info["total_frames"],
              "bytes_per_episode": total / episodes, "bytes_by_folder": sizes,
              "command": " ".join(cmd[1:]).replace(str(root), "DIR")}
    result.update(point_cloud_storage(root, info))
    shutil.rmtree(tmp)
    return result


def point_cloud_storage(root: Path, info: dict) -> dict:
    """Stored cloud vs depth PNG: bytes per frame and the cost of rebuilding a cloud from depth."""
    import pyarrow.parquet as pq

    from gym_cyclemanip.camera import RGBDCamera

    table = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    # Parquet compresses per column; the cloud column's compressed size is in the row-group metadata.
    meta = pq.ParquetFile(root / "data" / "chunk-000" / "file-000.parquet").metadata
    cloud_bytes = 0
    for rg in range(meta.num_row_groups):
        for c in range(meta.num_columns):
            col = meta.row_group(rg).column(c)
            if col.path_in_schema.startswith("observation.point_cloud"):
                cloud_bytes += col.total_compressed_size
    frames = table.num_rows
    # Depth alternative: a lossless 16-bit PNG (millimetres) per frame from the same camera.
    env = gym.make(gym_cyclemanip.gym_id("bottle_shaking"), obs_type="state")
    env.reset(seed=0)
    base = env.unwrapped
    cam = RGBDCamera(base.wc.model, "head", 224, 224)
    rgb, depth = cam.render(base.wc.data)
    png = cv2.imencode(".png", np.clip(depth * 1000, 0, 65535).astype(np.uint16))[1]
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(50):
        cam.point_cloud(base.wc.data, rgb, depth, CloudSpec(n_points=1024), rng)
    rebuild_ms = (time.perf_counter() - t0) / 50 * 1000
    t0 = time.perf_counter()
    for _ in range(50):
        cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
    decode_ms = (time.perf_counter() - t0) / 50 * 1000
    cam.close()
    return {"stored_cloud_bytes_per_frame": cloud_bytes / frames, "depth_png_bytes_per_frame": int(png.size),
            "rebuild_cloud_ms": rebuild_ms, "decode_depth_png_ms": decode_ms}


def storage_conclusion(g: dict) -> str:
    ratio = g["stored_cloud_bytes_per_frame"] / g["depth_png_bytes_per_frame"]
    cost = g["decode_depth_png_ms"] + g["rebuild_cloud_ms"]
    size = (f"{ratio:.1f}x the bytes of the depth frame" if ratio > 1
            else f"{1 / ratio:.1f}x smaller than the depth frame")
    return (f"Decision: the cloud is stored. It takes {size}, but loading it costs nothing, while a rebuild "
            f"costs {cost:.1f} ms per frame in every data-loader worker, every epoch, and needs the camera "
            "model at training time; LeRobot 0.6.1 also has no lossless 16-bit depth column to keep it in "
            "(its depth videos are quantised to 12 bits on a log scale). Storage is the cheap side of this trade here.")


def write_report(results: dict, command: str) -> None:
    DOCS.mkdir(exist_ok=True)
    (DOCS / "benchmarks.json").write_text(json.dumps(results, indent=1))
    m = results["machine"]
    lines = ["# Benchmarks: simulation, evaluator, datasets", "",
             f"Produced by `{command}` on {m['date']} ({m['cpus']} CPUs, {m['platform']}, "
             f"Python {m['python']}, mujoco {m['mujoco']}). Numbers vary by about +-30% between runs on "
             "these shared 2-core machines; they are measured, not asserted by any test.", ""]
    # Notes are written into benchmarks.json by hand (what a number means, how it was checked) and carried
    # over by every rerun, so that regenerating this page never drops them.
    for note in results.get("notes", []):
        lines += [note, ""]
    if "speed_measured" in results:
        sm = results["speed_measured"]
        lines += [f"The simulation rows were measured again by `{sm['command']}` on {sm['date']}.", ""]
    lines += ["## Simulation speed (expert episodes, one process)", "",
             "| task | control steps/s, no rendering (target >= 1000) | with 224x224 RGB-D + 1024-point cloud (target >= 150) |",
             "|---|---|---|"]
    for task, s in results["speed"].items():
        lines.append(f"| {task} | {s['steps_per_s_state']:.0f} | {s['steps_per_s_point_cloud_224']:.0f} |")
    lines += ["", "## Evaluator agreement with the commanded count (expert episodes, N = 1..8 evenly)", "",
              "| task | episodes | planned | counted == N | expert success |", "|---|---|---|---|---|"]
    for task, a in results["agreement"].items():
        lines.append(f"| {task} | {a['episodes']} | {a['planned']} | {a['exact']}/{a['planned']} "
                     f"({100 * a['exact'] / max(1, a['planned']):.2f}%) | {a['success']}/{a['episodes']} |")
    lines += ["", "Expert episode length (control steps at 20 Hz, until the end condition holds) by N:", "",
              "| task | " + " | ".join(f"N={n}" for n in range(1, 9)) + " |", "|---|" + "---|" * 8]
    for task, a in results["agreement"].items():
        lines.append(f"| {task} | " + " | ".join(length_at(a, n) for n in range(1, 9)) + " |")
    g = results["generation"]
    lines += ["", f"## Dataset generation ({g['task']})", "",
              f"`cyclemanip {g['command']}`", "",
              f"- {g['episodes']} demonstrations with {g['workers']} workers: **{g['wall_s']:.0f} s** wall "
              f"(target <= 180 s), {g['frames']} frames.",
              f"- Size: **{g['bytes_per_episode'] / 1e6:.2f} MB per episode** "
              + ", ".join(f"{k} {v / 1e6 / g['episodes']:.2f} MB" for k, v in g["bytes_by_folder"].items()) + ".",
              "", "### Point clouds: stored, or rebuilt from stored depth?", "",
              "| option | bytes per frame | cost per frame when loading |", "|---|---|---|",
              f"| stored cloud (1024 x 6 float32, parquet-compressed) | {g['stored_cloud_bytes_per_frame'] / 1e3:.1f} kB | none (read with the row) |",
              f"| 16-bit depth PNG (lossless, mm) + rebuild | {g['depth_png_bytes_per_frame'] / 1e3:.1f} kB | "
              f"{g['decode_depth_png_ms']:.2f} ms decode + {g['rebuild_cloud_ms']:.2f} ms unproject/crop/sample |",
              "", storage_conclusion(g)]
    page = DOCS / "benchmarks.md"
    # The sections other benchmark scripts measured (scaling, LeRobot's loader) follow this marker and stay.
    kept = page.read_text().partition(OTHER_SCRIPTS)[2] if page.exists() else ""
    page.write_text("\n".join(lines) + "\n" + (f"\n{OTHER_SCRIPTS}{kept}" if kept else ""))


def task_pictures() -> dict:
    """Render each task's scene mid-cycle (just after the first counted cycle) into docs/images/."""
    from PIL import Image

    out = {}
    (DOCS / "images").mkdir(parents=True, exist_ok=True)
    for task in sorted(TASKS):
        env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state", image_size=448)
        base = env.unwrapped
        base.reset(seed=1, options={"target_cycles": 3})
        expert = base.expert()
        for _ in range(env.spec.max_episode_steps):
            base.step(expert.act())
            if base.cyclic_task.cycles_done >= 2:
                break
        path = DOCS / "images" / f"{task}.png"
        Image.fromarray(base.render()).save(path)
        out[task] = str(path.relative_to(DOCS))
        env.close()
    return out


def length_at(agreement: dict, n: int) -> str:
    """Mean expert length at N as text; a task with a fixed count (one key) shows it under every N."""
    per_n = agreement["per_n"]
    key = n if n in per_n or str(n) in per_n else next(iter(per_n))
    row = per_n.get(key, per_n.get(str(key)))
    suffix = "" if key in (n, str(n)) else f" (N fixed at {key})"
    return f"{row['mean_length']:.0f}{suffix}"


def hand_written_sections(text: str) -> tuple[list[str], list[str]]:
    """The "## " sections of an existing task page that are not a task's (written by hand, e.g. the
    observations and the rest test): those above the first task's and those below the last one's, as
    lines, so that a rerun keeps them where they were (one between two tasks would be lost)."""
    sections, current = [], None
    for line in text.splitlines():
        if line.startswith("## "):
            current = [line]
            sections.append(current)
        elif current is not None:
            current.append(line)
    is_task = [sec[0][3:].strip() in TASKS for sec in sections]
    if not any(is_task):
        return [], [line for sec in sections for line in sec]
    first, last = is_task.index(True), len(is_task) - 1 - is_task[::-1].index(True)
    above = [line for sec in sections[:first] for line in sec]
    below = [line for sec in sections[last + 1:] for line in sec]
    return above, below


def write_task_page(results: dict) -> None:
    page = DOCS / "tasks.md"
    above, below = hand_written_sections(page.read_text()) if page.exists() else ([], [])
    lines = ["# The tasks", "",
             "Every task runs on the same workcell: two AgileX Piper arms (6 joints + gripper) on 15 cm "
             "pedestals behind a table, 500 Hz physics, 20 Hz control, a head camera. In one-arm tasks the arm "
             "that works is drawn from the seed (the objects are placed on its side) and the other stays at "
             "home; the `arms` row of each task says which arms it uses. "
             "Expert lengths are measured by `python benchmarks/sim_bench.py` (control steps until the end "
             "condition holds, mean over episodes).", ""] + above
    for task, cls in sorted(TASKS.items()):
        a = results["agreement"][task]
        lines += [f"## {task}", "", f"![{task}]({results['pictures'][task]})", "",
                  "| | |", "|---|---|",
                  f"| gym id | `gym_cyclemanip/{cls.gym_id}` |",
                  f"| arms | {cls.arms} |",
                  f"| counting signal | {cls.counting_signal} |",
                  f"| end condition | {cls.end_condition_text} |",
                  f"| episode limit | {cls.max_episode_steps} control steps ({cls.max_episode_steps / 20:.0f} s) |",
                  f"| instruction templates | {len(cls.templates)}, e.g. \"{cls.templates[0].format(count=count_phrase(cls.fixed_cycles or 3, True), arm='left')}\" |",
                  "", "| N | " + " | ".join(str(n) for n in range(1, 9)) + " |", "|---|" + "---|" * 8,
                  "| expert length (steps) | " + " | ".join(length_at(a, n) for n in range(1, 9)) + " |",
                  ""]
    text = "\n".join(lines + below)
    page.write_text(text if text.endswith("\n") else text + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--generate-task", default="bottle_shaking")
    p.add_argument("--agreement-episodes", type=int, help="expert episodes per task for the evaluator check "
                   "(default 800; 40 with --quick)")
    p.add_argument("--speed-only", action="store_true", help="measure only the simulation speed again (on a "
                   "quiet machine) and keep the other results of docs/benchmarks.json")
    args = p.parse_args()
    speed_eps, agree_eps, gen_eps = (8, 40, 10) if args.quick else (32, 800, 100)
    agree_eps = args.agreement_episodes or agree_eps
    import mujoco

    previous = json.loads((DOCS / "benchmarks.json").read_text()) if (DOCS / "benchmarks.json").exists() else {}
    if args.speed_only:
        if "agreement" not in previous:
            raise SystemExit("--speed-only updates an existing docs/benchmarks.json; run without it first")
        for task in sorted(TASKS):
            previous["speed"][task] = speed(task, speed_eps)
            print(task, previous["speed"][task], flush=True)
        previous["speed_measured"] = {"date": time.strftime("%Y-%m-%d"), "command": "python benchmarks/sim_bench.py "
                                      "--speed-only" + (" --quick" if args.quick else "")}
        write_report(previous, previous.get("command", "python benchmarks/sim_bench.py"))
        print(f"wrote {DOCS / 'benchmarks.md'}")
        return

    results = {"machine": {"date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(),
                           "platform": platform.platform(), "python": platform.python_version(),
                           "mujoco": mujoco.__version__}, "speed": {}, "agreement": {}}
    for task in sorted(TASKS):
        results["speed"][task] = speed(task, speed_eps)
        print(task, results["speed"][task], flush=True)
        results["agreement"][task] = agreement(task, agree_eps)
        print(task, {k: v for k, v in results["agreement"][task].items() if k != "per_n"}, flush=True)
    results["pictures"] = task_pictures()
    results["generation"] = dict(task=args.generate_task, **generation(args.generate_task, gen_eps, 2))
    print(results["generation"], flush=True)
    command = "python benchmarks/sim_bench.py" + (" --quick" if args.quick else "") + (
        f" --agreement-episodes {args.agreement_episodes}" if args.agreement_episodes else "")
    results["command"] = command
    if previous.get("notes"):
        results["notes"] = previous["notes"]
    write_report(results, command)
    write_task_page(results)
    print(f"wrote {DOCS / 'benchmarks.md'} and {DOCS / 'tasks.md'}")


if __name__ == "__main__":
    main()
