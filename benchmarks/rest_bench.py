"""The end condition's rest test under jitter: the scripted expert with white noise on its arm joint
targets, on every task; writes docs/rest_test.md and docs/rest_test.json.

    .venv/bin/python benchmarks/rest_bench.py                     # 48 episodes x 3 noise levels x 8 tasks
    .venv/bin/python benchmarks/rest_bench.py --episodes 8 --tasks bottle_shaking   # a smoke check
    .venv/bin/python benchmarks/rest_bench.py --legacy 0,5 --tasks egg_beating --merge  # rerun some rows

`--merge` replaces only the rows of the tasks it runs in the existing docs/rest_test.json (same episodes,
seeds and noise levels required) and rewrites docs/rest_test.md from it; the page then says which rows
were rerun, when and how.

Noise N(0, sigma) is drawn independently at every control step for each of the 12 arm joint targets
(not the grippers), for the whole episode, the ending included: the crudest model of a learned policy
that cannot hold still. Episode i runs seed `seed0 + i` with N = 1 + i mod 8 (N = 1..8 evenly); a seed
the expert cannot plan is replaced by `seed + 1000 * k` (k = 1, 2, ...), as recording.py skips them.
`--legacy` also runs the rest test this project used before (largest instantaneous joint speed of every
arm <= 0.05 rad/s for 10 control steps), for comparison on the same episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import gym_cyclemanip  # noqa: E402
from gym_cyclemanip.expert import ExpertPlanningError  # noqa: E402
from gym_cyclemanip.tasks import TASKS  # noqa: E402
from gym_cyclemanip.tasks.base import CyclicTask  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
ARM_JOINTS = np.r_[0:6, 7:13]  # the 14-D action without the two grippers
MAX_REPLACEMENTS = 10
LEGACY_SPEED = 0.05  # rad/s: the instantaneous rest test this project used before


def legacy_arms_still(self) -> tuple[bool, str]:
    """The old rest test (for --legacy): every arm's largest instantaneous joint speed <= 0.05 rad/s."""
    for side in self.wc.arms:
        if self.wc.arm_speed(side) > LEGACY_SPEED:
            return False, f"the {side} arm is still moving"
    return True, ""


def episode(base, limit: int, seed: int, n: int, sigma: float) -> dict | None:
    """One noisy expert episode; None if the expert cannot plan this seed."""
    base.reset(seed=seed, options={"target_cycles": n})
    try:
        expert = base.expert()
    except ExpertPlanningError:
        return None
    # Its own stream per (seed, sigma), so that a level's noise does not depend on the others.
    rng = np.random.default_rng([seed, round(sigma * 1e6)])
    for _ in range(limit):
        action = expert.act()
        action[ARM_JOINTS] += rng.normal(0.0, sigma, ARM_JOINTS.size)
        *_, terminated, _, _ = base.step(action)
        if terminated:
            break
    rep = base.cycle_report()
    return {"seed": seed, "n": base.target_cycles, "success": rep.success, "end": rep.end_condition_met,
            "exact": rep.counted_cycles == base.target_cycles, "counted": rep.counted_cycles,
            "steps": rep.steps, "plan_steps": len(expert), "failure": rep.failure}


def run_level(task: str, episodes: int, seed0: int, sigma: float) -> dict:
    env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state")
    base, limit = env.unwrapped, env.spec.max_episode_steps
    rows, replaced = [], []
    for i in range(episodes):
        n = 1 + i % 8
        for k in range(MAX_REPLACEMENTS):
            seed = seed0 + i + 1000 * k
            row = episode(base, limit, seed, n, sigma)
            if row is not None:
                break
            replaced.append(seed)
        else:
            raise RuntimeError(f"{task}: no plannable seed for episode {i} in {MAX_REPLACEMENTS} tries")
        rows.append(row)
    env.close()
    ended = [r for r in rows if r["end"]]
    return {"episodes": len(rows), "success_pct": 100.0 * np.mean([r["success"] for r in rows]),
            "end_pct": 100.0 * np.mean([r["end"] for r in rows]),
            "exact_pct": 100.0 * np.mean([r["exact"] for r in rows]),
            # control steps from the plan's last target to the end (the plan ends with 12 steps at rest)
            "mean_steps_after_plan": float(np.mean([r["steps"] - r["plan_steps"] for r in ended])) if ended else None,
            "failures": dict(Counter(r["failure"] for r in rows if r["failure"]).most_common()),
            "failed_episodes": [{k: r[k] for k in ("seed", "n", "counted", "steps", "failure")}
                                for r in rows if not r["success"]],
            "replaced_seeds": replaced}


