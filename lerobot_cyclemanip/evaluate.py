"""`cyclemanip eval`: `lerobot-eval` plus the paper's cycle metrics.

    cyclemanip eval --policy.path=CKPT --env.type=cyclemanip --env.task=BottleShaking-v0 \\
                    --eval.n_episodes=40 --output_dir=DIR [any other lerobot-eval flag]

It runs the real `lerobot-eval` with the same flags, adding `--env.report_path=DIR/cycle_reports.jsonl`
(and `--env.cycles=1-8` unless given, so consecutive seeds command every N equally). LeRobot's eval reports
exact-count success only, because its rollout drops custom metrics; the env wrapper writes one cycle report
per episode, and this command summarises them into DIR/cycle_metrics.json: Suc (%), Cyc (mean |counted -
N|), exact-count rate, overall and per commanded N, next to LeRobot's own eval_info.json.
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


def run_eval(args: list[str]) -> int:
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        return 0
    if _flag(args, "--env.type") not in (None, "cyclemanip"):
        raise SystemExit("error: cyclemanip eval evaluates on --env.type=cyclemanip; use lerobot-eval for "
                         "other envs")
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
    n_episodes = int(_flag(args, "--eval.n_episodes") or 50)
    kept = sorted(load_reports(reports), key=lambda r: r["seed"])[:n_episodes]
    metrics = cycle_metrics(kept)
    info_path = out_dir / "eval_info.json"
    if info_path.exists():
        metrics["lerobot_pc_success"] = json.loads(info_path.read_text())["overall"]["pc_success"]
    (out_dir / METRICS).write_text(json.dumps(metrics, indent=2))
    o = metrics["overall"]
    print(f"cycle metrics over {o['episodes']} episodes: Suc {o['success_rate']:.1f}%  Cyc {o['cycle_deviation']:.2f}"
          f"  exact count {o['exact_count_rate']:.1f}%")
    for n, m in metrics["per_n"].items():
        print(f"  N={n}: {m['episodes']} episodes, Suc {m['success_rate']:.1f}%, Cyc {m['cycle_deviation']:.2f}")
    print(f"wrote {out_dir / METRICS} and {reports}")
    return 0
