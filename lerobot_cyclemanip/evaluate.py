"""`cyclemanip eval`: `lerobot-eval` plus the paper's cycle metrics.

    cyclemanip eval --policy.path=CKPT --env.type=cyclemanip --env.task=BottleShaking-v0 \\
                    --eval.n_episodes=40 --output_dir=DIR [any other lerobot-eval flag]

It runs the real `lerobot-eval` with the same flags, adding `--env.report_path=DIR/cycle_reports.jsonl`
(and `--env.cycles=1-8` unless given, so consecutive seeds command every N equally). LeRobot's eval reports
exact-count success only, because its rollout drops custom metrics; the env wrapper writes one cycle report
per episode, and this command summarises them into DIR/cycle_metrics.json: Suc (%), Cyc (mean |counted -
N|), exact-count rate, overall and per commanded N, next to LeRobot's own eval_info.json.

One checkpoint can be evaluated in slices, on several cores or machines: each slice a `cyclemanip eval`
with its own `--seed` (the first seed) and `--eval.n_episodes`, then

    cyclemanip eval --merge SLICE_DIR... --output_dir DIR

joins their per-episode reports into one DIR/cycle_metrics.json, equal to what a single run over the same
seeds writes. Slices that evaluated something else (another checkpoint, task, obs type, count range,
episode length or policy override), or that share a seed, are refused with the difference named, and
nothing is written. Each run records its flags in DIR/cyclemanip_eval.json for that check.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

from gym_cyclemanip.counting import summarize

REPORTS = "cycle_reports.jsonl"
METRICS = "cycle_metrics.json"
RECORD = "cyclemanip_eval.json"
# Flags that only say which seeds a slice ran, how fast, or where it wrote: slices may differ in them.
SLICE_FLAGS = ("--seed", "--eval.n_episodes", "--eval.batch_size", "--eval.use_async_envs", "--output_dir",
               "--env.report_path")


def _flag(args: list[str], name: str) -> str | None:
    for i, a in enumerate(args):
        if a.startswith(f"{name}="):
            return a.split("=", 1)[1]
        if a == name and i + 1 < len(args):
            return args[i + 1]
    return None


def load_reports(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def cycle_metrics(reports: list[dict]) -> dict:
    """Suc / Cyc overall and per commanded N, with the seeds and failure reasons."""
    by_n = defaultdict(list)
    for r in reports:
        by_n[int(r["target_cycles"])].append(r)
    failures = defaultdict(int)
    for r in reports:
        if not r["success"]:
            failures[r.get("failure") or "unknown"] += 1
    return {"overall": summarize(reports), "per_n": {n: summarize(rs) for n, rs in sorted(by_n.items())},
            "seeds": sorted(int(r["seed"]) for r in reports), "failures": dict(failures)}


def _settings(args: list[str]) -> dict[str, str]:
    """The flags of a `cyclemanip eval` that decide what is evaluated (not which seeds, nor how fast)."""
    out = {}
    for i, a in enumerate(args):
        if not a.startswith("--"):
            continue
        name, value = (a.split("=", 1) + [None])[:2] if "=" in a else (a, None)
        if value is None and i + 1 < len(args) and not args[i + 1].startswith("--"):
            value = args[i + 1]
        if name not in SLICE_FLAGS:
            out[name] = value
    out.setdefault("--env.type", "cyclemanip")  # what run_eval adds when not given
    out.setdefault("--env.cycles", "1-8")
    return out


def merge_slices(slices: list[Path], out_dir: Path) -> dict:
    """Join the reports of `cyclemanip eval` slices into one cycle_metrics.json in `out_dir` (see the module
    docstring). Raises SystemExit naming the problem before anything is written."""
    if not slices:
        raise SystemExit("error: --merge needs at least one slice folder")
    if out_dir.exists():
        raise SystemExit(f"error: --output_dir {out_dir} exists; choose a new folder (nothing was changed)")
    records, reports, seen = [], [], {}
    for folder in slices:
        for name in (RECORD, REPORTS):
            if not (folder / name).exists():
                raise SystemExit(f"error: {folder} has no {name}: it is not a finished `cyclemanip eval` folder "
                                 "(one made before slices were supported has no record: rerun it)")
        record = json.loads((folder / RECORD).read_text())
        if records and record["settings"] != records[0][1]["settings"]:
            a, b = records[0][1]["settings"], record["settings"]
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise SystemExit(f"error: {folder} evaluated something else than {records[0][0]}: "
                             + ", ".join(f"{k} = {b.get(k)!r} vs {a.get(k)!r}" for k in diff)
                             + " (nothing was written)")
        records.append((folder, record))
        kept = sorted(load_reports(folder / REPORTS), key=lambda r: r["seed"])[: record["n_episodes"]]
        for r in kept:
            if r["seed"] in seen:
                raise SystemExit(f"error: seed {r['seed']} was evaluated by both {seen[r['seed']]} and {folder}; "
                                 "slices must not overlap (nothing was written)")
            seen[r["seed"]] = folder
        reports += kept
    reports.sort(key=lambda r: r["seed"])
    metrics = cycle_metrics(reports)
    infos = [json.loads((f / "eval_info.json").read_text())["overall"] for f, _ in records
             if (f / "eval_info.json").exists()]
    if len(infos) == len(records):  # LeRobot's own success rate, episode-weighted as one run would count it
        n = sum(i["n_episodes"] for i in infos)
        metrics["lerobot_pc_success"] = sum(i["pc_success"] * i["n_episodes"] for i in infos) / max(n, 1)
    metrics["slices"] = [str(f) for f, _ in records]
    out_dir.mkdir(parents=True)
    with (out_dir / REPORTS).open("w") as f:
        f.writelines(json.dumps(r) + "\n" for r in reports)
    (out_dir / METRICS).write_text(json.dumps(metrics, indent=2))
    (out_dir / RECORD).write_text(json.dumps({"settings": records[0][1]["settings"], "n_episodes": len(reports),
                                              "merged_from": metrics["slices"]}, indent=2))
    return metrics


def _print_metrics(metrics: dict, out_dir: Path) -> None:
    o = metrics["overall"]
    print(f"cycle metrics over {o['episodes']} episodes: Suc {o['success_rate']:.1f}%  Cyc {o['cycle_deviation']:.2f}"
          f"  exact count {o['exact_count_rate']:.1f}%")
    for n, m in metrics["per_n"].items():
        print(f"  N={n}: {m['episodes']} episodes, Suc {m['success_rate']:.1f}%, Cyc {m['cycle_deviation']:.2f}")
    print(f"wrote {out_dir / METRICS} and {out_dir / REPORTS}")


def _refuse_a_policy_that_does_not_fit(args: list[str]) -> None:
    """Before anything heavy starts: a local checkpoint whose inputs the env does not give (another task's) is
    refused with what to run instead (lerobot_cyclemanip/policy_fit.py)."""
    policy = _flag(args, "--policy.path")
    if policy is None or not Path(policy).is_dir():
        return  # a Hub id, or no policy: lerobot-eval says what is wrong
    from lerobot_cyclemanip.env_features import DEFAULT_OBS_TYPE, DEFAULT_TASK
    from lerobot_cyclemanip.policy_fit import misfit

    try:
        problem = misfit(Path(policy), _flag(args, "--env.task") or DEFAULT_TASK,
                         _flag(args, "--env.obs_type") or DEFAULT_OBS_TYPE)
    except (ValueError, FileNotFoundError) as err:  # an unknown task, a folder that is no checkpoint
        raise SystemExit(f"error: {err}") from None
    if problem:
        raise SystemExit(f"error: {problem}\nNothing was run.")


def run_eval(args: list[str]) -> int:
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        return 0
    if "--merge" in args:
        i = args.index("--merge")
        slices = [Path(a) for a in args[i + 1:] if not a.startswith("--")]
        out = _flag(args, "--output_dir")
        if out is None:
            raise SystemExit("error: --merge needs --output_dir=DIR for the merged metrics")
        _print_metrics(merge_slices(slices, Path(out)), Path(out))
        return 0
    if _flag(args, "--env.type") not in (None, "cyclemanip"):
        raise SystemExit("error: cyclemanip eval evaluates on --env.type=cyclemanip; use lerobot-eval for "
                         "other envs")
    _refuse_a_policy_that_does_not_fit(args)
    out = _flag(args, "--output_dir")
    extra = []
    if out is None:
        out = f"outputs/eval/{time.strftime('%Y-%m-%d/%H-%M-%S')}_cyclemanip"
        extra.append(f"--output_dir={out}")
    out_dir = Path(out)
    if out_dir.exists():
        raise SystemExit(f"error: --output_dir {out_dir} exists; choose a new folder (nothing was changed)")
    out_dir.mkdir(parents=True)
    reports = out_dir / REPORTS
    n_episodes = int(_flag(args, "--eval.n_episodes") or 50)
    (out_dir / RECORD).write_text(json.dumps({"settings": _settings(args), "n_episodes": n_episodes,
                                              "seed": int(_flag(args, "--seed") or 1000)}, indent=2))
    extra.append(f"--env.report_path={reports.resolve()}")
    if _flag(args, "--env.type") is None:
        extra.append("--env.type=cyclemanip")
    if _flag(args, "--env.cycles") is None:
        extra.append("--env.cycles=1-8")
    cmd = [str(Path(sys.executable).parent / "lerobot-eval"), *args, *extra]
    code = subprocess.call(cmd)
    if code != 0:
        return code
    if not reports.exists():
        raise SystemExit(f"error: lerobot-eval finished but wrote no cycle reports to {reports}")
    # lerobot-eval runs whole batches and keeps the first n_episodes (seeds start_seed, start_seed + 1, ...);
    # the last batch's extra episodes are dropped here the same way.
    kept = sorted(load_reports(reports), key=lambda r: r["seed"])[:n_episodes]
    metrics = cycle_metrics(kept)
    info_path = out_dir / "eval_info.json"
    if info_path.exists():
        metrics["lerobot_pc_success"] = json.loads(info_path.read_text())["overall"]["pc_success"]
    (out_dir / METRICS).write_text(json.dumps(metrics, indent=2))
    _print_metrics(metrics, out_dir)
    return 0
