"""`cyclemanip bench`: CycleManip against LeRobot's policies on the cyclic benchmark, by one command.

    cyclemanip bench --tasks bottle_shaking,block_hammering \\
        --methods cyclemanip,cyclemanip_no_progress,cyclemanip_no_history,diffusion,act --preset cpu --out DIR

For every task: generate (or reuse) the dataset; for every method: train it with the real `lerobot-train` on
the same data with the same step budget, then evaluate it with `cyclemanip eval` (the real `lerobot-eval` plus
cycle reports) on the same seeds, whose commanded counts cover N = 1..8 evenly. Writes into DIR:

    settings.json                    machine, preset and every setting
    datasets/<task>/                 the LeRobotDatasets
    train/<task>/<method>/           lerobot-train outputs (train.log, checkpoints)
    eval/<task>/<method>/            eval_info.json, cycle_reports.jsonl, cycle_metrics.json, videos/
    validation/<task>/<method>/      a chunk-smoothing policy's candidate executions on the validation seeds
    eval_as_trained/<task>/<method>/ the same evaluation under the execution it was trained with, where the
                                     validation chose another one
    results.md, results.json         Suc (%) and Cyc per task and method (+ episodes, seeds, steps)
    efficiency.md                    params, train step time, peak memory, select_action latency; x diffusion
    plots/*.png                      success by N, counted-vs-commanded confusion, loss curves, progress accuracy

Resumable: a finished dataset, training or evaluation is reused; a training cut off mid-way resumes from its
last checkpoint with `--resume=true`. Presets: `smoke` (minutes; checks the pipeline, asserts nothing about
success), `cpu` (state only, 14k steps of a 28k-step cosine: the issue-11 comparison on 2 cores, see
docs/results.md for what it costs), `paper` (GPU scale).
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

BIN = Path(sys.executable).parent
# Preset fields that change only how trained policies are evaluated: a bench folder can be rerun with new
# values (each evaluation records its execution setting and is redone if it differs).
EVAL_ONLY = ("eval_batch", "ensemble_candidates", "validation_episodes", "validation_seed", "extrapolate_episodes",
             "async_envs")
EXTRAPOLATE_DIR = "extrapolate"
METHODS = ("cyclemanip", "cyclemanip_no_progress", "cyclemanip_no_history", "cyclemanip_diffusion", "diffusion",
           "act", "act_cyclemanip")
# Relative training cost at the cpu preset (measured: stock diffusion's loader answers 4 delta queries per
# sample), to start the long trainings first when several run side by side.
COST_RANK = {"diffusion": 7, "act": 6, "cyclemanip_diffusion": 5, "act_cyclemanip": 4, "cyclemanip": 3,
             "cyclemanip_no_progress": 2, "cyclemanip_no_history": 1}
USES_LANGUAGE = {"cyclemanip": True, "cyclemanip_no_progress": True, "cyclemanip_no_history": True,
                 "cyclemanip_diffusion": True, "diffusion": False, "act": False, "act_cyclemanip": True}


@dataclass
class Preset:
    demos: int  # per task, commanded counts spread over 1..8
    steps: int  # training steps, the same for every method
    batch_size: int
    eval_episodes: int  # per task and method, seeds 1000.. (N = 1 + seed mod 8)
    image_size: int = 224
    n_points: int = 1024
    eval_batch: int = 2
    save_freq: int = 2000
    episode_length: int | None = None  # None: the task's limit
    cyclemanip: list[str] = field(default_factory=list)  # extra flags per family
    diffusion: list[str] = field(default_factory=list)
    act: list[str] = field(default_factory=list)
    # act_cyclemanip's own options on top of `act` (ACT's flags stay shared, so the pair sees one schedule)
    act_cyclemanip: list[str] = field(default_factory=list)
    state_only: bool = False  # datasets without video or point cloud; policies see the object state instead
    cloud_only: bool = False  # datasets of what a robot has: the point cloud, no video and no object state
    async_envs: bool | None = None  # evaluation envs in worker processes; None: when they render (not state only)
    noise: float = 0.0  # > 0: part of the demonstrations are noise-injected (cyclemanip generate --noise)
    noise_fraction: float = 1.0  # ...this share of them
    parallel: int = 1  # trainings (each followed by its evaluation) run at the same time
    threads: int | None = None  # torch threads per training / evaluation (None: torch's default)
    # methods run only on some tasks (the diffusion-head row costs a lot at this budget: one task shows it)
    method_tasks: dict[str, list[str]] = field(default_factory=dict)
    # How a policy that smooths overlapping chunks (temporal ensembling: cyclemanip's cpu_state, ACT) executes
    # them is an inference setting, and its best value is task-dependent (docs/results_cpu_28k.md: newest-weighted
    # strikes hammer deep, averaging shakes smoothly). Each such training tries these coefficients on
    # `validation_episodes` seeds from `validation_seed` (none of them an evaluation or dataset seed) and is
    # evaluated with the best. Empty: evaluate with the trained setting only.
    ensemble_candidates: list[float] = field(default_factory=list)
    validation_episodes: int = 16
    validation_seed: int = 3000
    extrapolate_episodes: int = 24  # per task and method with --extrapolate (seeds 1000.., N evenly)

    @property
    def obs_type(self) -> str:
        return "state" if self.state_only else "point_cloud" if self.cloud_only else "all"

    def runs(self, task: str, method: str) -> bool:
        return task in self.method_tasks.get(method, [task])


_DIFFUSION_COMMON = ["--policy.n_obs_steps=2", "--policy.horizon=8", "--policy.n_action_steps=6",
                     "--policy.drop_n_last_frames=1", "--policy.pretrained_backbone_weights=null",
                     "--policy.use_group_norm=true", "--policy.noise_scheduler_type=DDIM",
                     "--policy.num_inference_steps=10"]
_ACT_COMMON = ["--policy.chunk_size=8", "--policy.n_action_steps=6", "--policy.pretrained_backbone_weights=null"]
_ACT_ENSEMBLED = ["--policy.chunk_size=8", "--policy.n_action_steps=1", "--policy.temporal_ensemble_coeff=0.01",
                  "--policy.pretrained_backbone_weights=null"]



def _horizon_schedule(horizon: int, lr: float, warmup: int = 500) -> list[str]:
    """Trainer flags for a warm-up and cosine schedule that reaches zero at step `horizon`, which may lie beyond
    the run's last step (`--scheduler.type=cosine_horizon`, lerobot_policy_cyclemanip/lr_schedule.py).

    The cpu preset gives every method this schedule with the horizon at twice its steps, so each run stops at
    half its peak rate: for cyclemanip that is the step-14,000 checkpoint of a 28,000-step cosine, which did
    89.6% / 87.5% where a 14,000-step cosine annealed to zero did 72.9% / 81.2% (docs/results_cpu_14k.md).
    LeRobot's ACT preset has a constant rate and no scheduler (its checkpoints swung between 10% and 31% while
    the loss fell, docs/results_cpu_28k.md), stock diffusion's reaches zero at the last step; both keep their own
    optimizer settings (`_ACT_OPTIMIZER`, `_DIFFUSION_OPTIMIZER`), only the schedule is shared."""
    return ["--use_policy_training_preset=false", f"--optimizer.lr={lr}", "--scheduler.type=cosine_horizon",
            f"--scheduler.num_warmup_steps={warmup}", f"--scheduler.horizon_steps={horizon}"]


# LeRobot 0.6.1's own optimizer presets (ACTConfig / DiffusionConfig.get_optimizer_preset), spelled out because
# `--use_policy_training_preset=false` drops them along with the scheduler; ACT's lr is cyclemanip's 3e-4.
_ACT_OPTIMIZER = ["--optimizer.type=adamw", "--optimizer.weight_decay=1e-4", "--optimizer.grad_clip_norm=10"]
_DIFFUSION_OPTIMIZER = ["--optimizer.type=adam", "--optimizer.betas=[0.95,0.999]", "--optimizer.eps=1e-8",
                        "--optimizer.weight_decay=1e-6", "--optimizer.grad_clip_norm=10"]


# act_cyclemanip with a cosine rate alone reached 39.6% on bottle shaking, 22 of its 48 failures never handling
# the bottle (docs/results_cpu_28k.md): a weight average, which the cyclemanip policy's cpu_state preset acts
# with, smooths the checkpoint-to-checkpoint swings of its grasp. Relative actions, the other cpu_state option, did 0% against
# 10.4% on bottle shaking at 7,000 steps (docs/results_act_relative_7k.json), so they stay off. Stock ACT has no
# weight average in LeRobot 0.6.1. Measured with it, while both ACTs still had their CVAE (2026-12-21,
# docs/results_cpu_28k.md): 60.4% on block hammering, 31.2% on bottle shaking (39.6% without it: inside the spread).
_ACT_CYCLEMANIP_OPTIONS = ["--policy.ema_decay=0.999"]

# Both ACTs train without ACT's CVAE (its style latent is then zero, as at inference): the expert's demonstrations
# of one task and count differ only by the injected noise, so the latent has little to explain, and at 7,000 steps
# of the 28,000-step schedule act_cyclemanip without it handled the bottle in 23 of 48 episodes against 15 with it
# (29.2% against 16.7% success, docs/results_act_cyclemanip_levers_7k.json). At 28,000 steps on bottle shaking
# and block hammering (2026-12-21, docs/results_cpu_28k.md): act_cyclemanip 75.0% and 66.7% (31.2% and 60.4% with the
# CVAE), stock act 0% either way. Shared, so the pair stays fair.
_ACT_NO_VAE = ["--policy.use_vae=false"]


CPU_STEPS = 14_000

PRESETS = {
    # The cpu preset's pipeline in minutes (state-only noisy data, parallel trainings), at toy sizes; it
    # checks the pipeline and asserts nothing about success.
    "smoke": Preset(demos=8, steps=4, batch_size=4, eval_episodes=2, save_freq=4, episode_length=30,
                    state_only=True, noise=0.02, noise_fraction=0.5, parallel=2, threads=1,
                    method_tasks={"cyclemanip_diffusion": ["bottle_shaking"]},
                    ensemble_candidates=[0.01, -1.0], validation_episodes=2, extrapolate_episodes=2,
                    cyclemanip=["--policy.preset=cpu_state", "--policy.fusion_dim=32", "--policy.regression_hidden=32",
                                "--policy.history_d_model=16", "--policy.history_ff=32", "--policy.down_dims=[32,64]",
                                "--policy.scheduler_warmup_steps=1", "--policy.scheduler_horizon_steps=8"],
                    diffusion=[*_DIFFUSION_COMMON, "--policy.down_dims=[32,64]", *_DIFFUSION_OPTIMIZER,
                               *_horizon_schedule(8, lr=1e-4, warmup=1)],
                    act=[*_ACT_ENSEMBLED, *_ACT_NO_VAE, "--policy.dim_model=32", "--policy.n_heads=2",
                         "--policy.dim_feedforward=64", "--policy.n_encoder_layers=1", *_ACT_OPTIMIZER,
                         *_horizon_schedule(8, lr=3e-4, warmup=1)],
                    act_cyclemanip=_ACT_CYCLEMANIP_OPTIONS),
    # The cloud preset's pipeline at toy sizes (cloud-only data from 64 px depth, cpu_cloud): a check, no results.
    "smoke_cloud": Preset(demos=4, steps=4, batch_size=4, eval_episodes=2, save_freq=4, episode_length=30,
                          image_size=64, n_points=64, cloud_only=True, noise=0.02, noise_fraction=0.5, parallel=2,
                          threads=1, async_envs=False, extrapolate_episodes=2,
                          cyclemanip=["--policy.preset=cpu_cloud", "--policy.num_points=32", "--policy.fusion_dim=32",
                                      "--policy.regression_hidden=32", "--policy.history_d_model=16",
                                      "--policy.history_ff=32", "--policy.scheduler_warmup_steps=1",
                                      "--policy.scheduler_horizon_steps=8"]),
    # Issue 11 (notes/learning-in-sim.md): state-only data (object state, no rendering), half of it
    # noise-injected, the `cpu_state` cyclemanip (regression head, relative actions, temporal ensembling, EMA);
    # every method the same data, steps and batch; two trainings at a time on one thread each. Sizes: the
    # diffusion UNets (stock and cyclemanip's diffusion head) have widths 32/64/128, 1.1 M parameters against
    # cyclemanip's 0.77 M (at 64/128/256, 4.2 M, a step cost 0.19 s of update alone); ACT has 128-wide layers
    # and LeRobot's temporal ensembling, the same smoothing cyclemanip executes with.
    # Steps: samples were the largest lever in every run (cyclemanip at 7,000 steps 46-52%, docs/results_cpu_7k.md;
    # 14,000 steps annealed to zero 73-81%, docs/results_cpu_14k.md; 28,000 steps 92-94%, docs/results_cpu_28k.md), but
    # 28,000 steps for the five methods on two tasks cost about 4.5 h, not the 2.5 h the issue sized this preset
    # to. The learning rate was the other half of it: step 14,000 of the 28,000-step run, its rate still half
    # the peak, did 89.6% / 87.5%. So every method trains CPU_STEPS steps of a cosine whose horizon is twice that
    # (_horizon_schedule). Per step at batch 64 on one core (two trainings at a time): cyclemanip 0.07-0.13 s,
    # the short window 0.03-0.07 s, stock ACT 0.10-0.20 s and diffusion 0.15-0.36 s with the column cache
    # (0.31-0.49 s and 0.67-1.15 s without; benchmarks/loader_bench.py); the machine's speed varies from day to
    # day, and halves whenever a job in another session shares it (the kernel gives each session's autogroup an
    # equal CPU share; docs/results_cpu_28k.md).
    "cpu": Preset(demos=480, steps=CPU_STEPS, batch_size=64, eval_episodes=48, eval_batch=8, save_freq=3500,
                  state_only=True, noise=0.02, noise_fraction=0.5, parallel=2, threads=1,
                  method_tasks={"cyclemanip_diffusion": ["bottle_shaking"]},
                  ensemble_candidates=[0.01, -1.0], validation_episodes=16,
                  cyclemanip=["--policy.preset=cpu_state", f"--policy.scheduler_horizon_steps={2 * CPU_STEPS}",
                              "--policy.down_dims=[32,64,128]"],  # UNet: the diffusion head only
                  diffusion=[*_DIFFUSION_COMMON, "--policy.down_dims=[32,64,128]",
                             "--policy.diffusion_step_embed_dim=32", *_DIFFUSION_OPTIMIZER,
                             *_horizon_schedule(2 * CPU_STEPS, lr=1e-4)],
                  act=[*_ACT_ENSEMBLED, *_ACT_NO_VAE, "--policy.dim_model=128", "--policy.n_heads=4",
                       "--policy.dim_feedforward=512", "--policy.n_encoder_layers=2", "--policy.n_decoder_layers=1",
                       *_ACT_OPTIMIZER, *_horizon_schedule(2 * CPU_STEPS, lr=3e-4)],
                  act_cyclemanip=_ACT_CYCLEMANIP_OPTIONS),
    # Issue 27: what a robot has. The cpu preset's data plan, steps, schedule and methods with the head camera's
    # point cloud instead of the simulator's object state: datasets without video and without
    # observation.environment_state (128 points from 128 px depth: above the table, the arms' own points removed,
    # farthest-point sampled; gym_cyclemanip/point_cloud.py), and cyclemanip's `cpu_cloud` policy preset.
    "cpu_cloud": Preset(demos=480, steps=CPU_STEPS, batch_size=64, eval_episodes=48, eval_batch=8, save_freq=3500,
                        image_size=128, n_points=128, cloud_only=True, noise=0.02, noise_fraction=0.5, parallel=2,
                        threads=1, ensemble_candidates=[0.01, -1.0], validation_episodes=16,
                        cyclemanip=["--policy.preset=cpu_cloud", f"--policy.scheduler_horizon_steps={2 * CPU_STEPS}",
                                    "--policy.down_dims=[32,64,128]"],
                        diffusion=[*_DIFFUSION_COMMON, "--policy.down_dims=[32,64,128]",
                                   "--policy.diffusion_step_embed_dim=32", *_DIFFUSION_OPTIMIZER,
                                   *_horizon_schedule(2 * CPU_STEPS, lr=1e-4)],
                        act=[*_ACT_ENSEMBLED, *_ACT_NO_VAE, "--policy.dim_model=128", "--policy.n_heads=4",
                             "--policy.dim_feedforward=512", "--policy.n_encoder_layers=2",
                             "--policy.n_decoder_layers=1", *_ACT_OPTIMIZER, *_horizon_schedule(2 * CPU_STEPS, lr=3e-4)],
                        act_cyclemanip=_ACT_CYCLEMANIP_OPTIONS),
    # The issue-5 preset (64 px images and 512-point clouds, 800 steps at batch 16): kept so that its run can be
    # reproduced; nothing learned the task at that budget (docs/results_vision_cpu.md).
    "cpu_vision": Preset(demos=64, steps=800, batch_size=16, eval_episodes=24, image_size=64, n_points=512,
                         eval_batch=8, save_freq=400,
                         cyclemanip=["--policy.preset=cpu", "--policy.scheduler_warmup_steps=100"],
                         diffusion=[*_DIFFUSION_COMMON, "--policy.down_dims=[64,128,256]",
                                    "--policy.scheduler_warmup_steps=100", "--policy.diffusion_step_embed_dim=32",
                                    "--policy.spatial_softmax_num_keypoints=16"],
                         act=[*_ACT_COMMON, "--policy.dim_model=128", "--policy.n_heads=4",
                              "--policy.dim_feedforward=512", "--policy.n_encoder_layers=2",
                              "--policy.n_vae_encoder_layers=2", "--policy.optimizer_lr=1e-4",
                              "--policy.optimizer_lr_backbone=1e-4"]),
    "paper": Preset(demos=200, steps=100_000, batch_size=128, eval_episodes=100, save_freq=20_000,
                    diffusion=[*_DIFFUSION_COMMON], act=[*_ACT_COMMON]),
}


def method_flags(method: str, preset: Preset) -> list[str]:
    if method == "diffusion":
        return ["--policy.type=diffusion", *preset.diffusion]
    if method == "act":
        return ["--policy.type=act", *preset.act]
    if method == "act_cyclemanip":  # ACT's flags, plus the dense history and the progress head (their defaults)
        return ["--policy.type=act_cyclemanip", *preset.act, *preset.act_cyclemanip]
    flags = ["--policy.type=cyclemanip", *preset.cyclemanip]
    if method == "cyclemanip_no_progress":
        flags.append("--policy.use_progress_head=false")
    elif method == "cyclemanip_no_history":
        flags.append("--policy.use_history=false")
    elif method == "cyclemanip_diffusion":
        flags.append("--policy.head=diffusion")
    elif method != "cyclemanip":
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    return flags


# ---- the steps ---------------------------------------------------------------------------------------------
def _run(cmd: list[str], log: Path, threads: int | None = None) -> None:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if threads:  # torch and BLAS read these at start-up: two trainings side by side, one core each
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as f:
        f.write(f"\n$ {' '.join(cmd)}\n")
        f.flush()
        code = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if code != 0:
        tail = "\n".join(log.read_text().splitlines()[-25:])
        raise RuntimeError(f"{cmd[0]} failed (exit {code}); log: {log}\n{tail}")


def dataset_for(task: str, out: Path, preset: Preset) -> Path:
    root = out / "datasets" / task
    if (root / "meta" / "info.json").exists():
        return root
    print(f"[bench] generating {preset.demos} demonstrations of {task}", flush=True)
    cmd = [str(BIN / "cyclemanip"), "generate", "--task", task, "--episodes", str(preset.demos), "--cycles", "1-8",
           "--root", str(root), "--repo-id", f"local/bench_{task}", "--image-size", str(preset.image_size),
           "--n-points", str(preset.n_points), "--overwrite"]
    if preset.state_only:
        cmd.append("--state-only")
    if preset.cloud_only:
        cmd.append("--cloud-only")
    if preset.noise > 0:
        cmd += ["--noise", str(preset.noise), "--noise-fraction", str(preset.noise_fraction)]
    _run(cmd, out / "datasets" / f"{task}.log")
    return root


# lerobot-train in this process, then its own peak RSS (so each method's memory is its own). Every method's
# delta queries go through the column cache (column_cache.py: LeRobot's samples, without the per-query copy
# of the dataset's Features that made the loader most of stock diffusion's and ACT's step).
_TRAIN_WRAPPER = (
    "import resource, sys, json\n"
    "from lerobot_cyclemanip.column_cache import install\n"
    "install()\n"
    "from lerobot.scripts.lerobot_train import main\n"
    "out = sys.argv.pop(1)\n"
    "sys.argv[0] = 'lerobot-train'\n"
    "try:\n    main()\nfinally:\n"
    "    open(out, 'w').write(json.dumps({'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))\n")


def train(task: str, method: str, root: Path, out: Path, preset: Preset, device: str = "cpu") -> Path:
    run_dir = out / "train" / task / method
    final = run_dir / "checkpoints" / f"{preset.steps:06d}" / "pretrained_model"
    if final.exists():
        return final
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log = out / "train" / task / f"{method}.log"
    last = run_dir / "checkpoints" / "last" / "pretrained_model"
    memory = ["-c", _TRAIN_WRAPPER, str(out / "train" / task / f"{method}.memory.json")]
    if last.exists():  # cut off earlier: continue from the last checkpoint
        print(f"[bench] resuming {method} on {task}", flush=True)
        args = [f"--config_path={last / 'train_config.json'}", "--resume=true", f"--steps={preset.steps}"]
    else:
        shutil.rmtree(run_dir, ignore_errors=True)  # a run without any checkpoint has nothing to keep
        print(f"[bench] training {method} on {task} for {preset.steps} steps", flush=True)
        args = [*method_flags(method, preset), f"--dataset.repo_id=local/bench_{task}", f"--dataset.root={root}",
                f"--output_dir={run_dir}", f"--steps={preset.steps}", f"--batch_size={preset.batch_size}",
                f"--save_freq={min(preset.save_freq, preset.steps)}", f"--log_freq={max(1, preset.steps // 50)}",
                "--num_workers=0", "--policy.push_to_hub=false", f"--policy.device={device}", "--seed=1000"]
    _run([sys.executable, *memory, *args], log, preset.threads)
    return final


def trained_ensemble_coeff(ckpt: Path) -> float | None:
    """The temporal-ensembling coefficient a checkpoint executes with (None: it runs chunks open loop)."""
    return json.loads((ckpt / "config.json").read_text()).get("temporal_ensemble_coeff")


def _eval_run(task: str, ckpt: Path, ev: Path, log: Path, preset: Preset, episodes: int, seed: int,
              coeff: float | None, device: str, label: str, cycles: str = "1-8") -> dict:
    """One `cyclemanip eval` into `ev` (reused if finished with the same execution setting); its metrics."""
    from gym_cyclemanip import gym_id

    execution = {"temporal_ensemble_coeff": coeff, "episodes": episodes, "seed": seed}
    if cycles != "1-8":
        execution["cycles"] = cycles
    record = ev / "execution.json"
    if (ev / "cycle_metrics.json").exists():
        # An evaluation without a record was run with the checkpoint's own setting (older benches).
        done = json.loads(record.read_text()) if record.exists() else {
            "temporal_ensemble_coeff": trained_ensemble_coeff(ckpt), "episodes": episodes, "seed": seed}
        if done == execution:
            return json.loads((ev / "cycle_metrics.json").read_text())
    shutil.rmtree(ev, ignore_errors=True)
    ev.parent.mkdir(parents=True, exist_ok=True)
    print(f"[bench] {label} ({episodes} episodes from seed {seed}" + (f", N = {cycles}" if cycles != "1-8" else "")
          + (f", ensemble coefficient {coeff:g}" if coeff is not None else "") + ")", flush=True)
    # State-only envs step in ~1 ms: worker processes would cost more than they save (as for 2 tiny episodes).
    async_envs = not preset.state_only if preset.async_envs is None else preset.async_envs
    flags = [f"--policy.path={ckpt}", f"--env.task={gym_id(task).split('/', 1)[1]}",
             f"--env.obs_type={preset.obs_type}", f"--env.image_size={preset.image_size}",
             f"--env.n_points={preset.n_points}", f"--env.cycles={cycles}", f"--eval.n_episodes={episodes}",
             f"--eval.batch_size={min(preset.eval_batch, episodes)}",
             f"--eval.use_async_envs={str(async_envs).lower()}",
             f"--policy.device={device}", f"--seed={seed}", f"--output_dir={ev}"]
    if coeff is not None:
        flags.append(f"--policy.temporal_ensemble_coeff={coeff}")
    if preset.episode_length:
        flags.append(f"--env.episode_length={preset.episode_length}")
    _run([str(BIN / "cyclemanip"), "eval", *flags], log, preset.threads)
    record.write_text(json.dumps(execution))
    return json.loads((ev / "cycle_metrics.json").read_text())


def choose_ensemble_coeff(task: str, method: str, ckpt: Path, out: Path, preset: Preset,
                          device: str = "cpu") -> float | None:
    """The preset's candidate coefficient with the best success on the validation seeds (ties: lower Cyc, then
    the trained setting); None for a policy without temporal ensembling or a preset without candidates.
    Writes validation/<task>/<method>/choice.json."""
    trained = trained_ensemble_coeff(ckpt)
    if trained is None or not preset.ensemble_candidates:
        return trained
    folder = out / "validation" / task / method
    seeds = list(range(preset.validation_seed, preset.validation_seed + preset.validation_episodes))
    if set(seeds) & set(range(1000, 1000 + preset.eval_episodes)):
        raise ValueError("validation seeds overlap the evaluation seeds 1000..; move validation_seed")
    candidates = [trained, *(c for c in preset.ensemble_candidates if c != trained)]
    scores = {}
    for c in candidates:
        m = _eval_run(task, ckpt, folder / f"coeff_{c:g}", out / "validation" / task / f"{method}.log", preset,
                      preset.validation_episodes, preset.validation_seed, c, device,
                      f"validating {method} on {task}")["overall"]
        scores[c] = {"success_rate": m["success_rate"], "cycle_deviation": m["cycle_deviation"]}
    # max() keeps the first of equal keys, and the trained setting comes first
    chosen = max(candidates, key=lambda c: (scores[c]["success_rate"], -scores[c]["cycle_deviation"]))
    (folder / "choice.json").write_text(json.dumps({
        "trained": trained, "chosen": chosen, "seeds": [seeds[0], seeds[-1]],
        "candidates": [{"temporal_ensemble_coeff": c, **scores[c]} for c in candidates]}, indent=2))
    return chosen


def evaluate(task: str, method: str, ckpt: Path, out: Path, preset: Preset, device: str = "cpu",
             coeff: float | None = None) -> Path:
    """The final evaluation on seeds 1000.. (with ensemble coefficient `coeff`, None: as trained)."""
    ev = out / "eval" / task / method
    coeff = trained_ensemble_coeff(ckpt) if coeff is None else coeff
    _eval_run(task, ckpt, ev, out / "eval" / task / f"{method}.log", preset, preset.eval_episodes, 1000, coeff,
              device, f"evaluating {method} on {task}")
    return ev


def evaluate_as_trained(task: str, method: str, ckpt: Path, out: Path, preset: Preset, chosen: float | None,
                        device: str = "cpu") -> Path | None:
    """The final evaluation again, under the execution the policy was trained with, where the validation chose
    another: a chosen execution can trade one failure for another (the short window's newest-weighted chunks
    turn "never stops" into "never grasps"), and the outcome table shows both. None: nothing to add."""
    trained = trained_ensemble_coeff(ckpt)
    ev = out / "eval_as_trained" / task / method
    if trained is None or chosen == trained:
        shutil.rmtree(ev, ignore_errors=True)  # left by an earlier choice: it no longer describes the row
        return None
    _eval_run(task, ckpt, ev, out / "eval_as_trained" / task / f"{method}.log", preset, preset.eval_episodes, 1000,
              trained, device, f"evaluating {method} on {task} as trained")
    return ev


# ---- reading the results ----------------------------------------------------------------------------------
def _number(text: str) -> float:
    scale = {"K": 1e3, "M": 1e6, "B": 1e9}.get(text[-1], 1)
    return float(text[:-1] if text[-1] in "KMB" else text) * scale


def training_curve(log: Path) -> list[dict]:
    """The logged lines of a lerobot-train log: step, loss, update/data seconds and policy extras."""
    rows = []
    for line in log.read_text().splitlines() if log.exists() else []:
        if " step:" not in line or " loss:" not in line:
            continue
        fields = dict(re.findall(r"(\w+):([-\d.eE+]+[KMB]?)\b", line))
        try:
            rows.append({k: _number(v) for k, v in fields.items() if k in (
                "step", "loss", "updt_s", "data_s", "diffusion_loss", "regression_loss", "progress_loss",
                "progress_accuracy")})
        except ValueError:
            continue
    return rows


def _params(log: Path) -> int | None:
    m = re.findall(r"num_learnable_params=(\d+)", log.read_text()) if log.exists() else []
    return int(m[0]) if m else None


def select_action_latency_ms(ckpt: Path, root: Path, calls: int = 60) -> float:
    """Mean select_action time on a stream of real dataset observations (batch 1), in a child process."""
    code = (
        "import json, sys, time, torch\n"
        "import lerobot_policy_cyclemanip\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "from lerobot.datasets.lerobot_dataset import LeRobotDataset\n"
        "from lerobot.policies.factory import make_policy, make_pre_post_processors\n"
        "ckpt, root, calls = sys.argv[1], sys.argv[2], int(sys.argv[3])\n"
        "torch.set_num_threads(1)\n"
        "cfg = PreTrainedConfig.from_pretrained(ckpt); cfg.pretrained_path = ckpt; cfg.device = 'cpu'\n"
        "ds = LeRobotDataset('local/x', root=root)\n"
        "policy = make_policy(cfg, ds_meta=ds.meta); policy.eval()\n"
        "pre, post = make_pre_post_processors(cfg, pretrained_path=ckpt)\n"
        "keys = [k for k in ds.meta.features if k.startswith('observation.')]\n"
        "obs = [{**{k: ds[i][k].unsqueeze(0) for k in keys}, 'task': [ds[i]['task']]} for i in range(calls)]\n"
        "with torch.inference_mode():\n"
        "    for o in obs[:12]: post(policy.select_action(pre(dict(o))))\n"
        "    policy.reset(); t0 = time.perf_counter()\n"
        "    for o in obs: post(policy.select_action(pre(dict(o))))\n"
        "print(json.dumps(1000 * (time.perf_counter() - t0) / len(obs)))\n")
    out = subprocess.run([sys.executable, "-c", code, str(ckpt), str(root), str(calls)], capture_output=True,
                         text=True, env=dict(os.environ, HF_HUB_OFFLINE="1"))
    if out.returncode != 0:
        raise RuntimeError(f"latency measurement failed for {ckpt}:\n{out.stderr[-3000:]}")
    return float(out.stdout.strip().splitlines()[-1])


# ---- the report ---------------------------------------------------------------------------------------------
OUTCOMES = ("success", "never handled the object", "too few cycles", "too many cycles",
            "right count, end condition not met")


def outcome(report: dict) -> str:
    """Why an evaluation episode failed, in the terms the paper asks about: not grasping, or counting wrong."""
    if report["success"]:
        return "success"
    if not report.get("details", {}).get("lifted", True):
        return "never handled the object"
    if report["counted_cycles"] < report["target_cycles"]:
        return "too few cycles"
    if report["counted_cycles"] > report["target_cycles"]:
        return "too many cycles"
    return "right count, end condition not met"


def outcome_counts(ev: Path) -> dict[str, int]:
    """How many of an evaluation folder's episodes ended in each outcome (OUTCOMES order)."""
    from lerobot_cyclemanip.evaluate import load_reports

    reports = load_reports(ev / "cycle_reports.jsonl")
    return {k: sum(outcome(r) == k for r in reports) for k in OUTCOMES}


