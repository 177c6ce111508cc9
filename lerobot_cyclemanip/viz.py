"""`cyclemanip viz`: a dataset episode or an evaluation episode in rerun.

    cyclemanip viz --dataset DIR --episode 3 [--save ep3.rrd]
    cyclemanip viz --policy CKPT --task bottle_shaking --seed 1003 [--save ev.rrd]

Logged against the frame index: the head camera, the point cloud, both end-effector traces, the cycle count
(for a dataset: the recorded `cycle.count`; for an evaluation: the evaluator's live count), and progress:
for a dataset the label t/T; for an evaluation the policy's predicted progress (its progress head, as the
expected bin centre) against the true progress t/T, where T is the episode's length once it has ended.
An evaluation episode is run afresh in the env with that seed (the commanded N is 1 + seed mod 8, as in
`cyclemanip eval`). Without `--save`, rerun's viewer is spawned; with it, a .rrd file is written (headless).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _start(name: str, save: str | None):
    import rerun as rr

    rr.init(name, spawn=save is None)
    if save is not None:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        rr.save(save)
    return rr


def _log_frame(rr, t: int, image, cloud, ee_pose, traces: dict) -> None:
    rr.set_time("frame", sequence=t)
    if image is not None:
        rr.log("camera/head", rr.Image(image))
    if cloud is not None:
        colors = (np.clip(cloud[:, 3:6], 0, 1) * 255).astype(np.uint8) if cloud.shape[1] >= 6 else None
        rr.log("world/point_cloud", rr.Points3D(cloud[:, :3], colors=colors, radii=0.002))
    for side, offset in (("left", 0), ("right", 8)):
        traces[side].append(np.asarray(ee_pose[offset:offset + 3], dtype=np.float32))
        rr.log(f"world/ee/{side}", rr.LineStrips3D([np.stack(traces[side])]))


def dataset_episode(root: Path, episode: int, save: str | None) -> int:
    """Log one recorded episode; returns its number of frames."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/viz", root=root, episodes=[episode])
    if ds.num_frames == 0:
        raise SystemExit(f"error: episode {episode} is not in {root} ({ds.meta.total_episodes} episodes)")
    rr = _start(f"cyclemanip dataset {root.name} episode {episode}", save)
    traces = {"left": [], "right": []}
    for t in range(ds.num_frames):
        item = ds[t]
        image = item.get("observation.images.head")
        image = None if image is None else (image.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        cloud = item["observation.point_cloud"].numpy() if "observation.point_cloud" in item else None
        _log_frame(rr, t, image, cloud, item["observation.ee_pose"].numpy(), traces)
        if "cycle.count" in item:
            rr.log("cycles/count", rr.Scalars(float(item["cycle.count"])))
        if "cycle.progress" in item:
            rr.log("progress/true", rr.Scalars(float(item["cycle.progress"])))
    rr.log("episode", rr.TextLog(f"{item['task']}"))
    return ds.num_frames


def evaluation_episode(policy_path: Path, task: str, seed: int, save: str | None, max_steps: int | None = None) -> int:
    """Run the policy on one env episode and log it; returns its number of control steps."""
    import gymnasium as gym
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import gym_cyclemanip
    from gym_cyclemanip.wrappers import CycleEvalRecorder

    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # any plugin policy, ours included, as the lerobot CLIs do
    cfg = PreTrainedConfig.from_pretrained(policy_path)
    policy = get_policy_class(cfg.type).from_pretrained(policy_path)
    policy.eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(policy_path),
                                         preprocessor_overrides={"device_processor": {"device": "cpu"}})
    image_size = getattr(cfg, "camera_size", None) or next(
        (f.shape[-1] for k, f in cfg.input_features.items() if k.startswith("observation.images")), 224)
    n_points = next((f.shape[0] for k, f in cfg.input_features.items() if k == "observation.point_cloud"), 1024)
    env = CycleEvalRecorder(gym.make(gym_cyclemanip.gym_id(task), obs_type="all", image_size=image_size,
                                     n_points=n_points), cycles=(1, 8))
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    rr = _start(f"cyclemanip eval {task} seed {seed}", save)
    rr.log("episode", rr.TextLog(f"{base.task_description} (N = {base.target_cycles})"))
    traces, predicted = {"left": [], "right": []}, []
    limit = max_steps or (env.spec.max_episode_steps if env.spec else 400)
    torch.manual_seed(seed)
    steps = 0
    with torch.inference_mode():
        for t in range(limit):
            _log_frame(rr, t, obs["pixels"]["head"], obs.get("point_cloud"), obs["ee_pose"], traces)
            batch = preprocess_observation({k: (v[None] if isinstance(v, np.ndarray) else
                                                {c: img[None] for c, img in v.items()}) for k, v in obs.items()})
            batch["task"] = [base.task_description]
            action = post(policy.select_action(pre(batch)))[0].numpy()
            progress = policy.current_progress() if hasattr(policy, "current_progress") else None
            if progress is not None:
                predicted.append(float(progress[0]))
                counts = getattr(policy.config, "progress_target", "episode") == "cycles"  # a count, not a fraction
                rr.log("cycles/predicted" if counts else "progress/predicted", rr.Scalars(predicted[-1]))
            obs, _, terminated, truncated, info = env.step(action)
            rr.log("cycles/count", rr.Scalars(float(info["cycles_done"])))
            steps = t + 1
            if terminated or truncated:
                break
    for t in range(steps):  # the true progress is known once the episode's length is
        rr.set_time("frame", sequence=t)
        rr.log("progress/true", rr.Scalars(t / steps))
    report = base.cycle_report()
    rr.log("episode", rr.TextLog(f"counted {report.counted_cycles} of {report.target_cycles}; "
                                 f"success {report.success}; {report.failure or ''}"))
    env.close()
    return steps
