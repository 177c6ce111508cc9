"""Where a state policy's episode leaves the expert's: one seed, the policy in closed loop and the clean expert
from the same reset, step by step (tcp, gripper travel and command, the manipulated object, the count).

    .venv/bin/python benchmarks/trace_policy.py CHECKPOINT TASK SEED [--coeff C] [--every K] [--out trace.json]

CHECKPOINT is a `cyclemanip` checkpoint that reads the object state (a bench folder's
`train/<task>/cyclemanip/checkpoints/last/pretrained_model`, or checkpoints/cpu/<task>); SEED an evaluation seed
(N = 1 + seed mod 8, as `cyclemanip eval` draws it); --coeff the temporal-ensemble coefficient the bench chose
(its `validation/` json), the checkpoint's own otherwise. Prints both episodes side by side every K steps and the
first step where the policy's tcp is more than 2 cm from the expert's; the JSON keeps every step.
This is the tool behind the failure traces in docs/results_all_tasks.md.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def _row(base, info_count: int, action: np.ndarray) -> dict:
    ee = base.wc.ee_pose()  # per arm: tcp xyz, quat wxyz, gripper travel
    return {"tcp": [ee[0:3].round(4).tolist(), ee[8:11].round(4).tolist()],
            "grip": [round(float(ee[7]), 4), round(float(ee[15]), 4)],
            "grip_cmd": [round(float(action[6]), 4), round(float(action[13]), 4)],
            "obj": np.asarray(base.object_pose())[:3].round(4).tolist(), "count": int(info_count),
            # every body the policy observes (the task's state bodies), by name
            "bodies": {b: base.wc.data.xpos[base.wc.model.body(b).id].round(4).tolist()
                       for b in base.cyclic_task.state_bodies}}


def policy_episode(ckpt: Path, task: str, seed: int, coeff: float | None) -> tuple[list[dict], dict, int]:
    import gymnasium as gym
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    import gym_cyclemanip
    from gym_cyclemanip.wrappers import CycleEvalRecorder

    register_third_party_plugins()
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    if coeff is not None:
        cfg.temporal_ensemble_coeff = coeff  # -1.0 weights the newest chunk most, as the bench's candidate
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg)
    policy.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt),
                                         preprocessor_overrides={"device_processor": {"device": "cpu"}})
    env = CycleEvalRecorder(gym.make(gym_cyclemanip.gym_id(task), obs_type="state"), cycles=(1, 8))
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    limit = env.spec.max_episode_steps if env.spec else 400
    torch.manual_seed(seed)
    rows = []
    with torch.inference_mode():
        for _ in range(limit):
            batch = preprocess_observation({k: v[None] for k, v in obs.items()})
            batch["task"] = [base.task_description]
            action = post(policy.select_action(pre(batch)))[0].numpy()
            rows.append(_row(base, info["cycles_done"], action))
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
    report = base.cycle_report().to_dict()
    return rows, report, base.target_cycles


def expert_episode(task: str, seed: int, target: int) -> tuple[list[dict], dict]:
    import gymnasium as gym

    import gym_cyclemanip

    env = gym.make(gym_cyclemanip.gym_id(task), obs_type="state")
    base = env.unwrapped
    base.reset(seed=seed, options={"target_cycles": target})
    expert = base.expert()
    limit = env.spec.max_episode_steps if env.spec else 400
    rows = []
    for _ in range(limit):
        count = base.cyclic_task.cycles_done
        action = expert.act()
        rows.append(_row(base, count, action))
        _, _, terminated, _, _ = base.step(action)
        if terminated:
            break
    return rows, base.cycle_report().to_dict()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("task")
    ap.add_argument("seed", type=int)
    ap.add_argument("--coeff", type=float, default=None, help="temporal-ensemble coefficient (the bench's choice)")
    ap.add_argument("--every", type=int, default=10, help="print every K steps")
    ap.add_argument("--out", type=Path, default=None, help="JSON with every step (default: trace_TASK_SEED.json)")
    args = ap.parse_args()
    pol, pol_report, target = policy_episode(args.checkpoint, args.task, args.seed, args.coeff)
    exp, exp_report = expert_episode(args.task, args.seed, target)
    out = args.out or Path(f"trace_{args.task}_{args.seed}.json")
    out.write_text(json.dumps({"task": args.task, "seed": args.seed, "target": target, "coeff": args.coeff,
                               "policy": {"report": pol_report, "steps": pol},
                               "expert": {"report": exp_report, "steps": exp}}))
    print(f"{args.task} seed {args.seed}, N = {target}")
    for name, rep, rows in (("policy", pol_report, pol), ("expert", exp_report, exp)):
        print(f"  {name}: {len(rows)} steps, counted {rep['counted_cycles']}, success {rep['success']}, "
              f"{rep.get('failure') or ''}")
    apart = next((t for t in range(min(len(pol), len(exp)))
                  if max(np.linalg.norm(np.subtract(pol[t]["tcp"][a], exp[t]["tcp"][a])) for a in (0, 1)) > 0.02), None)
    print(f"  first step with a tcp more than 2 cm from the expert's: {apart}")
    print(" step | policy: tcpL tcpR gripL/cmd gripR/cmd obj count | expert: the same")

    def fmt(r):
        return (f"{np.round(r['tcp'][0], 3)} {np.round(r['tcp'][1], 3)} {r['grip'][0]:.3f}/{r['grip_cmd'][0]:.3f} "
                f"{r['grip'][1]:.3f}/{r['grip_cmd'][1]:.3f} {np.round(r['obj'], 3)} {r['count']}")
    for t in range(0, max(len(pol), len(exp)), args.every):
        print(f" {t:4d} | {fmt(pol[t]) if t < len(pol) else '-':70s} | {fmt(exp[t]) if t < len(exp) else '-'}")
    print(f"every step: {out}")


if __name__ == "__main__":
    main()
