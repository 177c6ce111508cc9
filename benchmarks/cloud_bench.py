"""What the point cloud shows and what it costs, for all eight tasks; writes docs/point_clouds.json and the
tables of docs/point_clouds.md.

    .venv/bin/python benchmarks/cloud_bench.py            # about 5 minutes on 2 CPU cores
    .venv/bin/python benchmarks/cloud_bench.py --quick    # 1 seed per task, fewer repeats

Part 1, per task (seeds 0.., N = 2, the head camera at --image-size px, --n-points points): the share of the
cloud's points that lie on the task's objects (every body that is neither the world nor the rig), at reset
and mid-cycle (the first frame after the expert's first counted cycle), for three ways of making the cloud:
  * `table kept, uniform`: the workspace crop that keeps a slab of the table, uniform sampling (the env's cloud
    before issue 27);
  * `above table, fps`: cropped from 1 cm above the table, 5 mm voxels, farthest-point sampling;
  * `above table, robot removed, fps` (the env's cloud now): the same without the rig's own points
    (gym_cyclemanip/point_cloud.RobotMask, from the joint readings);
  * `real camera, flat crop` and `real camera, table fit`: the env's cloud from the depth a real camera gives
    (gym_cyclemanip/depth_noise.py: range-dependent noise, missing pixels, a calibration error of up to 3 mm and
    1 degree, drawn from the seed), cropped above the nominal table height or above the table plane fitted to the
    frame (CloudSpec.table_fit, the default now), and the latter with a 2 cm robot-mask margin (the error shifts
    the arms' points off their kinematic model).
Which geom a point shows comes from MuJoCo's segmentation render of the same frame, not from the cloud code.
Part 2, per task: the milliseconds per frame of rendering and of each step of the cloud (same frames, one run).
`--no-training` skips part 3 and keeps the training step costs of the previous run (its date stays in the json).
Part 3: one training step of the `cpu_state` and the `cpu_cloud` cyclemanip presets on the same dataset (one
with both the object state and the cloud), measured by lerobot-train in one run, one thread each, one after
the other.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import gym_cyclemanip  # noqa: E402
from gym_cyclemanip.depth_noise import DepthNoise  # noqa: E402
from gym_cyclemanip.point_cloud import CloudSpec, RobotMask, depth_to_cloud, unproject  # noqa: E402
from gym_cyclemanip.scene import HEAD_CAMERA, TABLE_Z, robot_geoms  # noqa: E402
from gym_cyclemanip.tasks import TASKS  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
BIN = Path(sys.executable).parent
OLD_CROP = ((-0.6, 0.6), (-0.45, 0.45), (TABLE_Z - 0.005, TABLE_Z + 0.8))  # the crop before issue 27


def variants(n_points: int) -> dict[str, tuple[CloudSpec, float | None, bool]]:
    """name -> (spec, robot mask margin (None: the robot is kept), real camera)"""
    return {"table kept, uniform": (CloudSpec(n_points=n_points, crop=OLD_CROP, voxel=None, sampling="uniform",
                                              table_fit=False), None, False),
            "above table, fps": (CloudSpec(n_points=n_points, table_fit=False), None, False),
            "above table, robot removed, fps": (CloudSpec(n_points=n_points, table_fit=False), 0.01, False),
            "real camera, flat crop": (CloudSpec(n_points=n_points, table_fit=False), 0.01, True),
            "real camera, table fit": (CloudSpec(n_points=n_points), 0.01, True),
            "real camera, table fit, 2 cm robot margin": (CloudSpec(n_points=n_points), 0.02, True)}


def mid_cycle(env) -> bool:
    """Step the expert until its first cycle is counted; False if the episode ended first."""
    base = env.unwrapped
    expert = base.expert()
    for _ in range(base.cyclic_task.max_episode_steps):
        _, _, terminated, _, info = env.step(expert.act())
        if info["cycles_done"] >= 1:
            return True
        if terminated:
            return False
    return False


def frame_shares(base, size: int, n_points: int, seed: int) -> dict[str, float]:
    model, data = base.wc.model, base.wc.data
    cam = base._cam()
    rgb, depth = cam.render(data)
    with mujoco.Renderer(model, size, size) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, HEAD_CAMERA)
        segment = renderer.render()[..., 0].reshape(-1)
    rig = set(robot_geoms(model))
    objects = {g for g in range(model.ngeom) if model.geom_bodyid[g] != 0 and g not in rig}
    exact = (depth, cam.cam_to_world(data))
    noise, rng = DepthNoise(), np.random.default_rng(seed)
    real = (noise.frame(depth, rng), noise.calibration(exact[1], rng))  # a real camera's frame and calibration
    frames = {False: (*exact, *unproject(exact[0], cam.intrinsics, exact[1])),
              True: (*real, *unproject(real[0], cam.intrinsics, real[1]))}
    out = {}
    for name, (spec, margin, noisy) in variants(n_points).items():
        frame, pose, xyz, pix = frames[noisy]
        mask = RobotMask(model, list(rig), margin=margin) if margin is not None else None
        cloud = depth_to_cloud(frame, cam.intrinsics, pose, spec, np.random.default_rng(seed),
                               rgb=rgb, exclude=(lambda p: mask(p, data)) if mask is not None else None, empty="zeros")
        # the pixel each point came from (points are exact unprojections of pixels, with the pose they were made with)
        nearest = np.argmin(((cloud[:, None, :3] - xyz[None]) ** 2).sum(-1), axis=1)
        geoms = segment[pix[nearest]]
        out[name] = float(np.isin(geoms, list(objects)).mean())
        out[name + " (distinct points)"] = int(len(np.unique(cloud[:, :3], axis=0)))
    return out


def costs(base, n_points: int, repeats: int) -> dict[str, float]:
    """ms per frame: rendering RGB-D, and the cloud from a rendered frame with each option."""
    cam, data = base._cam(), base.wc.data
    mask = RobotMask(base.wc.model, robot_geoms(base.wc.model))
    rgb, depth = cam.render(data)
    pose = cam.cam_to_world(data)
    rng = np.random.default_rng(0)

    def ms(fn):
        fn()
        t = time.perf_counter()
        for _ in range(repeats):
            fn()
        return (time.perf_counter() - t) / repeats * 1000

    def cloud(**kw):
        remove = kw.pop("remove", True)
        spec = CloudSpec(n_points=n_points, **{"table_fit": False, **kw})
        return lambda: depth_to_cloud(depth, cam.intrinsics, pose, spec, rng, rgb=rgb,
                                      exclude=(lambda p: mask(p, data)) if remove else None, empty="zeros")

    return {"render": ms(lambda: cam.render(data)),
            "cloud: unproject + crop + uniform": ms(cloud(remove=False, voxel=None, sampling="uniform")),
            "cloud: + robot removed": ms(cloud(voxel=None, sampling="uniform")),
            "cloud: + 5 mm voxels": ms(cloud(sampling="uniform")),
            "cloud: + farthest-point sampling": ms(cloud()),
            "cloud: + table fit (the env's)": ms(cloud(table_fit=True))}


def training_step_costs(steps: int, workdir: Path) -> dict[str, float]:
    root = workdir / "both"
    subprocess.run([str(BIN / "cyclemanip"), "generate", "--task", "bottle_shaking", "--episodes", "8", "--cycles", "1-4",
                    "--image-size", "128", "--n-points", "128", "--root", str(root), "--repo-id", "local/cloud_bench",
                    "--overwrite"], check=True, capture_output=True)
    out = {}
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    for preset in ("cpu_state", "cpu_cloud"):
        run = subprocess.run(
            [sys.executable, "-c", "from lerobot_cyclemanip.column_cache import install; install()\n"
             "import sys; from lerobot.scripts.lerobot_train import main; sys.argv[0] = 'lerobot-train'; main()",
             "--policy.type=cyclemanip", f"--policy.preset={preset}", "--dataset.repo_id=local/cloud_bench",
             f"--dataset.root={root}", f"--output_dir={workdir / preset}", f"--steps={steps}", "--batch_size=64",
             f"--save_freq={steps}", f"--log_freq={max(1, steps // 4)}", "--num_workers=0",
             "--policy.push_to_hub=false", "--policy.device=cpu"], capture_output=True, text=True, env=env)
        if run.returncode != 0:
            raise RuntimeError(run.stderr[-3000:])
        logs = re.findall(r"updt_s:([\d.]+) data_s:([\d.]+)", run.stdout + run.stderr)[1:]  # after warm-up
        out[preset] = sum(float(u) + float(d) for u, d in logs) / len(logs)
    out["cloud / state"] = out["cpu_cloud"] / out["cpu_state"]
    return out


def write_markdown(result: dict, command: str) -> str:
    names = list(variants(1))
    lines = ["# Point clouds: what they show and what they cost", "",
             f"Produced by `{command}` on {result['machine']['date']} ({result['machine']['cpus']} CPUs); "
             f"{result['image_size']} px depth, {result['n_points']} points, N = 2, seeds "
             f"{', '.join(map(str, result['seeds']))} (mean over them). Which geom a point shows comes from "
             "MuJoCo's segmentation render of the same frame.", "",
             "## Share of the cloud on the task's objects", "",
             "| task | frame | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for task, row in result["shares"].items():
        for frame in ("reset", "mid-cycle"):
            cells = [f"{100 * row[frame][n]:.0f}% ({row[frame][n + ' (distinct points)']:.0f} distinct)" for n in names]
            lines.append(f"| {task} | {frame} | " + " | ".join(cells) + " |")
    lines += ["", "## Cost per frame (ms, one core)", "",
              "| task | " + " | ".join(next(iter(result["costs"].values()))) + " |",
              "|---|" + "---|" * len(next(iter(result["costs"].values())))]
    for task, row in result["costs"].items():
        lines.append(f"| {task} | " + " | ".join(f"{v:.1f}" for v in row.values()) + " |")
    t = result.get("training_step_s")
    if t:
        when = f", measured {result['training_measured']}" if "training_measured" in result else ""
        lines += ["", f"## One training step at batch 64 (s, one thread, the same dataset, one run{when})", "",
                  "| `cpu_state` (object state) | `cpu_cloud` (point clouds) | ratio |", "|---|---|---|",
                  f"| {t['cpu_state']:.3f} | {t['cpu_cloud']:.3f} | {t['cloud / state']:.2f}x |"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--n-points", type=int, default=128)
    parser.add_argument("--out", type=Path, default=DOCS)
    parser.add_argument("--no-training", action="store_true",
                        help="skip part 3; keep the training step costs of the previous run in --out")
    args = parser.parse_args()
    seeds = [0] if args.quick else [0, 1, 2]
    repeats = 5 if args.quick else 30
    result = {"image_size": args.image_size, "n_points": args.n_points, "seeds": seeds, "shares": {}, "costs": {},
              "machine": {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                          "platform": platform.platform()}}
    for task in sorted(TASKS):
        env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state", image_size=args.image_size)
        per = {"reset": [], "mid-cycle": []}
        for seed in seeds:
            env.reset(seed=seed, options={"target_cycles": 2})
            per["reset"].append(frame_shares(env.unwrapped, args.image_size, args.n_points, seed))
            if mid_cycle(env):
                per["mid-cycle"].append(frame_shares(env.unwrapped, args.image_size, args.n_points, seed))
        result["shares"][task] = {f: {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
                                  for f, rows in per.items() if rows}
        env.reset(seed=0, options={"target_cycles": 2})
        result["costs"][task] = costs(env.unwrapped, args.n_points, repeats)
        env.close()
        print(task, json.dumps(result["shares"][task]["reset"]), flush=True)
    previous = args.out / "point_clouds.json"
    if args.no_training and previous.exists() and "training_step_s" in json.loads(previous.read_text()):
        old = json.loads(previous.read_text())
        result["training_step_s"] = old["training_step_s"]
        result["training_measured"] = old.get("training_measured", old["machine"]["date"])
    elif not args.no_training:
        with tempfile.TemporaryDirectory() as tmp:
            result["training_step_s"] = training_step_costs(20 if args.quick else 60, Path(tmp))
    command = ("python benchmarks/cloud_bench.py" + (" --quick" if args.quick else "")
               + (" --no-training" if args.no_training else ""))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "point_clouds.json").write_text(json.dumps(result, indent=2))
    (args.out / "point_clouds.md").write_text(write_markdown(result, command))
    print((args.out / "point_clouds.md").read_text())


if __name__ == "__main__":
    main()
