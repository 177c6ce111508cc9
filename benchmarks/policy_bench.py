"""Cost of the cyclemanip policy against LeRobot's diffusion policy with the same UNet; writes
docs/policy.md and docs/policy_bench.json.

    .venv/bin/python benchmarks/policy_bench.py            # about 10 minutes on 2 CPU cores
    .venv/bin/python benchmarks/policy_bench.py --quick    # fewer steps, a smoke check

One dataset (generated here), one run, every method measured the same way, each in its own child process
(so peak memory is its own):
  * training step: LeRobot's DataLoader (num_workers=0) -> the policy's preprocessor -> forward, backward,
    Adam step; mean seconds per step after warm-up, split into data and update time; peak RSS during the
    steps (VmHWM, reset after warm-up) above the RSS before them; parameters;
  * inference: `select_action` on a replayed stream of real observations (batch 1), mean latency per call
    (the amortised cost an env step pays) and, for cyclemanip, the latency of the calls that predict a new
    chunk at t ~ 10, 100 and 1000 frames into an episode.
Ratios are against `diffusion` (n_obs_steps=2, images, the paper's DP) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

DOCS = Path(__file__).resolve().parents[1] / "docs"
REPO = "local/policy_bench"
UNET = {"down_dims": (128, 256, 512), "horizon": 8, "n_action_steps": 6, "diffusion_step_embed_dim": 64,
        "noise_scheduler_type": "DDIM", "num_inference_steps": 10}
METHODS = {
    "diffusion": ("diffusion", dict(n_obs_steps=2, pretrained_backbone_weights=None, use_group_norm=True,
                                    drop_n_last_frames=1)),
    "cyclemanip": ("cyclemanip", {}),
    "cyclemanip_no_history": ("cyclemanip", dict(use_history=False)),
    "cyclemanip_images": ("cyclemanip", dict(high_overhead_key="observation.images.head")),
}


def _rss_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field):
            return int(line.split()[1])
    return 0


def measure(method: str, root: Path, steps: int, warmup: int, batch_size: int, t_points: list[int],
            threads: int, repeats: int = 3) -> dict:
    """Runs in a child process: train steps and select_action latency of one method."""
    import numpy as np
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    import lerobot_policy_cyclemanip  # noqa: F401  registers cyclemanip

    torch.set_num_threads(threads)
    policy_type, extra = METHODS[method]
    cfg = PreTrainedConfig.get_choice_class(policy_type)(device="cpu", push_to_hub=False, **UNET, **extra)
    meta_ds = LeRobotDataset(REPO, root=root)
    ds = LeRobotDataset(REPO, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta_ds.meta))
    torch.manual_seed(0)
    policy = make_policy(cfg, ds_meta=ds.meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    opt = torch.optim.Adam(policy.get_optim_params(), lr=1e-4)
    loader = iter(torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=0,
                                              generator=torch.Generator().manual_seed(0)))
    policy.train()
    data_s, update_s = [], []
    rss_before = 0
    for step in range(warmup + steps):
        if step == warmup:
            Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM: peak from here on
            rss_before = _rss_kb("VmRSS")
        t0 = time.perf_counter()
        raw = next(loader)
        t1 = time.perf_counter()
        loss, _ = policy.forward(pre(raw))
        opt.zero_grad()
        loss.backward()
        opt.step()
        t2 = time.perf_counter()
        if step >= warmup:
            data_s.append(t1 - t0)
            update_s.append(t2 - t1)
    peak = _rss_kb("VmHWM")
    result = {"method": method, "policy_type": policy_type, "params": sum(p.numel() for p in policy.parameters()),
              "train_step_s": float(np.mean(np.add(data_s, update_s))), "data_s": float(np.mean(data_s)),
              "update_s": float(np.mean(update_s)), "peak_rss_mb": peak / 1024,
              "train_extra_rss_mb": (peak - rss_before) / 1024, "batch_size": batch_size, "steps": steps}

    # Inference on a replayed stream of real observations (batch 1).
    policy.eval()
    policy.reset()
    keys = [k for k in ("observation.state", "observation.ee_pose", "observation.point_cloud",
                        "observation.images.head") if k in ds.meta.features]
    frames = [meta_ds[i] for i in range(min(len(meta_ds), 120))]
    obs_stream = [{**{k: f[k].unsqueeze(0) for k in keys}, "task": [f["task"]]} for f in frames]
    call_s, chunk_at = [], {}
    horizon = max(t_points) if policy_type == "cyclemanip" else 120  # only cyclemanip's t-dependence is measured
    with torch.inference_mode():
        for t in range(12):  # warm-up episode: loads the text encoder, fills caches
            post(policy.select_action(pre(dict(obs_stream[t]))))
        for _ in range(repeats):  # a few episodes, so one slow call (another process) does not decide
            policy.reset()
            for t in range(1, horizon + 1):
                obs = pre(dict(obs_stream[(t - 1) % len(obs_stream)]))
                fresh = not getattr(policy, "_actions", None) and not (
                    hasattr(policy, "_queues") and policy._queues and len(policy._queues["action"]) > 0)
                t0 = time.perf_counter()
                post(policy.select_action(obs))
                dt = time.perf_counter() - t0
                if t <= 120:
                    call_s.append(dt)
                if fresh:
                    chunk_at.setdefault(t, []).append(dt)
    result["select_action_mean_ms"] = 1000 * float(np.mean(call_s))
    if policy_type == "cyclemanip":
        latency = {}
        for t in t_points:  # median over the repeats of the chunk-predicting calls nearest t (three of them)
            near = sorted(chunk_at, key=lambda s: abs(s - t))[:3]
            latency[t] = 1000 * float(np.median([x for s in near for x in chunk_at[s]]))
        result["chunk_latency_ms"] = latency
    return result


def make_dataset(root: Path, episodes: int) -> None:
    cmd = [str(Path(sys.executable).parent / "cyclemanip"), "generate", "--task", "bottle_shaking", "--episodes",
           str(episodes), "--cycles", "1-8", "--root", str(root), "--repo-id", REPO, "--workers", "2",
           "--image-size", "96"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def write_report(results: dict, command: str) -> None:
    rows = results["methods"]
    base = rows["diffusion"]
    lines = ["# The cyclemanip policy: cost against LeRobot's diffusion policy", "",
             f"Command: `{command}` ({results['machine']['date']}, {results['machine']['cpus']} CPU cores, "
             f"no GPU, torch {results['machine']['torch']}, {results['machine']['torch_threads']} torch thread(s) "
             "per method). One run: one dataset "
             f"({results['dataset']['episodes']} bottle-shaking demonstrations, 96x96 images, 1024-point "
             "clouds), every method in its own process, the same UNet "
             f"(down_dims {list(UNET['down_dims'])}, horizon {UNET['horizon']}, DDIM "
             f"{UNET['num_inference_steps']} steps), batch {base['batch_size']}, {base['steps']} timed steps "
             "after warm-up. `diffusion` is LeRobot's (images, n_obs_steps=2, the paper's DP); the "
             "cyclemanip rows use point clouds unless named `_images`.", "",
             "| method | params | train step (s) | data / update (s) | x diffusion | peak RSS (MB) | x diffusion "
             "| of which training (MB) | select_action (ms/call) | x diffusion |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['params'] / 1e6:.1f} M | {r['train_step_s']:.3f} | {r['data_s']:.3f} / "
            f"{r['update_s']:.3f} | {r['train_step_s'] / base['train_step_s']:.2f} | "
            f"{r['peak_rss_mb']:.0f} | {r['peak_rss_mb'] / base['peak_rss_mb']:.2f} | {r['train_extra_rss_mb']:.0f} | "
            f"{r['select_action_mean_ms']:.1f} | {r['select_action_mean_ms'] / base['select_action_mean_ms']:.2f} |")
    cm = rows["cyclemanip"]["chunk_latency_ms"]
    ts = sorted(cm, key=int)
    spread = max(cm.values()) / min(cm.values()) - 1
    lines += ["", "Latency of the `select_action` calls that predict a new chunk, t frames into an episode "
              "(cyclemanip, point clouds; every frame's cloud is encoded once when it arrives and cached; median "
              "over 3 episodes of the 3 chunk calls nearest t):", "",
              "| t | " + " | ".join(str(t) for t in ts) + " |", "|---|" + "---|" * len(ts),
              "| ms | " + " | ".join(f"{cm[t]:.1f}" for t in ts) + " |", "",
              f"Largest over smallest: {1 + spread:.2f} (target: within 1.15).", "",
              "Peak RSS is the whole training process (the policy, LeRobot, the dataset and, for cyclemanip, "
              "the in-memory history columns); \"of which training\" is its rise during the timed steps "
              "(activations and optimizer state): the point-cloud encoder's per-point activations over K = 6 "
              "frames x 1024 points are what cyclemanip adds there.", "",
              "Targets (issue 4): <= 1.25x diffusion to train, <= 1.10x at inference (the paper measured 1.40x "
              "and 1.07x on a GPU). The data column is LeRobot's loader: it decodes every video key of a "
              "sample whether the policy uses it or not, so the point-cloud rows still pay for decoding the "
              "head camera; the cyclemanip rows add the history lookup of their preprocessor to the update "
              "column.", ""]
    (DOCS / "policy.md").write_text("\n".join(lines))
    (DOCS / "policy_bench.json").write_text(json.dumps(results, indent=2))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per method (default 1: stable numbers on a shared 2-core machine)")
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--root", help=argparse.SUPPRESS)
    args = p.parse_args()
    steps, warmup, episodes, t_points = (4, 1, 4, [10, 100, 200]) if args.quick else (20, 3, 16, [10, 100, 1000])
    if args.child:
        print(json.dumps(measure(args.child, Path(args.root), steps, warmup, 16, t_points, args.threads)))
        return
    import torch

    with tempfile.TemporaryDirectory(prefix="cm_policy_bench_") as tmp:
        root = Path(tmp) / "ds"
        make_dataset(root, episodes)
        methods = {}
        for name in METHODS:
            out = subprocess.run([sys.executable, __file__, "--child", name, "--root", str(root),
                                  "--threads", str(args.threads)]
                                 + (["--quick"] if args.quick else []), check=True, capture_output=True, text=True)
            methods[name] = json.loads(out.stdout.strip().splitlines()[-1])
            print(name, methods[name], flush=True)
    results = {"machine": {"date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(), "platform": platform.platform(),
                           "python": platform.python_version(), "torch": torch.__version__,
                           "torch_threads": args.threads},
               "dataset": {"task": "bottle_shaking", "episodes": episodes}, "unet": UNET, "methods": methods}
    command = "python benchmarks/policy_bench.py" + (" --quick" if args.quick else "")
    write_report(results, command + ("" if args.threads == 1 else f" --threads {args.threads}"))
    print(f"wrote {DOCS / 'policy.md'}")


if __name__ == "__main__":
    main()
