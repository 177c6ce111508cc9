"""The bench's training step in this tree against an earlier commit's, the same lerobot-train run alternated.

    .venv/bin/python benchmarks/train_step_bench.py --dataset BENCH/datasets/block_hammering --baseline a2a6074 \
        --out outputs/train_step                                          # ~5 min on 2 cores

`cyclemanip bench` trains every method through `lerobot-train` with the column cache installed
(bench/steps.py). This starts that same training (a bench preset's flags for one method, batch and thread count
as the preset gives, `--num_workers=0` so that loading is timed in the training process) from two source trees:
the commit `--baseline` (checked out with `git worktree add` under OUT for the run and removed after it, put first on
the import path) and this
tree, `--rounds` times each, alternated (baseline, this, baseline, this...), so that the load of a shared machine
falls on both alike. LeRobot logs each step's loading (`data_s`) and update (`updt_s`) time; the table gives the
means over the logged rows after the first (warm-up) and the ratios baseline / this. Each run prints which
source tree it imported, and the script stops if it is not the one meant. Writes OUT/train_step.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from baseline_tree import REPO_ROOT, baseline_tree, short_rev
# The launch of bench/steps.py, less its memory report, and saying which tree it imported.
LAUNCH = ("import sys\n"
          "import lerobot_cyclemanip.column_cache as c\n"
          "print('[train_step_bench] source:', c.__file__, flush=True)\n"
          "c.install()\n"
          "from lerobot.scripts.lerobot_train import main\n"
          "sys.argv[0] = 'lerobot-train'\n"
          "main()\n")


def timed_training(tree: Path, flags: list[str], run_dir: Path, log: Path, threads: int | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    if threads:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    with log.open("w") as f:
        subprocess.run([sys.executable, "-c", LAUNCH, *flags, f"--output_dir={run_dir}"], stdout=f,
                       stderr=subprocess.STDOUT, env=env, cwd=tree, check=True)
    text = log.read_text()
    source = next(line for line in text.splitlines() if line.startswith("[train_step_bench] source:"))
    if not source.split(":", 1)[1].strip().startswith(str(tree)):
        raise RuntimeError(f"the run meant for {tree} imported another tree ({source}); see {log}")
    from lerobot_cyclemanip.bench.report import training_curve

    curve = training_curve(log)[1:]
    if not curve:
        raise RuntimeError(f"no logged training steps after warm-up in {log}: raise --steps")
    return {"data_s": sum(r["data_s"] for r in curve) / len(curve),
            "updt_s": sum(r["updt_s"] for r in curve) / len(curve), "logged_rows": len(curve)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", type=Path, required=True, help="the LeRobotDataset the preset trains on")
    parser.add_argument("--baseline", required=True, help="the git commit to compare with (e.g. a2a6074)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default="cpu_cloud", help="a `cyclemanip bench` preset (its flags and batch)")
    parser.add_argument("--method", default="cyclemanip")
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    from lerobot_cyclemanip.bench.presets import PRESETS, method_flags

    if not (args.dataset / "meta" / "info.json").exists():
        parser.error(f"--dataset {args.dataset}: no LeRobotDataset there (meta/info.json); give a bench folder's "
                     "datasets/TASK")
    args.out = args.out.resolve()  # the trees are compared by absolute path
    args.out.mkdir(parents=True, exist_ok=True)
    preset = PRESETS[args.preset]
    rev = short_rev(args.baseline)
    flags = [*method_flags(args.method, preset), "--dataset.repo_id=local/train_step_bench",
             f"--dataset.root={args.dataset.resolve()}", f"--steps={args.steps}", f"--batch_size={preset.batch_size}",
             "--save_checkpoint=false", f"--log_freq={max(1, args.steps // 6)}", "--num_workers=0",
             "--policy.push_to_hub=false", "--policy.device=cpu", "--seed=1000"]
    runs: dict[str, list[dict]] = {"baseline": [], "this": []}
    with baseline_tree(rev, args.out) as baseline:
        for i in range(args.rounds):
            for name, tree in (("baseline", baseline), ("this", REPO_ROOT)):
                run_dir = args.out / f"{name}_{i}"
                subprocess.run(["rm", "-rf", str(run_dir)], check=True)
                print(f"[train_step_bench] round {i + 1}/{args.rounds}: {name} ({tree}), {args.steps} steps",
                      flush=True)
                runs[name].append(timed_training(tree, flags, run_dir, args.out / f"{name}_{i}.log", preset.threads))

    def mean(name, key):
        return sum(r[key] for r in runs[name]) / len(runs[name])

    b = {k: mean("baseline", k) for k in ("data_s", "updt_s")}
    t = {k: mean("this", k) for k in ("data_s", "updt_s")}
    result = {"command": " ".join(["python benchmarks/train_step_bench.py", *sys.argv[1:]]),
              "date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "baseline": rev,
              "preset": args.preset, "method": args.method, "dataset": str(args.dataset), "runs": runs,
              "baseline_mean": b, "this_mean": t,
              "data_ratio": b["data_s"] / t["data_s"], "update_ratio": b["updt_s"] / t["updt_s"],
              "step_ratio": (b["data_s"] + b["updt_s"]) / (t["data_s"] + t["updt_s"])}
    lines = [f"Command: `{result['command']}` ({result['date']}, {result['cpus']} CPUs, preset {args.preset}, "
             f"{args.method}, batch {preset.batch_size}, {args.steps} steps x {args.rounds} rounds each, alternated)", "",
             f"| step part | baseline {rev} | this tree | baseline / this |", "|---|---|---|---|",
             f"| loading (data_s) | {b['data_s']:.3f} s | {t['data_s']:.3f} s | {result['data_ratio']:.2f}x |",
             f"| update (updt_s) | {b['updt_s']:.3f} s | {t['updt_s']:.3f} s | {result['update_ratio']:.2f}x |",
             f"| whole step | {b['data_s'] + b['updt_s']:.3f} s | {t['data_s'] + t['updt_s']:.3f} s | "
             f"{result['step_ratio']:.2f}x |"]
    (args.out / "train_step.md").write_text("\n".join(lines) + "\n")
    (args.out / "train_step.json").write_text(json.dumps(result, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
