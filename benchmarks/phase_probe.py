"""Where along a demonstration a trained policy departs from the expert: the start, the cycles, the still end.

    .venv/bin/python benchmarks/phase_probe.py --bench OUT --tasks bottle_shaking,block_hammering \
        --methods cyclemanip,cyclemanip_no_history --episodes 16 --out docs/phase_probe   # ~5 min on 2 cores

For each task, the scripted expert records `--episodes` demonstrations from base seed `--seed` (1000; N = 1..8
evenly, recorded the way `cyclemanip generate` records them from its base seed 0, still ending included). Each trained policy of the bench
folder OUT (`OUT/train/TASK/METHOD/checkpoints/last`) is then fed that episode frame by frame through its own
preprocessor and `select_action`, predicting a fresh chunk at every frame (no ensembling, no queue), and its
first action is compared with the expert's on the 12 arm joints. Nothing is executed: every policy sees the
same expert states, so a difference between policies is a difference in what they make of the same input.

Per phase it reports the mean |policy - expert| and the commanded motion |action - joint position| of the
policy and of the expert:
- `start`: the first 20 frames (arms at home, the object on the table, no cycle done yet),
- `cycles`: from the first frame the object is handled to the end condition,
- `end`: the 20 still frames after the end condition (arms at home again, the object back on the table).
A policy that cannot tell the start from the end commands the end's stillness at the start. It also reports
the commanded motion at each of the first frames and at the last (still) frame.

`--handover 0,10,...` then tests that in closed loop: on `--handover-episodes` fresh seeds (from 2000, N = 1..8
evenly; none of them a dataset, validation or evaluation seed) the expert drives the first K control steps
while the policy watches (its `select_action` is called on every frame, so its queue and its ensemble of
chunks are those of a closed-loop run), then the policy acts alone, executed with the checkpoint's own
setting; the env's success and the bench's outcome classes per K. K = 0 is the plain closed loop. Writes
OUT_DIR/phase_probe.json and OUT_DIR/phase_probe.md.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
START_FRAMES = 20  # as many as the still ending (recording.HOLD_STEPS), so the two phases weigh the same


def expert_episodes(task: str, episodes: int, seed: int) -> list:
    import gymnasium as gym

    import gym_cyclemanip
    from lerobot_cyclemanip.recording import record_expert_episode

    env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state")
    try:
        return [record_expert_episode(env, i, 1 + i % 8, seed) for i in range(episodes)]
    finally:
        env.close()


def load_policy(ckpt: Path, fresh_chunks: bool = True):
    """Policy and processors of a checkpoint; `fresh_chunks`: a new chunk at every frame, its first action taken
    (what the policy thinks now, unsmoothed), else executed as trained (ensemble, chunk queue)."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    if fresh_chunks:
        cfg.temporal_ensemble_coeff = None
        cfg.n_action_steps = 1
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg)
    policy.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt),
                                         preprocessor_overrides={"device_processor": {"device": "cpu"}})
    return policy, pre, post


def shadow(policy, pre, post, episode) -> np.ndarray:
    """(T, 14) the policy's action at every frame of the expert's episode."""
    import torch

    frames = episode.frames
    keys = [k for k in ("observation.state", "observation.ee_pose", "observation.environment_state")
            if k in policy.config.input_features]
    policy.reset()
    out = []
    with torch.inference_mode():
        for t in range(len(frames["action"])):
            batch = {k: torch.from_numpy(frames[k][t][None]) for k in keys}
            batch["task"] = [episode.instruction]
            out.append(post(policy.select_action(pre(batch)))[0].numpy())
    return np.stack(out)


def phases(episode) -> dict[str, slice]:
    frames, length = episode.frames, len(episode.frames["action"])
    moved = np.flatnonzero(np.abs(frames["object.pose"][:, :3] - frames["object.pose"][0, :3]).max(1) > 0.005)
    first = int(moved[0]) if len(moved) else START_FRAMES
    return {"start": slice(0, START_FRAMES), "cycles": slice(max(first, START_FRAMES), episode.end_step),
            "end": slice(episode.end_step, length)}


def direction(policy_motion: np.ndarray, expert_motion: np.ndarray) -> float:
    """Mean cosine between the policy's and the expert's commanded motions, over the frames where the expert
    moves (a still expert has no direction to agree with); nan if it never moves."""
    moving = np.linalg.norm(expert_motion, axis=1) > 1e-4
    if not moving.any():
        return float("nan")
    a, b = policy_motion[moving], expert_motion[moving]
    return float(np.mean((a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-12)))