def _head(method: str, preset: Preset) -> str:
    """The action head a method trains: diffusion (UNet + DDIM), regression (MLP chunk) or act (CVAE)."""
    if method in ("act", "act_cyclemanip"):
        return "act"
    if method == "diffusion" or method == "cyclemanip_diffusion":
        return "diffusion"
    regression = {"--policy.preset=cpu_state", "--policy.preset=cpu_cloud"}
    return "regression" if regression & set(preset.cyclemanip) else "diffusion"


def _obs_description(method: str, preset: Preset) -> str:
    if preset.cloud_only:
        return "point cloud + joints" + (" + ee-pose history" if method in (
            "cyclemanip", "cyclemanip_no_progress", "cyclemanip_diffusion", "act_cyclemanip") else "")
    if not preset.state_only:
        return "point cloud + state" if method.startswith("cyclemanip") else "image + state"
    return "object state + joints" + (" + ee-pose history" if method in (
        "cyclemanip", "cyclemanip_no_progress", "cyclemanip_diffusion", "act_cyclemanip") else "")


def _as_trained(out: Path, task: str, method: str, row: dict) -> dict | None:
    """A row's results under its trained execution: the separate evaluation where the validation chose another
    coefficient, else the row's own numbers (one evaluation). None for a policy that runs chunks open loop."""
    ev = out / "eval_as_trained" / task / method
    keys = ("success_rate", "cycle_deviation", "exact_count_rate")
    if (ev / "cycle_metrics.json").exists():
        m = json.loads((ev / "cycle_metrics.json").read_text())["overall"]
        return {"temporal_ensemble_coeff": json.loads((ev / "execution.json").read_text())["temporal_ensemble_coeff"],
                **{k: m[k] for k in keys}, "outcomes": outcome_counts(ev), "separate_evaluation": True}
    if row["temporal_ensemble_coeff"] is None:
        return None
    return {"temporal_ensemble_coeff": row["temporal_ensemble_coeff"], **{k: row[k] for k in keys},
            "outcomes": row["outcomes"], "separate_evaluation": False}


