"""The end of `cyclemanip demo`: a policy trained with this package, in closed loop, on a seed it never saw.

The repository ships cyclemanip checkpoints (checkpoints/README.md says how they were trained): `cloud/<task>`,
which read the head camera's point cloud (what a robot with a depth camera has) and which the demo prefers, and
`cpu/<task>`, which read the simulator's object state. This runs one of them on a fresh seed through the real
`cyclemanip eval` (= lerobot-eval plus the cycle report) and `cyclemanip viz`, and leaves in OUT:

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
CHECKPOINTS = REPO_ROOT / "checkpoints"
KINDS = ("cloud", "cpu")  # point clouds first: the policy a robot could run


def checkpoint(task: str, kind: str | None = None) -> Path:
    """The shipped checkpoint of `task`: the cloud one where there is one, else the object-state one."""
    for k in [kind] if kind else KINDS:
        path = CHECKPOINTS / k / task
        if (path / "model.safetensors").exists():
            return path
    have = sorted(f"{p.parent.name}/{p.name}" for p in CHECKPOINTS.glob("*/*") if (p / "model.safetensors").exists())
    raise FileNotFoundError(f"no trained checkpoint for {task!r} in {CHECKPOINTS} (have: {', '.join(have) or 'none'}); "
                            "the checkpoints ship with the git repository, not with the PyPI package")


def env_settings(ckpt: Path) -> dict:
    """The env a checkpoint runs in: its observation type, and for clouds the camera size and points it was
    trained with (its config records both)."""
    config = json.loads((Path(ckpt) / "config.json").read_text())
    cloud = config.get("input_features", {}).get("observation.point_cloud")
    if config.get("high_overhead_key") == "observation.point_cloud" and cloud is not None:
        return {"obs_type": "point_cloud", "image_size": int(config.get("camera_size") or 128),
                "n_points": int(cloud["shape"][0])}
    return {"obs_type": "state"}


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
    env_flags = [f"--env.{k}={v}" for k, v in env_settings(ckpt).items()]
    log = out / "policy_run.log"  # lerobot-eval's config dump and INFO lines: kept, not printed
    with log.open("w") as f:
        for cmd in ([str(bin_dir / "cyclemanip"), "eval", f"--policy.path={ckpt}",
                     f"--env.task={gym_id(task).split('/', 1)[1]}", *env_flags, "--eval.n_episodes=1",
                     "--eval.batch_size=1", "--eval.use_async_envs=false", "--policy.device=cpu", f"--seed={seed}",
                     f"--output_dir={ev}"],
                    [str(bin_dir / "cyclemanip"), "viz", "--policy", str(ckpt), "--task", task, "--seed", str(seed),
                     "--save", str(out / "policy_episode.rrd")]):
            f.write(f"$ {' '.join(cmd)}\n")
            f.flush()
            if subprocess.run(cmd, env=env, stdout=f, stderr=subprocess.STDOUT).returncode != 0:
                tail = "\n".join(log.read_text().splitlines()[-30:])
                raise RuntimeError(f"{cmd[1]} of the shipped policy failed (log: {log}):\n{tail}")
    rrd = out / "policy_episode.rrd"
    report = json.loads((ev / "cycle_reports.jsonl").read_text().splitlines()[0])
    videos = sorted(ev.rglob("*.mp4"))
    verdict = "success" if report["success"] else f"failed: {report['failure']}"
    reads = "point clouds" if env_settings(ckpt)["obs_type"] == "point_cloud" else "the simulator's object state"
    print(f"\nthe shipped cyclemanip policy ({ckpt.relative_to(REPO_ROOT) if ckpt.is_relative_to(REPO_ROOT) else ckpt}, "
          f"reading {reads}) on {task}, seed {seed} (never seen in training): commanded "
          f"{report['target_cycles']}, counted {report['counted_cycles']}, end condition "
          f"{'met' if report['end_condition_met'] else 'not met'} after {report['steps']} steps: {verdict}")
    print(f"  video:  {videos[0] if videos else '(none written)'}")
    print(f"  report: {ev / 'cycle_reports.jsonl'}")
    print(f"  rerun:  {rrd}  (open with `rerun {rrd}`)")
    return report
