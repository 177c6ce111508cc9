"""LeRobot's loader with and without the column cache (lerobot_cyclemanip/column_cache.py), through lerobot-train.

    .venv/bin/python benchmarks/loader_bench.py --dataset DATASET_ROOT --out outputs/loader   # ~6 min on 2 cores

For stock `diffusion` and `act` with the cpu bench preset's flags (PRESETS["cpu"]), the same `lerobot-train`
run (batch 64, one thread, `--num_workers=0` so that loading is timed in the training process) is started
twice, one after the other: as LeRobot ships it (`lerobot-train`) and with the cache
(`python -m lerobot_cyclemanip.column_cache`). LeRobot logs each step's loading time (`data_s`) and update
time (`updt_s`); the table gives their means (the first logged row, warm-up, left out) and the ratios.
DATASET_ROOT is a state-only dataset, e.g. the bench's `OUT/datasets/bottle_shaking`; without it a 48-episode
one is generated the preset's way. Writes OUT/loader.md and OUT/loader.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
BIN = Path(sys.executable).parent


def timed_training(method: str, cached: bool, root: Path, repo_id: str, out: Path, steps: int) -> dict:
    from lerobot_cyclemanip.bench.presets import PRESETS, method_flags
    from lerobot_cyclemanip.bench.report import training_curve

    run_dir = out / f"{method}_{'cached' if cached else 'stock'}"
    log = out / f"{run_dir.name}.log"
    start = [sys.executable, "-m", "lerobot_cyclemanip.column_cache"] if cached else [str(BIN / "lerobot-train")]
    preset = PRESETS["cpu"]
    cmd = [*start, *method_flags(method, preset), f"--dataset.repo_id={repo_id}", f"--dataset.root={root}",
           f"--output_dir={run_dir}", f"--steps={steps}", f"--batch_size={preset.batch_size}", "--save_freq=1000000",
           "--save_checkpoint=false", f"--log_freq={max(1, steps // 10)}", "--num_workers=0",
           "--policy.push_to_hub=false", "--policy.device=cpu", "--seed=1000"]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", HF_HUB_OFFLINE="1")
    print(f"[loader] {method}, {'column cache' if cached else 'LeRobot as shipped'}: {steps} steps", flush=True)
    with log.open("w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, check=True)
    curve = training_curve(log)[1:]
    return {"data_s": sum(r["data_s"] for r in curve) / len(curve), "updt_s": sum(r["updt_s"] for r in curve) / len(curve)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", type=Path, help="a state-only LeRobotDataset (default: generate 48 episodes)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--methods", default="diffusion,act")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    root = args.dataset
    if root is None:
        from lerobot_cyclemanip.bench.presets import PRESETS

        root, p = args.out / "bottle_shaking", PRESETS["cpu"]
        if not (root / "meta" / "info.json").exists():
            subprocess.run([str(BIN / "cyclemanip"), "generate", "--task", "bottle_shaking", "--episodes", "48",
                            "--cycles", "1-8", "--root", str(root), "--repo-id", "local/loader_bench",
                            "--state-only", "--noise", str(p.noise), "--noise-fraction", str(p.noise_fraction),
                            "--overwrite"], check=True)
    repo_id = "local/loader_bench"  # a local root: the id only names it
    rows = []
    for method in args.methods.split(","):
        stock = timed_training(method, False, root, repo_id, args.out, args.steps)
        cached = timed_training(method, True, root, repo_id, args.out, args.steps)
        rows.append({"method": method, "stock": stock, "cached": cached,
                     "data_ratio": stock["data_s"] / cached["data_s"],
                     "step_ratio": (stock["data_s"] + stock["updt_s"]) / (cached["data_s"] + cached["updt_s"])})
    command = " ".join(["python benchmarks/loader_bench.py", *sys.argv[1:]])
    lines = [f"Command: `{command}` ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} CPUs, batch 64, one thread, "
             f"{args.steps} steps each, data: {root.name})", "",
             "| method | loading per step, LeRobot | with the column cache | ratio | whole step, LeRobot | "
             "with the cache | ratio |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        s, c = r["stock"], r["cached"]
        lines.append(f"| {r['method']} | {s['data_s']:.3f} s | {c['data_s']:.3f} s | {r['data_ratio']:.1f}x | "
                     f"{s['data_s'] + s['updt_s']:.3f} s | {c['data_s'] + c['updt_s']:.3f} s | {r['step_ratio']:.1f}x |")
    (args.out / "loader.md").write_text("\n".join(lines) + "\n")
    (args.out / "loader.json").write_text(json.dumps({"command": command, "rows": rows}, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