FIRST_FRAMES = 8  # frames of the start reported one by one


def checkpoint(bench: Path, task: str, method: str) -> Path:
    ckpt = bench / "train" / task / method / "checkpoints" / "last" / "pretrained_model"
    if not (ckpt / "config.json").exists():
        raise FileNotFoundError(f"no trained {method} for {task} in {bench}: {ckpt} does not exist; train it "
                                f"with `cyclemanip bench --tasks {task} --methods {method} --out {bench}`")
    return ckpt


def probe(bench: Path, task: str, methods: list[str], episodes: list) -> tuple[dict, dict]:
    """Per method and phase, the means described above; and the commanded motion (mean over the arm joints and
    episodes) of each policy and of the expert at each of the first FIRST_FRAMES frames and at the last one."""
    from lerobot_cyclemanip.recording import ARM_JOINTS

    def first_and_last(motion):
        return np.r_[motion[:FIRST_FRAMES], motion[-1]]

    rows = {}
    first = {"expert": np.mean([first_and_last(np.abs(ep.frames["action"] - ep.frames["observation.state"])
                                               [:, ARM_JOINTS].mean(1)) for ep in episodes], 0).tolist()}
    for method in methods:
        policy, pre, post = load_policy(checkpoint(bench, task, method))
        sums = {p: {"policy_vs_expert": [], "policy_motion": [], "expert_motion": [], "direction": []}
                for p in ("start", "cycles", "end")}
        starts = []
        for ep in episodes:
            pred = shadow(policy, pre, post, ep)[:, ARM_JOINTS]
            expert = ep.frames["action"][:, ARM_JOINTS]
            joints = ep.frames["observation.state"][:, ARM_JOINTS]
            starts.append(first_and_last(np.abs(pred - joints).mean(1)))
            for name, sl in phases(ep).items():
                sums[name]["policy_vs_expert"].append(np.abs(pred[sl] - expert[sl]).mean())
                sums[name]["policy_motion"].append(np.abs(pred[sl] - joints[sl]).mean())
                sums[name]["expert_motion"].append(np.abs(expert[sl] - joints[sl]).mean())
                sums[name]["direction"].append(direction(pred[sl] - joints[sl], expert[sl] - joints[sl]))
        rows[method] = {p: {k: float(np.nanmean(v)) if not np.isnan(v).all() else None for k, v in d.items()}
                        for p, d in sums.items()}
        first[method] = np.mean(starts, 0).tolist()
        print(f"[probe] {task} {method}: " + ", ".join(
            f"{p} {r['policy_vs_expert']:.4f} (motion {r['policy_motion']:.4f} vs {r['expert_motion']:.4f})"
            for p, r in rows[method].items()), flush=True)
    return rows, first


def handover(bench: Path, task: str, method: str, ks: list[int], episodes: int, seed: int) -> dict:
    """Closed-loop episodes in which the expert drives the first K steps: success and outcomes per K."""
    import gymnasium as gym
    import torch

    import gym_cyclemanip
    from lerobot_cyclemanip.bench.report import OUTCOMES, outcome

    policy, pre, post = load_policy(checkpoint(bench, task, method), fresh_chunks=False)
    keys = {"observation.state": "agent_pos", "observation.ee_pose": "ee_pose",
            "observation.environment_state": "environment_state"}
    keys = {k: v for k, v in keys.items() if k in policy.config.input_features}
    env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state")
    base, limit = env.unwrapped, env.spec.max_episode_steps
    rows = {}
    try:
        for k in ks:
            counts = dict.fromkeys(OUTCOMES, 0)
            for i in range(episodes):
                obs, _ = base.reset(seed=seed + i, options={"target_cycles": 1 + i % 8})
                expert = base.expert()
                policy.reset()
                with torch.inference_mode():
                    for t in range(limit):
                        batch = {key: torch.from_numpy(np.asarray(obs[o], np.float32)[None]) for key, o in keys.items()}
                        batch["task"] = [base.task_description]
                        act = post(policy.select_action(pre(batch)))[0].numpy()
                        scripted = expert.act()  # the expert's plan advances either way
                        obs, _, terminated, _, _ = base.step(scripted if t < k else act)
                        if terminated:
                            break
                counts[outcome(base.cycle_report().to_dict())] += 1
            rows[str(k)] = counts
            print(f"[probe] {task} {method}, expert for the first {k} steps: {counts}", flush=True)
    finally:
        env.close()
    return rows


