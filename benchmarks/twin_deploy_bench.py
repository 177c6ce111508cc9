"""A cloud checkpoint on the simulated twin through the robot path, seed by seed: `cyclemanip deploy` on
`bi_piper_sim --robot.depth=true`, whose depth frames become the policy's clouds by the `cyclemanip_depth_to_cloud`
step (not the env's own cloud, as in lerobot-eval); the twin's evaluator judges each episode. Writes
docs/twin_deploy.json and prints a table.

    .venv/bin/python benchmarks/twin_deploy_bench.py --policy checkpoints/cloud/bottle_shaking \\
        --task bottle_shaking --seeds 8

Seeds: the twin's `--robot.seed` s = 7000.. (its layouts come from (s, episode 0), none of them a dataset or an
evaluation layout), commanding N = 1 + s mod 8; the instruction is the twin's own for its episode.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"
BIN = Path(sys.executable).parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, required=True)
    parser.add_argument("--task", default="bottle_shaking")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=7000)
    parser.add_argument("--out", type=Path, default=DOCS / "twin_deploy.json")
    args = parser.parse_args()
    from gym_cyclemanip.tasks import TASKS

    config = json.loads((args.policy / "config.json").read_text())
    size = config.get("camera_size") or 128
    limit = TASKS[args.task].max_episode_steps
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        n = 1 + seed % 8
        started = time.time()
        proc = subprocess.run(
            [str(BIN / "cyclemanip"), "deploy", f"--policy.path={args.policy}", "--robot.type=bi_piper_sim",
             f"--robot.id=twin{seed}", f"--robot.task={args.task}", f"--robot.target_cycles={n}",
             f"--robot.seed={seed}", f"--robot.image_size={size}", "--robot.depth=true", "--robot.cycle_marks=false",
             f"--steps={limit}", "--duration_s=100000", "--fps=1000"],
            capture_output=True, text=True, env=dict(os.environ, MUJOCO_GL="egl", HF_HUB_OFFLINE="1"))
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr[-3000:])
        result = json.loads(proc.stdout[proc.stdout.index("{"):])
        report = result["cycle_reports"][0]
        rows.append({"seed": seed, "target_cycles": n, "counted_cycles": report["counted_cycles"],
                     "success": report["success"], "failure": report["failure"], "steps": result["steps"],
                     "seconds": round(time.time() - started, 1)})
        print(json.dumps(rows[-1]), flush=True)
    summary = {"policy": str(args.policy), "task": args.task, "image_size": size, "episodes": len(rows),
               "successes": sum(r["success"] for r in rows), "rows": rows,
               "command": "python benchmarks/twin_deploy_bench.py " + " ".join(sys.argv[1:]),
               "date": time.strftime("%Y-%m-%d %H:%M")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    previous[args.task] = summary
    args.out.write_text(json.dumps(previous, indent=2))
    print(f"{summary['successes']} of {len(rows)} twin episodes succeeded ({args.task}, {args.policy})")


if __name__ == "__main__":
    main()
