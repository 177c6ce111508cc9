"""The end of `cyclemanip demo`: a policy trained with this package, in closed loop, on a seed it never saw.

The repository ships the `cpu` bench preset's cyclemanip checkpoints (checkpoints/README.md says how they were
trained). This runs one of them on a fresh seed through the real `cyclemanip eval` (= lerobot-eval plus the
cycle report) and `cyclemanip viz`, and leaves in OUT:

    policy_eval/videos/.../eval_episode_0.mp4   the head camera: the arm does the task N times and stops
    policy_eval/cycle_reports.jsonl             the evaluator's report (counted vs commanded, end condition)
    policy_episode.rrd                          the same episode for rerun: camera, cloud, ee traces, count,
                                                true vs predicted progress (`rerun policy_episode.rrd`)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
CHECKPOINTS = REPO_ROOT / "checkpoints" / "cpu"


def checkpoint(task: str) -> Path:
    path = CHECKPOINTS / task
    if not (path / "model.safetensors").exists():
        have = sorted(p.name for p in CHECKPOINTS.iterdir()) if CHECKPOINTS.exists() else []
        raise FileNotFoundError(f"no trained checkpoint for {task!r} in {CHECKPOINTS} (have: {have or 'none'}); "
                                "the checkpoints ship with the git repository, not with the PyPI package")
    return path


def run_showcase(task: str, seed: int, out: Path) -> dict:
    """One closed-loop episode of the shipped checkpoint of `task` on `seed`; returns its cycle report."""
    from gym_cyclemanip import gym_id

    ckpt = checkpoint(task)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ev = out / "policy_eval"
    if ev.exists():
        import shutil

        shutil.rmtree(ev)  # the demo's own output folder: a rerun replaces it
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), HF_HUB_OFFLINE="1")
    subprocess.run([str(bin_dir / "cyclemanip"), "eval", f"--policy.path={ckpt}",
                    f"--env.task={gym_id(task).split('/', 1)[1]}", "--env.obs_type=state", "--eval.n_episodes=1",
                    "--eval.batch_size=1", "--eval.use_async_envs=false", "--policy.device=cpu", f"--seed={seed}",
                    f"--output_dir={ev}"], check=True, env=env, stdout=subprocess.DEVNULL)
    rrd = out / "policy_episode.rrd"
    subprocess.run([str(bin_dir / "cyclemanip"), "viz", "--policy", str(ckpt), "--task", task, "--seed", str(seed),
                    "--save", str(rrd)], check=True, env=env, stdout=subprocess.DEVNULL)
    report = json.loads((ev / "cycle_reports.jsonl").read_text().splitlines()[0])
    videos = sorted(ev.rglob("*.mp4"))
    verdict = "success" if report["success"] else f"failed: {report['failure']}"
    print(f"\nthe shipped cyclemanip policy on {task}, seed {seed} (never seen in training): commanded "
          f"{report['target_cycles']}, counted {report['counted_cycles']}, end condition "
          f"{'met' if report['end_condition_met'] else 'not met'} after {report['steps']} steps: {verdict}")
    print(f"  video:  {videos[0] if videos else '(none written)'}")
    print(f"  report: {ev / 'cycle_reports.jsonl'}")
    print(f"  rerun:  {rrd}  (open with `rerun {rrd}`)")
    return report