def failure_kind(failure: str) -> str:
    """A failure reason with the numbers of a wrong count left out, so that they group."""
    if failure.startswith("counted "):
        counted, target = int(failure.split()[1]), int(failure.split()[-1])
        return "counted too many cycles" if counted > target else "counted too few cycles"
    return failure


def grouped(failures: dict) -> str:
    kinds = Counter()
    for why, k in failures.items():
        kinds[failure_kind(why)] += k
    return "; ".join(f"{why} ({k})" for why, k in kinds.most_common())


def cell(level: dict) -> str:
    return f"{level['success_pct']:.0f} / {level['end_pct']:.0f} / {level['exact_pct']:.0f}"


def write_report(results: dict, command: str) -> None:
    (DOCS / "rest_test.json").write_text(json.dumps({"command": command, **results}, indent=1))
    m, sigmas = results["machine"], results["sigmas_mrad"]
    legacy = results.get("legacy", {})
    updates = "".join(f" The rows of {', '.join(u['tasks'])} were rerun by `{u['command']}` on {u['date']} "
                      f"({u['machine']['cpus']} CPUs, mujoco {u['machine']['mujoco']})."
                      for u in results.get("updates", []))
    lines = ["# The end condition's rest test under jitter", "",
             f"Produced by `{command}` on {m['date']} ({m['cpus']} CPUs, Python {m['python']}, "
             f"mujoco {m['mujoco']}).{updates}", "",
             f"The scripted expert of every task, {results['episodes']} episodes per task and noise level "
             f"(seeds {results['seed0']}.., N = 1..8 evenly), with white noise N(0, sigma) added at every "
             "control step to each of the 12 arm joint targets (not the grippers) for the whole episode, the "
             "ending included. The rest test is described in [tasks.md](tasks.md#the-end-conditions-rest-test). "
             "Each cell: **success % / end reached % / count exact %**."
             + (" The \"before\" columns run the same episodes with the rest test this project used "
                "before (every arm's largest instantaneous joint speed <= 0.05 rad/s for 10 control steps), "
                "everything else as now." if legacy else ""), "",
             "| task | " + " | ".join(f"sigma = {s:g} mrad" for s in sigmas)
             + "".join(f" | before: instantaneous test, {s:g} mrad" for s in legacy.get("sigmas_mrad", [])) + " |",
             "|---|" + "---|" * (len(sigmas) + len(legacy.get("sigmas_mrad", [])))]
    for task, levels in results["tasks"].items():
        old = legacy.get("tasks", {}).get(task, {})
        lines.append(f"| {task} | " + " | ".join(cell(levels[str(s)]) for s in sigmas)
                     + "".join(f" | {cell(old[str(s)])}" for s in legacy.get("sigmas_mrad", [])) + " |")
    lines += ["", "Control steps from the expert plan's last target to the end (mean over the episodes that "
              "ended; the plan already ends with 12 steps at rest):", "",
              "| task | " + " | ".join(f"{s:g} mrad" for s in sigmas) + " |", "|---|" + "---|" * len(sigmas)]
    for task, levels in results["tasks"].items():
        vals = [levels[str(s)]["mean_steps_after_plan"] for s in sigmas]
        lines.append(f"| {task} | " + " | ".join("-" if v is None else f"{v:.1f}" for v in vals) + " |")
    lines += ["", "## Failure reasons (the cycle report's `failure`, episodes of each)", "",
              "Wrong counts are grouped here; rest_test.json lists every failed episode (seed, N, count, "
              "reason).", ""]
    for task, levels in results["tasks"].items():
        for s in sigmas:
            if levels[str(s)]["failures"]:
                lines.append(f"- {task}, {s:g} mrad: {grouped(levels[str(s)]['failures'])}")
    for task, levels in legacy.get("tasks", {}).items():
        for s in legacy["sigmas_mrad"]:
            if levels[str(s)]["failures"]:
                lines.append(f"- {task}, {s:g} mrad, before: {grouped(levels[str(s)]['failures'])}")
    replaced = {t: sorted({x for lv in levels.values() for x in lv["replaced_seeds"]})
                for t, levels in results["tasks"].items()}
    replaced = {t: v for t, v in replaced.items() if v}
    lines += ["", "Seeds the expert could not plan (replaced by seed + 1000): "
              + ("; ".join(f"{t}: {v}" for t, v in replaced.items()) if replaced else "none") + "."]
    (DOCS / "rest_test.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default="all", help="comma-separated task names, or all")
    p.add_argument("--episodes", type=int, default=48)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--sigmas", default="0,5,10", help="noise levels in mrad, comma-separated")
    p.add_argument("--legacy", default="", help="noise levels (mrad) at which to also run the old "
                   "instantaneous rest test, e.g. 0,5; empty: none")
    p.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    p.add_argument("--merge", action="store_true", help="replace only these tasks' rows in the existing "
                   "docs/rest_test.json and .md (same episodes, seeds, noise levels)")
    args = p.parse_args()
    tasks = sorted(TASKS) if args.tasks == "all" else args.tasks.split(",")
    sigmas = [float(s) for s in args.sigmas.split(",")]
    legacy_sigmas = [float(s) for s in args.legacy.split(",")] if args.legacy else []
    if args.merge:  # fail before the run, not after it
        old = json.loads((DOCS / "rest_test.json").read_text())
        here = {"episodes": args.episodes, "seed0": args.seed0, "sigmas_mrad": sigmas}
        bad = [k for k in here if old[k] != here[k]]
        if bad or old.get("legacy", {}).get("sigmas_mrad", []) != legacy_sigmas:
            raise SystemExit(f"--merge: {', '.join(bad) or 'the --legacy noise levels'} differ from "
                             "docs/rest_test.json's")
    import mujoco

    results = {"machine": {"date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(),
                           "platform": platform.platform(), "python": platform.python_version(),
                           "mujoco": mujoco.__version__},
               "episodes": args.episodes, "seed0": args.seed0, "sigmas_mrad": sigmas, "tasks": {}}
    for task in tasks:
        results["tasks"][task] = {}
        for s in sigmas:
            t0 = time.perf_counter()
            level = run_level(task, args.episodes, args.seed0, s / 1000)
            results["tasks"][task][str(s)] = level
            print(f"{task} {s:g} mrad: {cell(level)} ({time.perf_counter() - t0:.0f} s) {level['failures']}",
                  flush=True)
    if legacy_sigmas:
        results["legacy"] = {"sigmas_mrad": legacy_sigmas, "tasks": {}}
        current = CyclicTask.arms_still
        CyclicTask.arms_still = legacy_arms_still
        try:
            for task in tasks:
                results["legacy"]["tasks"][task] = {}
                for s in legacy_sigmas:
                    level = run_level(task, args.episodes, args.seed0, s / 1000)
                    results["legacy"]["tasks"][task][str(s)] = level
                    print(f"{task} {s:g} mrad, before: {cell(level)} {level['failures']}", flush=True)
        finally:
            CyclicTask.arms_still = current
    command = "python benchmarks/rest_bench.py " + " ".join(sys.argv[1:])
    if args.merge:
        command, results = merged(results, command.strip())
    if not args.no_write:
        write_report(results, command.strip())
        print(f"wrote {DOCS / 'rest_test.md'} and {DOCS / 'rest_test.json'}")


def merged(new: dict, command: str) -> tuple[str, dict]:
    """The existing docs/rest_test.json with the rows of the tasks in `new` replaced (for --merge);
    returns its original command and the merged results, which record this update."""
    old = json.loads((DOCS / "rest_test.json").read_text())
    for key in ("episodes", "seed0", "sigmas_mrad"):
        if old[key] != new[key]:
            raise SystemExit(f"--merge: {key} is {new[key]} here but {old[key]} in docs/rest_test.json")
    if new.get("legacy", {}).get("sigmas_mrad", old.get("legacy", {}).get("sigmas_mrad")) != \
            old.get("legacy", {}).get("sigmas_mrad"):
        raise SystemExit("--merge: the --legacy noise levels differ from docs/rest_test.json's")
    original = old.pop("command")
    for task, levels in new["tasks"].items():
        old["tasks"][task] = levels
        if "legacy" in old:
            if task not in new.get("legacy", {}).get("tasks", {}):
                raise SystemExit("--merge: docs/rest_test.json has legacy rows; run with the same --legacy")
            old["legacy"]["tasks"][task] = new["legacy"]["tasks"][task]
    old["tasks"] = dict(sorted(old["tasks"].items()))
    if "legacy" in old:
        old["legacy"]["tasks"] = dict(sorted(old["legacy"]["tasks"].items()))
    old["updates"] = old.get("updates", []) + [{"tasks": sorted(new["tasks"]), "command": command,
                                                 "date": new["machine"]["date"], "machine": new["machine"]}]
    return original, old


if __name__ == "__main__":
    main()