def markdown(results: dict, command: str) -> str:
    lines = ["# Phase probe: the policies against the expert along expert episodes", "",
             f"`{command}`", "",
             "Mean over the 12 arm joints and the episodes, in mrad: |policy - expert| (how far the policy's action",
             "is from the expert's on the same input) and each one's commanded motion |action - joint position|.",
             "`direction` is the mean cosine between the two motions where the expert moves (1: the same way).",
             "", "| task | method | start: policy - expert | start: motion policy / expert | start: direction |"
             " cycles: policy - expert | cycles: direction | end: policy - expert | end: motion policy / expert |",
             "|---|---|---|---|---|---|---|---|---|"]
    for task, rows in results["tasks"].items():
        for method, r in rows.items():
            s, c, e = r["start"], r["cycles"], r["end"]
            lines.append(f"| {task} | {method} | {1e3 * s['policy_vs_expert']:.1f} | {1e3 * s['policy_motion']:.1f} / "
                         f"{1e3 * s['expert_motion']:.1f} | {s['direction']:.2f} | {1e3 * c['policy_vs_expert']:.1f} | "
                         f"{c['direction']:.2f} | "
                         f"{1e3 * e['policy_vs_expert']:.1f} | {1e3 * e['policy_motion']:.1f} / "
                         f"{1e3 * e['expert_motion']:.1f} |")
    frames = next(iter(results["first_frames"].values()))["expert"]
    lines += ["", "Commanded motion (mrad) at each of the first frames, and at the last, still frame of the episode:",
              "", "| task | who | " + " | ".join(f"frame {i}" for i in range(len(frames) - 1)) + " | last frame |",
              "|---|---|" + "---|" * len(frames)]
    for task, rows in results["first_frames"].items():
        for who, r in rows.items():
            lines.append(f"| {task} | {who} | " + " | ".join(f"{1e3 * v:.1f}" for v in r) + " |")
    if results.get("handover"):
        from lerobot_cyclemanip.bench.report import OUTCOMES

        lines += ["", f"Closed loop with the expert driving the first K control steps ({results['handover_episodes']} "
                  f"episodes per row, seeds {results['handover_seed']}.., N = 1 + i mod 8; the env's success):", "",
                  "| task | method | K | " + " | ".join(OUTCOMES) + " |", "|---|---|---|" + "---|" * len(OUTCOMES)]
        for task, by_method in results["handover"].items():
            for method, by_k in by_method.items():
                for k, counts in by_k.items():
                    lines.append(f"| {task} | {method} | {k} | " + " | ".join(str(counts[o]) for o in OUTCOMES) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bench", type=Path, required=True, help="a `cyclemanip bench` output folder")
    ap.add_argument("--tasks", default="bottle_shaking,block_hammering")
    ap.add_argument("--methods", default="cyclemanip,cyclemanip_no_history")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1000, help="the first episode's seed (the evaluation seeds)")
    ap.add_argument("--handover", default="", help="comma-separated K: closed-loop runs with the expert driving "
                    "the first K steps (e.g. 0,10,20); empty: none")
    ap.add_argument("--handover-methods", default=None, help="methods for --handover (default: --methods)")
    ap.add_argument("--handover-episodes", type=int, default=24)
    ap.add_argument("--handover-seed", type=int, default=2000)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import sys

    import torch

    torch.set_num_threads(1)  # as the bench's evaluations: one core each, beside trainings

    methods = args.methods.split(",")
    ks = [int(k) for k in args.handover.split(",") if k.strip()]
    results = {"episodes": args.episodes, "seed": args.seed, "start_frames": START_FRAMES, "tasks": {},
               "first_frames": {}, "handover": {}, "handover_episodes": args.handover_episodes,
               "handover_seed": args.handover_seed}
    for task in args.tasks.split(","):
        eps = expert_episodes(task, args.episodes, args.seed)
        results["tasks"][task], results["first_frames"][task] = probe(args.bench, task, methods, eps)
        if ks:
            results["handover"][task] = {
                m: handover(args.bench, task, m, ks, args.handover_episodes, args.handover_seed)
                for m in (args.handover_methods or args.methods).split(",")}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "phase_probe.json").write_text(json.dumps(results, indent=2))
    command = "python benchmarks/phase_probe.py " + " ".join(sys.argv[1:])
    (args.out / "phase_probe.md").write_text(markdown(results, command))
    print((args.out / "phase_probe.md").read_text())


if __name__ == "__main__":
    main()