def _executions(row: dict) -> list[tuple[str, dict]]:
    """The outcome table's rows for one result: (execution label, numbers), the chosen execution first."""
    coeff = row["temporal_ensemble_coeff"]
    if coeff is None:
        return [("open-loop chunks", row)]
    t = row.get("as_trained")
    if not t or not t["separate_evaluation"]:
        return [(f"coeff {coeff:g} (as trained" + (", validation kept it)" if row.get("validation") else ")"), row)]
    return [(f"coeff {coeff:g} (validation's choice)", row), (f"coeff {t['temporal_ensemble_coeff']:g} (as trained)", t)]


def write_results(out: Path, tasks: list[str], methods: list[str], preset_name: str, preset: Preset,
                  efficiency: dict) -> list[dict]:
    rows = []
    for task in tasks:
        for method in methods:
            if not preset.runs(task, method):
                continue
            ev = out / "eval" / task / method
            m = json.loads((ev / "cycle_metrics.json").read_text())
            execution = ev / "execution.json"
            choice = out / "validation" / task / method / "choice.json"
            rows.append({"task": task, "method": method, "success_rate": m["overall"]["success_rate"],
                         "cycle_deviation": m["overall"]["cycle_deviation"],
                         "exact_count_rate": m["overall"]["exact_count_rate"], "episodes": m["overall"]["episodes"],
                         "seeds": [min(m["seeds"]), max(m["seeds"])], "training_steps": preset.steps,
                         "demonstrations": preset.demos, "uses_instruction": USES_LANGUAGE[method],
                         "per_n": m["per_n"], "failures": m["failures"], "outcomes": outcome_counts(ev),
                         "preset": preset_name, "obs": _obs_description(method, preset),
                         "head": _head(method, preset),
                         "temporal_ensemble_coeff": json.loads(execution.read_text())["temporal_ensemble_coeff"]
                         if execution.exists() else None,
                         "validation": json.loads(choice.read_text()) if choice.exists() else None})
            rows[-1]["as_trained"] = _as_trained(out, task, method, rows[-1])
    (out / "results.json").write_text(json.dumps(rows, indent=2))
    data = (f"{preset.demos} demonstrations per task (N = 1..8 evenly"
            + (f"; {preset.noise_fraction:.0%} of them noise-injected, sigma {preset.noise} rad" if preset.noise else "")
            + ("; state only: no rendering, the policies see the simulator's object state" if preset.state_only
               else "; cloud only: the policies see the head camera's point cloud, no object state"
               if preset.cloud_only else "") + ")")
    lines = [f"# cyclemanip bench, preset `{preset_name}`", "",
             f"{data}, {preset.steps} training steps at batch "
             f"{preset.batch_size} for every method, {preset.eval_episodes} evaluation episodes per task and method "
             "(seeds 1000.., N = 1 + seed mod 8). Suc = episodes with exactly N cycles and the end condition met; "
             "Cyc = mean |counted - N|. Settings: settings.json.", "",
             "| task | method | head | ensemble coeff | Suc (%) | Cyc | exact count (%) | episodes | "
             "uses the instruction |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        coeff = "-" if r["temporal_ensemble_coeff"] is None else f"{r['temporal_ensemble_coeff']:g}"
        lines.append(f"| {r['task']} | {r['method']} | {r['head']} | {coeff} | {r['success_rate']:.1f} | "
                     f"{r['cycle_deviation']:.2f} | {r['exact_count_rate']:.1f} | {r['episodes']} | "
                     f"{'yes' if r['uses_instruction'] else 'no: a stock LeRobot policy without a text input'} |")
    validated = [r for r in rows if r["validation"]]
    if validated:
        v = validated[0]["validation"]
        lines += ["", f"Ensemble coefficient (m in w_i = exp(-m i), i = 0 the oldest chunk; m < 0 weights the newest) "
                  f"chosen per training on validation seeds {v['seeds'][0]}-{v['seeds'][1]} (Suc % / Cyc per "
                  "candidate; '-' = the policy executes chunks open loop, nothing to choose):", "",
                  "| task | method | " + " | ".join(f"{c['temporal_ensemble_coeff']:g}" for c in v["candidates"])
                  + " | chosen |", "|---|---|" + "---|" * (len(v["candidates"]) + 1)]
        for r in validated:
            by = {c["temporal_ensemble_coeff"]: c for c in r["validation"]["candidates"]}
            cells = [f"{by[c['temporal_ensemble_coeff']]['success_rate']:.0f} / "
                     f"{by[c['temporal_ensemble_coeff']]['cycle_deviation']:.2f}"
                     if c["temporal_ensemble_coeff"] in by else "-" for c in v["candidates"]]
            lines.append(f"| {r['task']} | {r['method']} | " + " | ".join(cells)
                         + f" | {r['validation']['chosen']:g} |")
    lines += ["", "Outcome of every evaluation episode (the object counts as handled once held and lifted 3 cm). "
              "A policy whose validation chose another ensemble coefficient than it was trained with has a second "
              "row: the same episodes under its trained execution.", "",
              "| task | method | execution | Suc (%) | Cyc | " + " | ".join(OUTCOMES) + " |",
              "|---|---|---|---|---|" + "---|" * len(OUTCOMES)]
    for r in rows:
        lines += [f"| {r['task']} | {r['method']} | {label} | {e['success_rate']:.1f} | {e['cycle_deviation']:.2f} | "
                  + " | ".join(str(e["outcomes"][k]) for k in OUTCOMES) + " |" for label, e in _executions(r)]
    (out / "results.md").write_text("\n".join(lines) + "\n")

    base = efficiency.get("diffusion")
    eff = ["# Efficiency, measured in the same run", "",
           "Train step = LeRobot's logged update + data time per step (mean over the logged steps after the first); "
           "peak RSS of the training process; select_action = mean over 60 calls on dataset observations, batch "
           "1, one torch thread. Ratios against `diffusion` (first task).", "",
           "| method | params | train step (s) | x diffusion | peak RSS (MB) | x diffusion | select_action (ms) | "
           "x diffusion |", "|---|---|---|---|---|---|---|---|"]
    for method, e in efficiency.items():
        def ratio(key, e=e):
            return f"{e[key] / base[key]:.2f}" if base and base.get(key) else "-"
        params = f"{e['params'] / 1e6:.2f} M" if e.get("params") else "-"
        eff.append(f"| {method} | {params} | {e['train_step_s']:.3f} | {ratio('train_step_s')} | "
                   f"{e['peak_rss_mb']:.0f} | {ratio('peak_rss_mb')} | {e['select_action_ms']:.1f} | "
                   f"{ratio('select_action_ms')} |")
    (out / "efficiency.md").write_text("\n".join(eff) + "\n")
    (out / "efficiency.json").write_text(json.dumps(efficiency, indent=2))
    return rows


def plot(out: Path, tasks: list[str], methods: list[str], rows: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from lerobot_cyclemanip.evaluate import load_reports

    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.5), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for r in (r for r in rows if r["task"] == task):
            ns = sorted(int(n) for n in r["per_n"])
            ax.plot(ns, [r["per_n"][str(n)]["success_rate"] for n in ns], marker="o", label=r["method"])
        ax.set(title=task, xlabel="commanded cycles N", ylabel="success (%)", ylim=(-5, 105))
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(plots / "success_by_n.png", dpi=120)
    written.append(plots / "success_by_n.png")
    plt.close(fig)

    fig, axes = plt.subplots(len(tasks), len(methods), figsize=(2.6 * len(methods), 2.6 * len(tasks)), squeeze=False)
    for i, task in enumerate(tasks):
        for j, method in enumerate(methods):
            if not any(r["task"] == task and r["method"] == method for r in rows):
                axes[i][j].set_axis_off()  # a method that runs only on other tasks
                continue
            reps = load_reports(out / "eval" / task / method / "cycle_reports.jsonl")
            conf = np.zeros((12, 8))
            for r in reps:
                conf[min(int(r["counted_cycles"]), 11), int(r["target_cycles"]) - 1] += 1
            axes[i][j].imshow(conf, origin="lower", cmap="Blues", aspect="auto", extent=(0.5, 8.5, -0.5, 11.5))
            axes[i][j].plot([1, 8], [1, 8], "r:", lw=0.8)
            axes[i][j].set_title(f"{task}\n{method}", fontsize=7)
            axes[i][j].set_xlabel("commanded", fontsize=7)
            axes[i][j].set_ylabel("counted", fontsize=7)
    fig.tight_layout()
    fig.savefig(plots / "confusion.png", dpi=120)
    written.append(plots / "confusion.png")
    plt.close(fig)

    for key, name in (("loss", "loss_curves.png"), ("progress_accuracy", "progress_accuracy.png")):
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.5), squeeze=False)
        for ax, task in zip(axes[0], tasks, strict=True):
            for method in methods:
                curve = [r for r in training_curve(out / "train" / task / f"{method}.log") if key in r]
                if curve:
                    ax.plot([r["step"] for r in curve], [r[key] for r in curve], label=method)
            ax.set(title=task, xlabel="training step", ylabel=key.replace("_", " "))
            if key == "loss":
                ax.set_yscale("log")  # the methods' losses differ by orders of magnitude (ACT adds its KL term)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(plots / name, dpi=120)
        written.append(plots / name)
        plt.close(fig)
    return written


