"""Noise-injected cloud generation, an earlier commit against this tree: wall time, attempts, same dataset.

    .venv/bin/python benchmarks/noisy_generation_bench.py --baseline c0d5be7 --out /tmp/gen_bench \
        [--task block_hammering] [--episodes 48] [--rounds 1]

Runs `cyclemanip generate --cloud-only --noise 0.02 --noise-fraction 1.0` (every episode noise-injected, the
cpu_cloud preset's 128 px depth and 128 points) from the commit `--baseline` (a git worktree under OUT, removed
after the run; benchmarks/baseline_tree.py) and from this tree, alternated, and compares: seconds, kept and
skipped attempts, and whether the two datasets hold the same frames (every numeric column of every episode).
Writes OUT/noisy_generation.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from baseline_tree import REPO_ROOT, baseline_tree, short_rev

LAUNCH = ("import sys, lerobot_cyclemanip.recording as r\n"
          "print('[noisy_generation_bench] source:', r.__file__, flush=True)\n"
          "from lerobot_cyclemanip.cli import main\n"
          "sys.exit(main(sys.argv[1:]))\n")


def timed_generation(tree: Path, args: list[str], root: Path, log: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), HF_HUB_OFFLINE="1", MUJOCO_GL="egl")
    shutil.rmtree(root, ignore_errors=True)
    started = time.time()
    with log.open("w") as f:
        subprocess.run([sys.executable, "-c", LAUNCH, "generate", *args, "--root", str(root)], stdout=f,
                       stderr=subprocess.STDOUT, env=env, cwd=tree, check=True)
    seconds = time.time() - started
    source = next(line for line in log.read_text().splitlines() if "[noisy_generation_bench] source:" in line)
    if not source.split("source:", 1)[1].strip().startswith(str(tree)):
        raise RuntimeError(f"the run meant for {tree} imported another tree ({source}); see {log}")
    record = json.loads((root / "meta" / "cyclemanip.json").read_text())
    return {"seconds": round(seconds, 1), "episodes": len(record["episodes"]),
            "skipped_attempts": sum(len(e["skipped_attempts"]) for e in record["episodes"])}


def same_frames(a: Path, b: Path) -> bool:
    """The two datasets' data files hold equal tables (every column, row for row; Arrow's own equality)."""
    import pyarrow.parquet as pq

    files_a, files_b = sorted((a / "data").rglob("*.parquet")), sorted((b / "data").rglob("*.parquet"))
    if [f.relative_to(a) for f in files_a] != [f.relative_to(b) for f in files_b]:
        return False
    return all(pq.read_table(fa).equals(pq.read_table(fb)) for fa, fb in zip(files_a, files_b, strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="the git commit to compare with")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--task", default="block_hammering")
    parser.add_argument("--episodes", type=int, default=48)
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    args.out = args.out.resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    rev = short_rev(args.baseline)
    gen = ["--task", args.task, "--episodes", str(args.episodes), "--cycles", "1-8", "--repo-id", "local/gen_bench",
           "--image-size", "128", "--n-points", "128", "--cloud-only", "--noise", "0.02", "--noise-fraction", "1.0",
           "--workers", "2", "--overwrite"]
    runs: dict[str, list[dict]] = {"baseline": [], "this": []}
    with baseline_tree(rev, args.out) as baseline:
        for i in range(args.rounds):
            for name, tree in (("baseline", baseline), ("this", REPO_ROOT)):
                print(f"[noisy_generation_bench] round {i + 1}/{args.rounds}: {name} ({tree})", flush=True)
                runs[name].append(timed_generation(tree, gen, args.out / f"{name}_dataset",
                                                   args.out / f"{name}_{i}.log"))
    same = same_frames(args.out / "baseline_dataset", args.out / "this_dataset")

    def mean(name):
        return sum(r["seconds"] for r in runs[name]) / len(runs[name])

    result = {"command": " ".join(["python benchmarks/noisy_generation_bench.py", *sys.argv[1:]]),
              "date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "baseline": rev, "task": args.task,
              "episodes": args.episodes, "generate": "cyclemanip generate " + " ".join(gen), "runs": runs,
              "baseline_s": mean("baseline"), "this_s": mean("this"), "ratio": mean("baseline") / mean("this"),
              "same_frames": same}
    lines = [f"Command: `{result['command']}` ({result['date']}, {result['cpus']} CPUs; `{result['generate']}`, "
             f"{args.rounds} round(s) each, alternated)", "",
             f"| | baseline {rev} | this tree | baseline / this |", "|---|---|---|---|",
             f"| wall time | {result['baseline_s']:.0f} s | {result['this_s']:.0f} s | {result['ratio']:.2f}x |",
             f"| episodes kept / attempts skipped | {runs['baseline'][0]['episodes']} / "
             f"{runs['baseline'][0]['skipped_attempts']} | {runs['this'][0]['episodes']} / "
             f"{runs['this'][0]['skipped_attempts']} | |",
             f"| the same frames | | {'yes' if same else '**no**'} | |"]
    (args.out / "noisy_generation.md").write_text("\n".join(lines) + "\n")
    (args.out / "noisy_generation.json").write_text(json.dumps(result, indent=2))
    print("\n".join(lines))
    if not same:
        sys.exit("the two trees wrote different frames: see the datasets under " + str(args.out))


if __name__ == "__main__":
    main()
