"""Does each task's scripted expert survive generate's noise injection? Kept fraction of noisy attempts per task,
noise level and commanded count; writes docs/noisy_experts.md and docs/noisy_experts.json.

    .venv/bin/python benchmarks/noisy_expert_bench.py                   # 8 tasks x 3 sigmas x N = 1, 5, 8, 16 seeds
    .venv/bin/python benchmarks/noisy_expert_bench.py --tasks carrot_cutting --sigmas 0.005 --seeds 4  # a check

Each attempt is exactly what `cyclemanip generate --noise SIGMA` tries for a noise-injected episode
(lerobot_cyclemanip.recording: AR(1) noise with rho 0.9 on the 12 arm joint targets while the plan runs, the
clean action recorded, the episode limit, the still frames after the end, the env's own evaluator deciding), without
rendering (the simulation does not depend on it) and without writing anything. Attempt i of a (task, sigma, N)
cell runs the seed generate gives episode 1000 + i's first attempt (recording.episode_seed(0, 1000 + i, 0)), so
every sigma and N sees the same layouts. A kept fraction near zero means generation gives up on that count (it
tries 30 seeds per episode); the failure reasons say why the noisy expert failed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

DOCS = Path(__file__).resolve().parents[1] / "docs"
RHO = 0.9  # generate's default --noise-rho


def _reason(text: str) -> str:
    """A failure reason without its episode's numbers in parentheses, so that equal causes add up."""
    head, _, rest = text.partition(" (")
    if head.startswith("not finished after"):
        return "not finished within the limit: " + rest.rstrip(")").split(":")[0]
    return head


def run_task(task: str, sigmas: list[float], counts: list[int], seeds: int) -> list[dict]:
    import gymnasium as gym

    import gym_cyclemanip  # noqa: F401  (registers the envs)
    from gym_cyclemanip import gym_id
    from lerobot_cyclemanip.recording import HOLD_STEPS, NoiseSpec, _attempt, episode_seed

    env = gym.make(gym_id(task), obs_type="state")
    base, limit = env.unwrapped, env.spec.max_episode_steps
    rows = []
    for sigma in sigmas:
        for n in counts:
            started, kept, reasons = time.time(), 0, Counter()
            for i in range(seeds):
                seed = episode_seed(0, 1000 + i, 0)
                _, _, _, reason = _attempt(base, seed, n, NoiseSpec(sigma, RHO), limit, HOLD_STEPS, record=False)
                kept += reason is None
                if reason is not None:
                    reasons[_reason(reason)] += 1
            rows.append({"task": task, "sigma": sigma, "n": n, "attempts": seeds, "kept": kept,
                         "reasons": dict(reasons.most_common()), "seconds": round(time.time() - started, 1)})
            print(f"{task} sigma {sigma} N={n}: kept {kept}/{seeds}", flush=True)
    env.close()
    return rows


def main() -> None:
    from lerobot_cyclemanip.bench.presets import ALL_TASKS, PRESETS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=",".join(ALL_TASKS))
    ap.add_argument("--sigmas", default="0.02,0.01,0.005")
    ap.add_argument("--counts", default="1,5,8")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=DOCS)
    args = ap.parse_args()
    tasks = args.tasks.split(",")
    sigmas, counts = [float(s) for s in args.sigmas.split(",")], [int(n) for n in args.counts.split(",")]
    started = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = [r for part in pool.map(run_task, tasks, [sigmas] * len(tasks), [counts] * len(tasks),
                                       [args.seeds] * len(tasks)) for r in part]
    cpu = PRESETS["cpu"]
    record = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": platform.platform(), "cpus": os.cpu_count(),
              "command": "python benchmarks/noisy_expert_bench.py " + " ".join(
                  f"--{k} {v}" for k, v in (("tasks", args.tasks), ("sigmas", args.sigmas), ("counts", args.counts),
                                             ("seeds", args.seeds))),
              "rho": RHO, "seconds": round(time.time() - started, 1), "rows": rows,
              "cpu_preset_noise": {t: cpu.for_task(t).noise for t in tasks}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "noisy_experts.json").write_text(json.dumps(record, indent=1))
    lines = ["# Noisy experts: which noise level each task's expert survives", "",
             f"Measured {record['date']} ({record['cpus']} CPUs) by `{record['command']}` in {record['seconds']:.0f} s "
             f"(benchmarks/noisy_expert_bench.py says how). Kept = noisy attempts that `cyclemanip generate` would keep "
             f"(the env's own evaluator: exactly N counted cycles and the end condition), of {args.seeds} per cell, "
             f"AR(1) joint noise with rho {RHO}. The `cpu` bench preset's noise per task (its `per_task`) is the last "
             "column.", "",
             "| task | " + " | ".join(f"sigma {s:g}, N = {n}" for s in sigmas for n in counts) + " | cpu preset's sigma |",
             "|---|" + "---|" * (len(sigmas) * len(counts) + 1)]
    by = {(r["task"], r["sigma"], r["n"]): r for r in rows}
    for t in tasks:
        cells = [f"{by[t, s, n]['kept']}/{by[t, s, n]['attempts']}" for s in sigmas for n in counts]
        lines.append(f"| {t} | " + " | ".join(cells) + f" | {record['cpu_preset_noise'][t]:g} |")
    lines += ["", "Why the failed attempts failed (all cells of a task and sigma together):", "",
              "| task | sigma | failures: reason (count) |", "|---|---|---|"]
    for t in tasks:
        for s in sigmas:
            total = Counter()
            for n in counts:
                total.update(by[t, s, n]["reasons"])
            if total:
                lines.append(f"| {t} | {s:g} | " + "; ".join(f"{k} ({v})" for k, v in total.most_common(4)) + " |")
    (args.out / "noisy_experts.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
