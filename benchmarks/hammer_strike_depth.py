"""Why the shipped block-hammering policy counts too few: its down-strokes against the counted strikes.

    python benchmarks/hammer_strike_depth.py      # 16 episodes, seeds 1000-1015, prints one row each

A down-stroke is a dip of the hammer head's height above the block's top by >= 3 cm (prominence) that
ends within 3 cm of the block; each row is (seed, N, counted strikes, down-strokes, the head's lowest
point above the block's top in mm per down-stroke; negative = pressed into it, i.e. contact).
Results are in docs/results_cpu_28k.md ("What the failures are")."""
import json, sys
import numpy as np, torch, gymnasium as gym
from scipy.signal import find_peaks
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins
import gym_cyclemanip
from gym_cyclemanip.wrappers import CycleEvalRecorder
torch.set_num_threads(1)
register_third_party_plugins()
ck = "checkpoints/cpu/block_hammering"
cfg = PreTrainedConfig.from_pretrained(ck)
pol = get_policy_class(cfg.type).from_pretrained(ck); pol.eval()
pre, post = make_pre_post_processors(cfg, pretrained_path=ck, preprocessor_overrides={"device_processor": {"device": "cpu"}})
rows = []
for seed in range(1000, 1016):
    env = CycleEvalRecorder(gym.make(gym_cyclemanip.gym_id("block_hammering"), obs_type="state"), cycles=(1, 8))
    obs, info = env.reset(seed=seed); base = env.unwrapped; pol.reset()
    side = base.cyclic_task.side; zs, gaps = [], []
    task = base.cyclic_task
    with torch.inference_mode():
        for t in range(env.spec.max_episode_steps):
            b = preprocess_observation({k: v[None] for k, v in obs.items()}); b["task"] = [base.task_description]
            a = post(pol.select_action(pre(b)))[0].numpy()
            obs, _, term, trunc, info = env.step(a)
            d = base.wc.data
            head_low = d.geom_xpos[task.head_geom][2] - task.head_half[2]
            block_top = d.geom_xpos[task.block_geom][2] + task.block_half
            gaps.append(head_low - block_top); zs.append(base.wc.tcp(side)[2])
            if term or trunc: break
    gaps = np.array(gaps)
    # down-strokes: minima of the head-block gap that are at least 3 cm below the neighbouring maxima, while near the block
    mins, _ = find_peaks(-gaps, prominence=0.03)
    near = [m for m in mins if gaps[m] < 0.03]
    r = base.cycle_report()
    rows.append((seed, base.target_cycles, r.counted_cycles, len(near), [round(float(gaps[m]) * 1000, 1) for m in near]))
    print(rows[-1], flush=True)