def count_similarity(counts: range, trained: range, encoder: str = "minilm", text: str = "count") -> list[dict]:
    """For each count, the trained count whose instruction embedding (the policies' frozen text encoder, on
    the count as they read it) is the most similar, and the cosine similarities."""
    import torch

    from lerobot_policy_cyclemanip import language

    def emb(n):
        return language.encode([f"repeat it {n} times"], encoder, "", text)[0]

    rows = []
    for n in counts:
        sims = {m: float(torch.nn.functional.cosine_similarity(emb(n), emb(m), dim=0)) for m in trained}
        nearest = max(sims, key=sims.get)
        rows.append({"count": n, "nearest_trained": nearest, "similarity": sims})
    return rows


def run_extrapolation(tasks: list[str], methods: list[str], out: Path, preset: Preset, cycles: str,
                      device: str = "cpu") -> list[dict]:
    """Evaluate the trained policies at commanded counts outside the trained range (`cycles`, e.g. "9-12"),
    each executed as in the main evaluation; writes extrapolate/<cycles>/results.md and .json."""
    from lerobot_cyclemanip.generate import parse_cycles

    lo, hi = parse_cycles(cycles)
    folder = out / EXTRAPOLATE_DIR / cycles
    rows = []
    for task in tasks:
        for method in methods:
            if not preset.runs(task, method):
                continue
            ckpt = out / "train" / task / method / "checkpoints" / f"{preset.steps:06d}" / "pretrained_model"
            record = out / "eval" / task / method / "execution.json"
            coeff = (json.loads(record.read_text())["temporal_ensemble_coeff"] if record.exists()
                     else trained_ensemble_coeff(ckpt))
            ev = folder / task / method
            m = _eval_run(task, ckpt, ev, folder / task / f"{method}.log", preset, preset.extrapolate_episodes, 1000,
                          coeff, device, f"extrapolating {method} on {task}", cycles)
            outcomes = outcome_counts(ev)
            rows.append({"task": task, "method": method, "cycles": [lo, hi], "temporal_ensemble_coeff": coeff,
                         "success_rate": m["overall"]["success_rate"], "cycle_deviation": m["overall"]["cycle_deviation"],
                         "episodes": m["overall"]["episodes"], "per_n": m["per_n"], "outcomes": outcomes})
    (folder / "results.json").write_text(json.dumps(rows, indent=2))
    ns = list(range(lo, hi + 1))
    lines = [f"# Commanded counts beyond the trained range: N = {lo}..{hi}", "",
             f"Policies trained on N = 1..8 ({preset.steps} steps), evaluated at N = {lo}..{hi} on "
             f"{preset.extrapolate_episodes} episodes per task and method (seeds 1000.., N = {lo} + seed mod "
             f"{hi - lo + 1}); episode limits grow with N (1.5 x the expert's plan). Suc % / Cyc per N.", "",
             "| task | method | " + " | ".join(f"N = {n}" for n in ns) + " | all |", "|---|---|" + "---|" * (len(ns) + 1)]
    for r in rows:
        cells = [f"{r['per_n'][str(n)]['success_rate']:.0f} / {r['per_n'][str(n)]['cycle_deviation']:.1f}"
                 if str(n) in r["per_n"] else "-" for n in ns]
        lines.append(f"| {r['task']} | {r['method']} | " + " | ".join(cells)
                     + f" | {r['success_rate']:.0f} / {r['cycle_deviation']:.2f} |")
    lines += ["", "| task | method | " + " | ".join(OUTCOMES) + " |", "|---|---|" + "---|" * len(OUTCOMES)]
    for r in rows:
        lines.append(f"| {r['task']} | {r['method']} | " + " | ".join(str(r["outcomes"][k]) for k in OUTCOMES) + " |")
    sims = count_similarity(range(lo, hi + 1), range(1, 9))  # MiniLM ships in a PyPI wheel: always there
    (folder / "count_similarity.json").write_text(json.dumps(sims, indent=2))
    lines += ["", "How the policies' frozen text encoder (MiniLM on the count) places the new counts: the most "
              "similar trained count and its cosine similarity.", "",
              "| count | nearest trained count | similarity | similarity to 8 |", "|---|---|---|---|"]
    for r in sims:
        lines.append(f"| {r['count']} | {r['nearest_trained']} | {r['similarity'][r['nearest_trained']]:.3f} | "
                     f"{r['similarity'][8]:.3f} |")
    (folder / "results.md").write_text("\n".join(lines) + "\n")
    print((folder / "results.md").read_text())
    return rows


