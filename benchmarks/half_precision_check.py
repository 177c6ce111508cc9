"""What storing a checkpoint's weights in float16 costs: the bench's own evaluation against the same seeds run
with `cyclemanip export --half`'s copy, episode by episode.

    .venv/bin/python benchmarks/half_precision_check.py --bench BENCH --task block_hammering \
        [--method cyclemanip] [--work scratch/half_check] [--json docs/half_precision.json]

The float16 copy is evaluated exactly as the bench evaluated the float32 one (its flags, from the bench's
settings, and the coefficient its validation chose); an evaluation already in WORK/eval is reused. Appends one
entry per (bench, task, method) to the JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def reports(folder: Path) -> dict[int, dict]:
    return {r["seed"]: r for r in map(json.loads, (folder / "cycle_reports.jsonl").read_text().splitlines())}


def main() -> None:
    from gym_cyclemanip import gym_id
    from lerobot_cyclemanip.bench.presets import Preset
    from lerobot_cyclemanip.export import bench_checkpoint, export_checkpoint

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", required=True, type=Path)
    ap.add_argument("--task", required=True)
    ap.add_argument("--method", default="cyclemanip")
    ap.add_argument("--work", type=Path, default=Path("scratch/half_check"))
    ap.add_argument("--json", type=Path, default=ROOT / "docs" / "half_precision.json")
    args = ap.parse_args()

    preset = Preset(**json.loads((args.bench / "settings.json").read_text())["settings"])
    reference = args.bench / "eval" / args.task / args.method
    done = json.loads((reference / "execution.json").read_text())
    work = args.work / args.task / args.method
    source = bench_checkpoint(args.bench, args.task, args.method)
    half = export_checkpoint(args.bench, args.task, args.method, work / "checkpoint", half=True, overwrite=True)
    ev = work / "eval"
    if not (ev / "cycle_reports.jsonl").exists():
        flags = [f"--policy.path={half}", f"--env.task={gym_id(args.task).split('/', 1)[1]}",
                 f"--env.obs_type={preset.obs_type}", f"--env.image_size={preset.image_size}",
                 f"--env.n_points={preset.n_points}", f"--eval.n_episodes={done['episodes']}",
                 f"--eval.batch_size={min(preset.eval_batch, done['episodes'])}", f"--seed={done['seed']}",
                 f"--eval.use_async_envs={str(not preset.state_only).lower()}", f"--output_dir={ev}"]
        if done.get("temporal_ensemble_coeff") is not None:
            flags.append(f"--policy.temporal_ensemble_coeff={done['temporal_ensemble_coeff']}")
        if preset.episode_length:
            flags.append(f"--env.episode_length={preset.episode_length}")
        env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OMP_NUM_THREADS="1")
        subprocess.run([str(Path(sys.executable).parent / "cyclemanip"), "eval", *flags], check=True, env=env)
    full, halved = reports(reference), reports(ev)
    changed = sorted(s for s in full if (full[s]["counted_cycles"], full[s]["success"]) !=
                     (halved[s]["counted_cycles"], halved[s]["success"]))
    metrics = lambda folder: json.loads((folder / "cycle_metrics.json").read_text())["overall"]  # noqa: E731
    entry = {"bench_preset": json.loads((args.bench / "settings.json").read_text())["preset"], "task": args.task,
             "method": args.method, "episodes": len(full), "seeds": [min(full), max(full)],
             "float32": metrics(reference), "float16": metrics(ev),
             "size_mb": {"float32": round((source / "model.safetensors").stat().st_size / 1e6, 2),
                         "float16": round((half / "model.safetensors").stat().st_size / 1e6, 2)},
             "episodes_changed": [{"seed": s, "float32": [full[s]["counted_cycles"], full[s]["success"]],
                                   "float16": [halved[s]["counted_cycles"], halved[s]["success"]]} for s in changed]}
    old = json.loads(args.json.read_text()) if args.json.exists() else []
    old = [e for e in old if (e["bench_preset"], e["task"], e["method"]) != (entry["bench_preset"], args.task,
                                                                             args.method)]
    args.json.write_text(json.dumps([*old, entry], indent=2) + "\n")
    print(json.dumps({k: entry[k] for k in ("task", "float32", "float16", "size_mb")}, indent=1))
    print(f"{len(changed)} of {len(full)} episodes changed their count: {changed}")


if __name__ == "__main__":
    main()
