"""The bench's presets: what every method trains on and how long (data), and each method's flags."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

# Preset fields that change only how trained policies are evaluated: a bench folder can be rerun with new
# values (each evaluation records its execution setting and is redone if it differs).
EVAL_ONLY = ("eval_batch", "ensemble_candidates", "validation_episodes", "validation_seed", "extrapolate_episodes",
             "async_envs")
METHODS = ("cyclemanip", "cyclemanip_no_progress", "cyclemanip_no_history", "cyclemanip_diffusion", "diffusion",
           "act", "act_cyclemanip")
# Relative training cost at the cpu preset (measured: stock diffusion's loader answers 4 delta queries per
# sample), to start the long trainings first when several run side by side.
COST_RANK = {"diffusion": 7, "act": 6, "cyclemanip_diffusion": 5, "act_cyclemanip": 4, "cyclemanip": 3,
             "cyclemanip_no_progress": 2, "cyclemanip_no_history": 1}
# `--tasks all`: the eight tasks in the order of the paper's Table 1 (its columns)
ALL_TASKS = ("block_hammering", "bottle_shaking", "roller_rolling", "carrot_cutting", "dual_knife_chopping",
             "egg_beating", "chemical_mixing", "morse_tapping")
# What a preset's per_task may change for one task: its data (how many demonstrations, how much noise) and its
# training steps, the same for every method of that task.
PER_TASK_FIELDS = ("demos", "steps", "noise", "noise_fraction")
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
    depth_noise: bool = False  # datasets and evaluations through a real camera's depth (generate --depth-noise)
    robot_margin: float = 0.01  # m, the cloud's robot removal in datasets and evaluations (--cloud-robot-margin)
    noise: float = 0.0  # > 0: part of the demonstrations are noise-injected (cyclemanip generate --noise)
    noise_fraction: float = 1.0  # ...this share of them
    parallel: int = 1  # trainings (each followed by its evaluation) run at the same time
    threads: int | None = None  # torch threads per training / evaluation (None: torch's default)
    train_seed: int = 1000  # lerobot-train's --seed (initial weights, batch order); another one repeats a run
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
    # One task's own data plan or budget, e.g. {"block_hammering": {"demos": 960, "steps": 28000}}: every method
    # of that task gets it (the comparison stays fair within each task); only the fields in PER_TASK_FIELDS.
    per_task: dict[str, dict] = field(default_factory=dict)

    def __post_init__(self):
        for task, changes in self.per_task.items():
            bad = set(changes) - set(PER_TASK_FIELDS)
            if bad:
                raise ValueError(f"preset per_task[{task!r}] sets {sorted(bad)}; a task may only change "
                                 f"{', '.join(PER_TASK_FIELDS)} (every other setting is the run's)")

    def for_task(self, task: str) -> Preset:
        """This preset as one task sees it: its per_task changes applied (the same preset where there are none)."""
        changes = self.per_task.get(task)
        return replace(self, per_task={}, **changes) if changes else self

    def describe(self, key: str, tasks: list[str]) -> str:
        """A per-task setting in a sentence: "14000", or "14000 (block_hammering: 28000)" where a task has its own."""
        own = [f"{t}: {getattr(self.for_task(t), key)}" for t in tasks
               if getattr(self.for_task(t), key) != getattr(self, key)]
        return f"{getattr(self, key)}" + (f" ({', '.join(own)})" if own else "")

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
                    # one task per method: two trainings, and still the paper's two-task layout with a gap each
                    method_tasks={"cyclemanip_diffusion": ["bottle_shaking"], "act": ["block_hammering"]},
                    per_task={"block_hammering": {"steps": 6}},  # a task's own budget, as cpu_cloud_per_task's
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
    # Every task through the same pipeline (issue 26's smoke test): each task's object state feeds a 2-step
    # lerobot-train and a 1-episode evaluation. The cheapest run that still builds each task's policy and env;
    # no validation (its candidates would double the evaluations) and nothing asserted about success.
    "smoke_tasks": Preset(demos=2, steps=2, batch_size=2, eval_episodes=1, save_freq=2, episode_length=30,
                          state_only=True, parallel=2, threads=1,
                          cyclemanip=["--policy.preset=cpu_state", "--policy.fusion_dim=32",
                                      "--policy.regression_hidden=32", "--policy.history_d_model=16",
                                      "--policy.history_ff=32", "--policy.scheduler_warmup_steps=1",
                                      "--policy.scheduler_horizon_steps=4"]),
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
    # Noise per task (issue 26): at sigma 0.02 the noisy experts of four tasks almost never make eight counted
    # cycles (docs/noisy_experts.md, 16 seeds per cell: N = 8 kept carrot cutting 1, dual-knife chopping 2, egg
    # beating 0, chemical mixing 0, and chemical mixing 0 at N = 1 too; a cut or a stroke pushed off its path
    # misses its contact, a drop misses the flask), so generation gave up (30 failed seeds in a row). Each gets
    # the largest of 0.01 / 0.005 that keeps at least a third of its N = 8 attempts: at 0.01 egg beating 11 of
    # 16, dual-knife chopping 6, chemical mixing 7 (6-7 at N = 1 and 5 too); carrot cutting 3 at 0.01, 11 at
    # 0.005. The other four keep 0.02 (3-11 of 16 at N = 8).
    "cpu": Preset(demos=480, steps=CPU_STEPS, batch_size=64, eval_episodes=48, eval_batch=8, save_freq=3500,
                  state_only=True, noise=0.02, noise_fraction=0.5, parallel=2, threads=1,
                  # egg beating and chemical mixing, at 44% and 52% on 480 demonstrations once their frames showed
                  # where the hands go, fail at handling (a whisk slipping out, a bowl brushed, a dropper lost):
                  # the precision more demonstrations buy (hammering: docs/results.md)
                  # carrot cutting, at 56% on 480 (its failures mostly a count off by one, both ways), the same.
                  # All of the cosine (28,000 steps) where it did better on the validation seeds: 14,000 left the
                  # policies under-fitted (their grasps fell toward the layouts' middle, training layouts too); carrot
                  # cutting's validation fell with it (100% -> 94%), so it keeps 14,000 (docs/results_all_tasks.md)
                  per_task={"carrot_cutting": {"noise": 0.005, "demos": 960},
                            "dual_knife_chopping": {"noise": 0.01, "steps": 28000},
                            "egg_beating": {"noise": 0.01, "demos": 960, "steps": 28000},
                            "chemical_mixing": {"noise": 0.01, "demos": 960, "steps": 28000}},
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

# A camera that is not perfect (issue 27 part 6): the cpu_cloud checkpoint, trained on exact clouds, did 20.8% under
# `--env.depth_noise=true` with a flat crop, 45.8% with the crop above the fitted table plane (now the default) and
# 60.4% with a 2 cm robot margin besides (docs/results.md). The same preset with the noisy depth and the 2 cm margin
# in its datasets and in its validation and evaluation envs.
PRESETS["cpu_cloud_noisy"] = replace(PRESETS["cpu_cloud"], depth_noise=True, robot_margin=0.02,
                                     cyclemanip=[*PRESETS["cpu_cloud"].cyclemanip, "--policy.cloud_robot_margin=0.02"])

# Issue 27's first lever for block hammering from clouds (72.9% at 14,000 steps, the goal 85%): the same run carried
# on to the end of its cosine, 28,000 steps annealed to zero, as the state preset's 28,000-step run was
# (docs/results_cpu_28k.md). The schedule flags already put the horizon at 28,000, so a bench folder holding the
# cpu_cloud training resumes it from step 14,000 instead of starting over.
PRESETS["cpu_cloud_28k"] = replace(PRESETS["cpu_cloud"], steps=2 * CPU_STEPS)
# The same run from another training seed (initial weights and batch order; the data and every evaluation seed
# unchanged): how far two trainings of one recipe differ, beside the rows that compare recipes.
PRESETS["cpu_cloud_seed1001"] = replace(PRESETS["cpu_cloud"], train_seed=1001)
PRESETS["cpu_cloud_28k_seed1001"] = replace(PRESETS["cpu_cloud_28k"], train_seed=1001)  # ... carried on to 28,000
# The progress head's lever on clouds: at 14,000 steps hammering did 72.9% with it (two seeds) and 91.7% without,
# while on bottle shaking it kept the count (Cyc 0.04 against 0.60; docs/results.md). The same run with its loss
# weighted 0.02 instead of 0.1.
PRESETS["cpu_cloud_progress_weight_0.02"] = replace(
    PRESETS["cpu_cloud"], cyclemanip=[*PRESETS["cpu_cloud"].cyclemanip, "--policy.progress_loss_weight=0.02"])
PRESETS["cpu_cloud_progress_weight_0.02_28k"] = replace(PRESETS["cpu_cloud_progress_weight_0.02"], steps=2 * CPU_STEPS)
# The other lever on the head: what it predicts. The paper's target is the frame's share of its episode, which for
# a count N also tells how long N cycles last (a clock the policy can stop by); hammering's failures from clouds
# were counts one or more strikes short. `--policy.progress_target=cycles`: the cycles completed so far instead
# (the authors' multi_task_counter variant).
PRESETS["cpu_cloud_progress_cycles"] = replace(
    PRESETS["cpu_cloud"], cyclemanip=[*PRESETS["cpu_cloud"].cyclemanip, "--policy.progress_target=cycles"])

# The demonstrations' lever: the standalone cloud probe overfitted the layouts it saw (81% on training seeds, 64.6% on
# unseen ones; notes/point-clouds.md), and at 480 demonstrations the 14,000 steps at batch 64 see each frame about 7
# times. Twice the demonstrations (960, 120 per count), the same steps and schedule for every method.
PRESETS["cpu_cloud_960"] = replace(PRESETS["cpu_cloud"], demos=960)
PRESETS["cpu_cloud_960_seed1001"] = replace(PRESETS["cpu_cloud_960"], train_seed=1001)  # the spread, measured
# Both levers at once: twice the demonstrations (77.1% at 14,000 steps from seed 1000, against 70.8-72.9% at 480)
# and the run carried on to the end of its cosine (480 demonstrations: 72.9% -> 83.3%), resumed from the 14,000-step
# checkpoint in a copy of its bench folder as cpu_cloud_28k was. Measured: 87.5% / Cyc 0.13 (seed 1000) and
# 85.4% / 0.13 (seed 1001) on hammering's 48 unseen seeds, the first recipe at issue 27's goal on both seeds
# (docs/results.md). Its other methods (no progress head, the short window) train the same 28,000 steps from scratch.
PRESETS["cpu_cloud_960_28k"] = replace(PRESETS["cpu_cloud_960"], steps=2 * CPU_STEPS)
PRESETS["cpu_cloud_960_28k_seed1001"] = replace(PRESETS["cpu_cloud_960_28k"], train_seed=1001)  # ... its second seed
# Issue 27's whole comparison at the recipe that met the goal on each task: bottle shaking's 480 demonstrations and
# 14,000 steps (87.5%, Cyc 0.04), block hammering's 960 and 28,000 (87.5% and 85.4%, Cyc 0.13): every method of a
# task the same data and steps, in one run, for the 3-hour line (the datasets, six trainings two at a time and
# their validations and evaluations).
PRESETS["cpu_cloud_per_task"] = replace(PRESETS["cpu_cloud"], per_task={"block_hammering": {"demos": 960,
                                                                                             "steps": 2 * CPU_STEPS}})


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