def run_bench(tasks: list[str], methods: list[str], preset_name: str, out: Path, device: str = "cpu",
              extrapolate: str | None = None) -> list[dict]:
    from gym_cyclemanip.tasks import TASKS

    if preset_name not in PRESETS:
        raise SystemExit(f"error: unknown preset {preset_name!r}; choose one of {', '.join(PRESETS)}")
    bad = [t for t in tasks if t not in TASKS]
    if bad:
        raise SystemExit(f"error: unknown task(s) {bad}; choose from {', '.join(sorted(TASKS))}")
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise SystemExit(f"error: unknown method(s) {bad}; choose from {', '.join(METHODS)}")
    if extrapolate:
        from gym_cyclemanip.episode_limits import extrapolation_refusal
        from lerobot_cyclemanip.generate import parse_cycles

        try:
            hi = parse_cycles(extrapolate)[1]
        except ValueError as err:
            raise SystemExit(f"error: --extrapolate: {err}") from None
        refused = [r for r in (extrapolation_refusal(TASKS[t], hi) for t in tasks) if r]
        if refused:
            raise SystemExit(f"error: --extrapolate {extrapolate}: " + "; ".join(refused)
                             + " (nothing was run; leave that task out)")
    preset = PRESETS[preset_name]
    out.mkdir(parents=True, exist_ok=True)
    settings = {"preset": preset_name, "device": device, "tasks": tasks, "methods": methods, "settings": asdict(preset),
                "flags": {m: method_flags(m, preset) for m in methods},
                "machine": {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                            "platform": platform.platform(), "python": platform.python_version()}}
    previous = out / "settings.json"
    if previous.exists():
        old = json.loads(previous.read_text())

        def trained(s: dict) -> dict:  # what datasets and trainings depend on; evaluations record their own
            return {k: v for k, v in s.items() if k not in EVAL_ONLY}

        if (old["preset"], trained(old["settings"])) != (preset_name, trained(settings["settings"])):
            raise SystemExit(f"error: {out} holds a bench with other settings (preset {old['preset']!r}); "
                             "use a new --out folder (nothing was changed)")
    previous.write_text(json.dumps(settings, indent=2))
    roots = {task: dataset_for(task, out, preset) for task in tasks}
    jobs = [(task, m) for task in tasks for m in methods if preset.runs(task, m)]
    for task in tasks:
        for skipped in (m for m in methods if not preset.runs(task, m)):
            print(f"[bench] {skipped} runs only on {', '.join(preset.method_tasks[skipped])}: not on {task}", flush=True)

    def train_and_evaluate(job):
        task, method = job
        ckpt = train(task, method, roots[task], out, preset, device)
        chosen = choose_ensemble_coeff(task, method, ckpt, out, preset, device)
        evaluate(task, method, ckpt, out, preset, device, chosen)
        evaluate_as_trained(task, method, ckpt, out, preset, chosen, device)
        return ckpt

    # Threads only wait on lerobot-train / cyclemanip eval subprocesses; `parallel` of them run at once, the
    # longest first (so that the last one to finish is a short one), over every task's jobs together.
    order = sorted(jobs, key=lambda j: -COST_RANK.get(j[1], 0))
    with ThreadPoolExecutor(max_workers=max(1, preset.parallel)) as pool:
        ckpts = dict(zip(order, pool.map(train_and_evaluate, order), strict=True))
    efficiency = {}
    for task, method in jobs:
        if method in efficiency:  # measured once per method, on the first task that runs it
            continue
        log = out / "train" / task / f"{method}.log"
        curve = training_curve(log)[1:] or training_curve(log)
        mem_file = out / "train" / task / f"{method}.memory.json"
        efficiency[method] = {
            "params": _params(log),
            "train_step_s": sum(r.get("updt_s", 0) + r.get("data_s", 0) for r in curve) / max(len(curve), 1),
            "peak_rss_mb": json.loads(mem_file.read_text())["peak_rss_mb"] if mem_file.exists() else 0.0,
            "select_action_ms": select_action_latency_ms(ckpts[(task, method)], roots[task])}
    rows = write_results(out, tasks, methods, preset_name, preset, efficiency)
    plot(out, tasks, methods, rows)
    print((out / "results.md").read_text())
    print(f"[bench] results in {out}/results.md, results.json, efficiency.md and plots/")
    if extrapolate:
        run_extrapolation(tasks, methods, out, preset, extrapolate, device)
        print(f"[bench] beyond the trained counts: {out / EXTRAPOLATE_DIR / extrapolate}/results.md")
    return rows
