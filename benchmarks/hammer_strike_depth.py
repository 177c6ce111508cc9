"""Why a block-hammering policy counts too few: its down-strokes against the counted strikes.

    python benchmarks/hammer_strike_depth.py --seeds 24 --out docs/hammer_strokes_state.json   # the state checkpoint
    python benchmarks/hammer_strike_depth.py --policy checkpoints/cloud/block_hammering --seeds 24 --out docs/hammer_strokes_cloud_5mm.json
    (docs/hammer_strokes_cloud.json: the same command on the first cloud checkpoint, 8 mm data, commit 9ee187b)
    python benchmarks/hammer_strike_depth.py --policy expert --seeds 24 --strike-press 0.008   # docs/hammer_press_sweep.json

Runs the policy on seeds 1000.. (as lerobot-eval does: the same N per seed) with the env its config asks
for (point clouds when it reads `observation.point_cloud`, else the object state), or the scripted expert
without noise. A down-stroke is a dip of the hammer head's height above the block's top by >= 3 cm
(prominence) that ends within 3 cm of the block. Each row: seed, N, counted strikes, down-strokes, and per
down-stroke
- the head's lowest point above the block's top in mm (negative = pressed into it, i.e. contact; sampled once
  per control step, so a stroke a millimetre above may still have touched between samples),
- the horizontal distance in mm from the head's centre to the block's centre,
- the gripper's height above its height at the first down-stroke (if it rises as the head's gap does, the arm
  stops short; if it sinks while the gap grows, the hammer turned in the grasp),
- the handle's pitch in degrees (head end up positive);
and where the gripper took the handle, in mm along it from the expert's grasp point (towards the head positive).
Results: docs/results.md ("Why, measured stroke by stroke") and docs/results_cpu_28k.md."""
import argparse
import json
import sys

import gymnasium as gym
import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins
from scipy.signal import find_peaks

import gym_cyclemanip
import gym_cyclemanip.tasks.block_hammering as hammering
from gym_cyclemanip.wrappers import CycleEvalRecorder

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--policy", default="checkpoints/cpu/block_hammering", help="a checkpoint, or `expert`")
p.add_argument("--seeds", type=int, default=16, help="episodes, from seed --start")
p.add_argument("--start", type=int, default=1000)
p.add_argument("--out", help="write the rows as JSON here")
p.add_argument("--strike-press", type=float, help="with --policy expert: how far (m) its strikes drive \"into\" the "
               "block instead of block_hammering.STRIKE_PRESS")
args = p.parse_args()

torch.set_num_threads(1)
register_third_party_plugins()
if args.policy == "expert":  # the scripted expert on the same seeds, without noise: what was demonstrated
    env_kwargs = dict(obs_type="state")
    if args.strike_press is not None:
        hammering.STRIKE_PRESS = args.strike_press  # read when the expert plans, at each reset
else:
    cfg = PreTrainedConfig.from_pretrained(args.policy)
    pol = get_policy_class(cfg.type).from_pretrained(args.policy)
    pol.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=args.policy,
                                         preprocessor_overrides={"device_processor": {"device": "cpu"}})
    cloud = "observation.point_cloud" in cfg.input_features
    env_kwargs = (dict(obs_type="point_cloud", image_size=cfg.camera_size,
                       n_points=cfg.input_features["observation.point_cloud"].shape[0],
                       cloud_robot_margin=getattr(cfg, "cloud_robot_margin", 0.01))
                  if cloud else dict(obs_type="state"))
rows = []
for seed in range(args.start, args.start + args.seeds):
    env = CycleEvalRecorder(gym.make(gym_cyclemanip.gym_id("block_hammering"), **env_kwargs), cycles=(1, 8))
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    task = base.cyclic_task
    expert = base.expert() if args.policy == "expert" else None
    if expert is None:
        pol.reset()
    gaps, offsets, tcp_z, along, pitch, held = [], [], [], [], [], []
    hammer = base.wc.model.body("hammer").id
    with torch.inference_mode():
        for t in range(env.spec.max_episode_steps):
            if expert is not None:
                a = expert.act()
            else:
                b = preprocess_observation({k: v[None] for k, v in obs.items()})
                b["task"] = [base.task_description]
                a = post(pol.select_action(pre(b)))[0].numpy()
            obs, _, term, trunc, info = env.step(a)
            d = base.wc.data
            head, block = d.geom_xpos[task.head_geom], d.geom_xpos[task.block_geom]
            gaps.append((head[2] - task.head_half[2]) - (block[2] + task.block_half))
            offsets.append(float(np.linalg.norm(head[:2] - block[:2])))
            tcp = base.wc.tcp(task.side)
            tcp_z.append(float(tcp[2]))
            axis = d.xmat[hammer].reshape(3, 3)[:, 0]  # the handle's axis, towards the head
            along.append(float((tcp - d.xpos[hammer]) @ axis))
            pitch.append(float(np.degrees(np.arcsin(np.clip(axis[2], -1, 1)))))
            held.append(bool(task.held))
            if term or trunc:
                break
    env.close()
    gaps = np.array(gaps)
    # down-strokes: minima of the head-block gap at least 3 cm below the neighbouring maxima, near the block
    mins, _ = find_peaks(-gaps, prominence=0.03)
    near = [int(m) for m in mins if gaps[m] < 0.03]
    r = base.cycle_report()
    grasped = held.index(True) + 5 if True in held else None  # settled in the fingers
    rows.append(dict(seed=seed, target=base.target_cycles, counted=r.counted_cycles, strokes=len(near),
                     success=bool(info.get("is_success", False)),
                     low_mm=[round(float(gaps[m]) * 1000, 1) for m in near],
                     offset_mm=[round(offsets[m] * 1000, 1) for m in near],
                     tcp_rise_mm=[round((tcp_z[m] - tcp_z[near[0]]) * 1000, 1) for m in near],
                     pitch_deg=[round(pitch[m], 1) for m in near],
                     grasp_offset_mm=None if grasped is None else round((along[grasped] - task.grasp_offset) * 1000, 1)))
    print(rows[-1], flush=True)
if args.out:
    with open(args.out, "w") as f:
        json.dump({"policy": args.policy, "env": env_kwargs, "command": " ".join(["python", *sys.argv]),
                   **({"strike_press": hammering.STRIKE_PRESS} if args.policy == "expert" else {}), "rows": rows},
                  f, indent=1)
