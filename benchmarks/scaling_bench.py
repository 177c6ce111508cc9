"""Scaling of generation, training and evaluation through the real CLIs (issue 12); writes DIR/scaling.{json,md}.

    .venv/bin/python benchmarks/scaling_bench.py --out outputs/scaling      # sized for 10-15 min on 2 idle cores
    .venv/bin/python benchmarks/scaling_bench.py --quick --out /tmp/scaling # tiny sizes, a smoke check
    .venv/bin/python benchmarks/scaling_bench.py --out outputs/scaling --gpu-samples-per-s R  # + GPU hours

Every measurement is a command a user runs, started as a child process and timed by wall clock:
  1. generation (`cyclemanip generate --state-only`, bottle shaking, N = 1..8) with `--workers 1`, with
     `--workers 2`, and as two shards (`--shard 0/2`, `--shard 1/2`, `--workers 1` each) started at the same
     time, then `cyclemanip merge` of the two, timed on its own: episodes/s and frames/s;
  2. training (`lerobot-train`, the `cpu` bench preset's cyclemanip: `--policy.preset=cpu_state`) on the
     1-worker dataset, with 1 process x 1 thread, 2 processes x 1 thread (`accelerate launch --multi_gpu`, CPU
     processes over gloo) and 1 process x 2 threads: samples/s from the per-step times LeRobot logs;
  3. evaluation (`cyclemanip eval`, object-state observations) of one checkpoint on the same seeds with
     `--eval.batch_size` 1, 2, 4, 8, and with `--eval.use_async_envs=true` for the batches above 1: episodes/s;
  4. the inputs of the paper-preset projection: `cyclemanip generate` with rendering (head camera and point
     cloud at the paper preset's size, one process) for its cost per frame, and a few `lerobot-train` steps of
     the paper preset's cyclemanip (the default config, point clouds) in one process on that data. From these
     and a per-GPU throughput that is an explicit, assumed parameter (`--gpu-samples-per-s`, no default) it
     states what the paper preset (PRESETS["paper"] in lerobot_cyclemanip/bench/presets.py, 8 tasks) costs on 8 GPUs.
     Everything there is labelled "projected"; nothing projected is measured.

Run it on a quiet machine: the load average at the start and the end is recorded next to the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot_cyclemanip.bench.presets import PRESETS, method_flags  # noqa: E402
from lerobot_cyclemanip.bench.report import training_curve  # noqa: E402
from lerobot_cyclemanip.launch_watch import run_launch  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]

BIN = Path(sys.executable).parent
TASK = "bottle_shaking"
REPO = "local/scaling_bench"
SHIPPED = REPO_ROOT / "checkpoints" / "cpu" / TASK
DOCS_BENCH = REPO_ROOT / "docs" / "benchmarks.json"
GPUS = 8


# ---- running the CLIs ----------------------------------------------------------------------------------------
def child_env(threads: int | None = None, **extra: str) -> dict:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), HF_HUB_OFFLINE="1")
    if threads:  # torch and BLAS read these at start-up
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    env.update(extra)
    return env


def shown(cmd: list, work: Path) -> str:
    """A command as a user types it: the venv's binaries by name, the scratch folder as DIR."""
    text = " ".join(shlex.quote(str(a)) for a in cmd)
    return text.replace(str(BIN) + "/", ".venv/bin/").replace(str(work), "DIR")


def run_together(jobs: list[tuple[list, Path, dict]]) -> float:
    """Start every (command, log, env) at once, wait for all; the wall seconds from the first start to the
    last end. A failing command raises with the end of its log."""
    procs = []
    t0 = time.perf_counter()
    for cmd, log, env in jobs:
        log.parent.mkdir(parents=True, exist_ok=True)
        f = log.open("w")
        proc = subprocess.Popen([str(a) for a in cmd], stdout=f, stderr=subprocess.STDOUT, env=env)
        procs.append((proc, f, cmd, log))
    try:
        codes = [p.wait() for p, *_ in procs]
    except BaseException:  # interrupted (Ctrl-C, a timeout's signal): take the children down too
        for p, *_ in procs:
            p.kill()
        raise
    wall = time.perf_counter() - t0
    for (_, f, cmd, log), code in zip(procs, codes):
        f.close()
        if code != 0:
            tail = "\n".join(log.read_text().splitlines()[-30:])
            raise RuntimeError(f"{Path(str(cmd[0])).name} failed (exit {code}); log: {log}\n{tail}")
    return wall


def progress(part: str, text: str) -> None:
    print(f"[scaling] {part}: {text}", flush=True)


# ---- 1. generation ---------------------------------------------------------------------------------------------
def generate_cmd(root: Path, episodes: int, workers: int, extra: tuple = ()) -> list:
    return [BIN / "cyclemanip", "generate", "--task", TASK, "--state-only", "--episodes", episodes, "--cycles",
            "1-8", "--root", root, "--repo-id", REPO, "--overwrite", "--workers", workers, *extra]


def dataset_counts(root: Path) -> dict:
    info = json.loads((root / "meta" / "info.json").read_text())
    record = root / "meta" / "cyclemanip.json"
    seconds = json.loads(record.read_text()).get("seconds") if record.exists() else None
    return {"episodes": info["total_episodes"], "frames": info["total_frames"], "generator_s": seconds}


def rates(row: dict) -> dict:
    row["episodes_per_s"] = row["episodes"] / row["wall_s"]
    row["frames_per_s"] = row["frames"] / row["wall_s"]
    return row


def generation(work: Path, episodes: int) -> dict:
    g = work / "generation"
    rows = {}
    for workers in (1, 2):
        root = g / f"workers{workers}"
        cmd = generate_cmd(root, episodes, workers)
        wall = run_together([(cmd, g / f"workers{workers}.log", child_env())])
        row = rates({"label": f"1 command, --workers {workers}", "processes": workers, "wall_s": wall,
                     **dataset_counts(root), "command": shown(cmd, work)})
        rows[f"workers_{workers}"] = row
        progress("generation", f"--workers {workers}: {wall:.1f} s, {row['episodes_per_s']:.2f} episodes/s")
    shards = [g / f"shard{i}" for i in range(2)]
    jobs = [(generate_cmd(root, episodes, 1, ("--shard", f"{i}/2")), g / f"shard{i}.log", child_env())
            for i, root in enumerate(shards)]  # --shard last, as the shard tests pass it
    wall = run_together(jobs)
    counts = [dataset_counts(r) for r in shards]
    rows["shards_2"] = rates({"label": "2 shards at once (--shard 0/2, 1/2), --workers 1 each", "processes": 2,
                              "wall_s": wall, "episodes": sum(c["episodes"] for c in counts),
                              "frames": sum(c["frames"] for c in counts),
                              "generator_s": [c["generator_s"] for c in counts], "per_shard": counts,
                              "command": " & ".join(shown(j[0], work) for j in jobs)})
    progress("generation", f"2 shards in parallel: {wall:.1f} s, {rows['shards_2']['episodes_per_s']:.2f} episodes/s")
    merged = g / "merged"
    cmd = [BIN / "cyclemanip", "merge", "--root", merged, "--repo-id", REPO, "--overwrite", *shards]
    wall = run_together([(cmd, g / "merge.log", child_env())])
    rows["merge"] = rates({"label": "cyclemanip merge of the 2 shards", "processes": 1, "wall_s": wall,
                           **dataset_counts(merged), "command": shown(cmd, work)})
    rows["shards_2_and_merge"] = rates({"label": "2 shards at once + merge", "processes": 2,
                                        "wall_s": rows["shards_2"]["wall_s"] + wall,
                                        "episodes": rows["merge"]["episodes"], "frames": rows["merge"]["frames"]})
    progress("generation", f"merge: {wall:.1f} s ({rows['merge']['episodes']} episodes, "
             f"{rows['merge']['frames']} frames; 1 worker wrote {rows['workers_1']['episodes']} / "
             f"{rows['workers_1']['frames']})")
    base = rows["workers_1"]["episodes_per_s"]
    ratios = {k: rows[k]["episodes_per_s"] / base for k in ("workers_2", "shards_2", "shards_2_and_merge")}
    return {"task": TASK, "episodes": episodes, "rows": rows, "ratios_vs_workers_1": ratios,
            "dataset": str(g / "workers1")}


# ---- 2. training -----------------------------------------------------------------------------------------------
def train_cmd(flags: list[str], root: Path, out: Path, processes: int, steps: int, batch: int, log_freq: int,
              save: bool = True) -> list:
    train = [BIN / "lerobot-train", *flags, f"--dataset.repo_id={REPO}", f"--dataset.root={root}",
             f"--output_dir={out}", f"--steps={steps}", f"--batch_size={batch}", f"--save_freq={steps}",
             f"--log_freq={log_freq}", "--num_workers=0", "--policy.push_to_hub=false", "--policy.device=cpu",
             "--seed=1000"] + ([] if save else ["--save_checkpoint=false"])
    if processes == 1:
        return train
    return [BIN / "accelerate", "launch", "--multi_gpu", "--num_processes", processes, "--num_machines", "1",
            "--mixed_precision", "no", "--dynamo_backend", "no", *train]


def step_timing(log: Path, log_freq: int, processes: int, batch: int) -> dict:
    """Samples/s without start-up, from the step times LeRobot logs.

    Chosen over differencing two runs of different lengths (which would double the cost): every logged line
    carries updt_s and data_s averaged over the `log_freq` steps since the previous line (LeRobot resets its
    meters after each log; with several processes each is the slowest rank's). The first logged window holds
    the first step (graph and allocator warm-up, the first history lookups) and is left out; a step is then
    data_s + updt_s, so samples/s = processes x batch / step. Logging, checkpointing and start-up fall outside
    it (they are in the wall time, recorded next to it)."""
    rows = [r for r in training_curve(log) if "updt_s" in r and "data_s" in r]
    timed = [r for r in rows if r["step"] > log_freq] or rows[-1:]  # one window only: keep it rather than none
    if not timed:
        raise RuntimeError(f"no logged training steps in {log}")
    data_s = sum(r["data_s"] for r in timed) / len(timed)
    update_s = sum(r["updt_s"] for r in timed) / len(timed)
    text = log.read_text()
    effective = [line.split("Effective batch size:", 1)[1].strip() for line in text.splitlines()
                 if "Effective batch size:" in line]
    return {"timed_steps": int(len(timed) * log_freq), "warmup_steps_excluded": int(timed[0]["step"] - log_freq),
            "step_s": data_s + update_s, "data_s": data_s, "update_s": update_s,
            "samples_per_s": processes * batch / (data_s + update_s),
            "effective_batch_log": effective[0] if effective else None}


def training(work: Path, dataset: Path, steps: int, batch: int, log_freq: int) -> dict:
    t = work / "training"
    flags = method_flags("cyclemanip", PRESETS["cpu"])
    rows = {}
    for key, processes, threads, label in (("p1_t1", 1, 1, "1 process x 1 thread"),
                                           ("p2_t1", 2, 1, "2 processes x 1 thread (accelerate, gloo)"),
                                           ("p1_t2", 1, 2, "1 process x 2 threads")):
        out = t / key
        cmd = train_cmd(flags, dataset, out, processes, steps, batch, log_freq)
        env = child_env(threads, **({"ACCELERATE_USE_CPU": "true"} if processes > 1 else {}))
        if processes > 1:  # accelerate launch: a process may hang in gloo's teardown after training (launch_watch)
            t0 = time.perf_counter()
            launched = run_launch(cmd, t / f"{key}.log", env, timeout_s=3600)
            wall = time.perf_counter() - t0
            if launched["returncode"] != 0:
                raise RuntimeError(f"accelerate launch failed (exit {launched['returncode']}); log: {t / f'{key}.log'}")
        else:
            launched = {"teardown_hang": False}
            wall = run_together([(cmd, t / f"{key}.log", env)])
        row = {"label": label, "processes": processes, "threads_per_process": threads, "batch_per_process": batch,
               "steps": steps, "wall_s": wall, "teardown_hang": launched["teardown_hang"],
               "wall_samples_per_s": processes * batch * steps / wall,
               **step_timing(t / f"{key}.log", log_freq, processes, batch),
               "checkpoint": str(out / "checkpoints" / "last" / "pretrained_model"),
               "command": ("ACCELERATE_USE_CPU=true " if processes > 1 else "") + f"OMP_NUM_THREADS={threads} "
               + shown(cmd, work)}
        rows[key] = row
        progress("training", f"{label}: {row['samples_per_s']:.0f} samples/s (step {row['step_s'] * 1000:.0f} ms, "
                 f"{row['timed_steps']} timed steps; {wall:.1f} s wall with start-up)")
    r = {k: v["samples_per_s"] for k, v in rows.items()}
    return {"policy_flags": flags, "rows": rows,
            "ratios": {"p2_t1_vs_p1_t1": r["p2_t1"] / r["p1_t1"], "p2_t1_vs_p1_t2": r["p2_t1"] / r["p1_t2"],
                       "p1_t2_vs_p1_t1": r["p1_t2"] / r["p1_t1"]}}


# ---- 3. evaluation ---------------------------------------------------------------------------------------------
def evaluation(work: Path, ckpt: Path, episodes: int, batches: list[int], async_batches: list[int],
               episode_length: int | None, threads: int, seed: int) -> dict:
    from gym_cyclemanip import gym_id

    e = work / "evaluation"
    rows = {}
    runs = [(b, False) for b in batches] + [(b, True) for b in async_batches]
    for batch, use_async in runs:
        key = f"batch_{batch}" + ("_async" if use_async else "")
        out = e / key
        cmd = [BIN / "cyclemanip", "eval", f"--policy.path={ckpt}", f"--env.task={gym_id(TASK).split('/', 1)[1]}",
               "--env.obs_type=state", f"--eval.n_episodes={episodes}", f"--eval.batch_size={batch}",
               f"--eval.use_async_envs={str(use_async).lower()}", "--policy.device=cpu", f"--seed={seed}",
               f"--output_dir={out}"] + ([f"--env.episode_length={episode_length}"] if episode_length else [])
        wall = run_together([(cmd, e / f"{key}.log", child_env(threads))])
        info = json.loads((out / "eval_info.json").read_text())["overall"]
        metrics = json.loads((out / "cycle_metrics.json").read_text())["overall"]
        reports = [json.loads(line) for line in (out / "cycle_reports.jsonl").read_text().splitlines() if line]
        kept = sorted(reports, key=lambda r: r["seed"])[:episodes]
        env_steps = sum(r["steps"] for r in kept)
        # LeRobot's eval_s times its rollouts (and the videos it always renders, up to 10 episodes), not
        # the start-up (imports, env and policy construction), which the wall time holds.
        row = {"label": f"batch {batch}" + (", async envs" if use_async else ""), "batch_size": batch,
               "async_envs": use_async, "episodes": info["n_episodes"], "env_steps": env_steps,
               "rollout_s": info["eval_s"], "episodes_per_s": info["n_episodes"] / info["eval_s"],
               "env_steps_per_s": env_steps / info["eval_s"], "wall_s": wall,
               "wall_episodes_per_s": info["n_episodes"] / wall, "success_rate": metrics["success_rate"],
               "command": f"OMP_NUM_THREADS={threads} " + shown(cmd, work)}
        rows[key] = row
        progress("evaluation", f"{row['label']}: {row['episodes_per_s']:.2f} episodes/s "
                 f"({row['rollout_s']:.1f} s of rollouts, {wall:.1f} s wall with start-up)")
    base = next(iter(rows.values()))["episodes_per_s"]
    return {"checkpoint": str(ckpt), "episodes": episodes, "seed": seed, "episode_length": episode_length,
            "threads": threads, "rows": rows, "ratios_vs_first_row": {k: v["episodes_per_s"] / base
                                                                        for k, v in rows.items()}}


# ---- 4. the paper preset: measured inputs and the projection ----------------------------------------------------
def rendered_generation(work: Path, episodes: int) -> dict:
    paper = PRESETS["paper"]
    root = work / "rendered"
    cmd = [BIN / "cyclemanip", "generate", "--task", TASK, "--episodes", episodes, "--cycles", "1-8", "--root", root,
           "--repo-id", REPO, "--overwrite", "--workers", 1, "--image-size", paper.image_size, "--n-points",
           paper.n_points]
    wall = run_together([(cmd, work / "rendered.log", child_env())])
    row = rates({"label": f"{episodes} episodes with rendering, 1 process", "processes": 1, "wall_s": wall,
                 **dataset_counts(root), "image_size": paper.image_size, "n_points": paper.n_points,
                 "command": shown(cmd, work)})
    busy = row["generator_s"] or wall  # the generator's own time: without the command's start-up
    row["s_per_frame"] = busy / row["frames"]
    row["s_per_episode"] = busy / row["episodes"]
    progress("paper inputs", f"rendered generation: {row['s_per_episode']:.1f} s per episode, "
             f"{row['s_per_frame'] * 1000:.1f} ms per frame in one process")
    return {**row, "dataset": str(root)}


def paper_policy_training(work: Path, dataset: Path, steps: int, batch: int, stand_in: bool = False) -> dict:
    """A few steps of the paper preset's cyclemanip (263 M parameters) in one CPU process. With `stand_in`
    (--quick) the small `--policy.preset=cpu` sizes replace it: the same path in seconds, not its cost."""
    flags = method_flags("cyclemanip", PRESETS["paper"]) + (["--policy.preset=cpu"] if stand_in else [])
    out = work / "paper_policy"
    cmd = train_cmd(flags, dataset, out, 1, steps, batch, 1, save=False)  # its checkpoint is ~1 GB: not written
    wall = run_together([(cmd, work / "paper_policy.log", child_env(1))])
    label = ("stand-in for the paper policy (--policy.preset=cpu, --quick)" if stand_in
             else "paper preset's cyclemanip") + ", 1 process x 1 thread, CPU"
    row = {"label": label, "stand_in": stand_in, "processes": 1, "threads_per_process": 1,
           "batch_per_process": batch, "steps": steps, "wall_s": wall,
           **step_timing(work / "paper_policy.log", 1, 1, batch), "policy_flags": flags,
           "command": "OMP_NUM_THREADS=1 " + shown(cmd, work)}
    progress("paper inputs", f"{label}: {row['samples_per_s']:.2f} samples/s "
             f"(step {row['step_s']:.1f} s at batch {batch})")
    return row


def task_frames(demos: int, hold_steps: int, fallback_frames: float) -> dict:
    """Frames per task of a `demos`-episode dataset (N = 1..8 evenly): the expert lengths that
    benchmarks/sim_bench.py measured per task and N (docs/benchmarks.json) plus the hold frames."""
    from gym_cyclemanip.tasks import TASKS

    agreement = json.loads(DOCS_BENCH.read_text()).get("agreement", {}) if DOCS_BENCH.exists() else {}
    out = {}
    for task in sorted(TASKS):
        per_n = agreement.get(task, {}).get("per_n")
        if per_n:
            lengths = [v["mean_length"] for v in per_n.values()]  # one key for a fixed-count task
            out[task] = {"frames": demos * (sum(lengths) / len(lengths) + hold_steps),
                         "source": "docs/benchmarks.json expert lengths"}
        else:
            out[task] = {"frames": demos * fallback_frames, "source": f"{TASK} rendered episodes measured here"}
    return out


def docs_generation_cost() -> dict | None:
    """The rendered generation benchmarks/sim_bench.py measured (docs/benchmarks.json: 100 episodes with 2
    workers at the default 224 px / 1024 points), as seconds per frame of one process: wall x workers / frames,
    an upper bound (its wall includes the start-up and assumes both workers busy throughout)."""
    g = json.loads(DOCS_BENCH.read_text()).get("generation") if DOCS_BENCH.exists() else None
    if not g or "frames" not in g or "wall_s" not in g:
        return None
    return {"c_frame_s": g["wall_s"] * g["workers"] / g["frames"], "episodes": g["episodes"], "workers": g["workers"],
            "wall_s": g["wall_s"], "frames": g["frames"], "date": json.loads(DOCS_BENCH.read_text())["machine"]["date"],
            "source": "docs/benchmarks.json generation (benchmarks/sim_bench.py)"}


def projection(training_rows: dict, generation_rows: dict, rendered: dict, paper_cpu: dict | None,
               gpu_rate: float | None, gpu_efficiency: float, gen_processes: int) -> dict:
    """What the paper preset costs on GPUS GPUs, from the measured inputs and the named assumptions."""
    from lerobot_cyclemanip.generate import GenerationPlan

    paper = PRESETS["paper"]
    hold = GenerationPlan.__dataclass_fields__["hold_steps"].default
    frames = task_frames(paper.demos, hold, rendered["frames"] / rendered["episodes"])
    n_tasks, total_frames = len(frames), sum(v["frames"] for v in frames.values())
    reference = docs_generation_cost()
    paper_rate = paper_cpu["samples_per_s"] if paper_cpu and not paper_cpu["stand_in"] else None  # not a stand-in's
    measured = {
        "render_s_per_frame": rendered["s_per_frame"], "docs_render": reference, "frames_per_task": frames,
        "frames_all_tasks": total_frames,
        "state_only_2_shard_speedup": generation_rows["shards_2"]["episodes_per_s"]
        / generation_rows["workers_1"]["episodes_per_s"],
        "cpu_state_samples_per_s_1_thread": training_rows["p1_t1"]["samples_per_s"],
        "paper_policy_samples_per_s_1_cpu_thread": paper_rate,
        "cpu_2_process_efficiency": training_rows["p2_t1"]["samples_per_s"]
        / (2 * training_rows["p1_t1"]["samples_per_s"])}
    assumed = {"gpu_samples_per_s": gpu_rate, "gpu_efficiency": gpu_efficiency, "gen_processes": gen_processes,
               "gpus": GPUS, "batch_is_global": True}

    def gen_hours(c_frame: float, processes: int) -> float:
        return c_frame * total_frames / processes / 3600

    samples_task = paper.steps * paper.batch_size
    samples_all = n_tasks * samples_task
    rate = GPUS * gpu_rate * gpu_efficiency if gpu_rate else None
    generation = {"formula": "T_gen = c_frame x F / P (F: frames of all tasks; P processes, shards, scaling linearly)",
                  "hours_1_process": gen_hours(rendered["s_per_frame"], 1),
                  "hours_P_processes": gen_hours(rendered["s_per_frame"], gen_processes),
                  "docs_hours_1_process": gen_hours(reference["c_frame_s"], 1) if reference else None,
                  "docs_hours_P_processes": gen_hours(reference["c_frame_s"], gen_processes) if reference else None}
    training = {"formula": "T_train = tasks x steps x B / (G x r_gpu x e) (B: the preset's batch as the global "
                "batch, B / G per process)", "tasks": n_tasks, "steps": paper.steps, "batch": paper.batch_size,
                "batch_per_gpu": paper.batch_size / GPUS, "samples_per_task": samples_task,
                "samples_all_tasks": samples_all,
                "hours": samples_all / rate / 3600 if rate else None,
                "hours_with_batch_per_gpu": samples_all * GPUS / rate / 3600 if rate else None,
                "gpu_samples_per_s_for_24_h": samples_all / (GPUS * gpu_efficiency * 86_400),
                "cpu_1_thread_days": samples_all / paper_rate / 86_400 if paper_rate else None}
    return {"kind": "projected", "note": "computed from the measured inputs and the assumptions listed in it; "
            "nothing here was measured on a GPU",
            "paper_preset": {"demos": paper.demos, "steps": paper.steps, "batch_size": paper.batch_size,
                             "image_size": paper.image_size, "n_points": paper.n_points, "tasks": sorted(frames)},
            "measured_inputs": measured, "assumed": assumed, "generation": generation, "training": training}


# ---- the report ------------------------------------------------------------------------------------------------
def checkpoint_name(ckpt: Path) -> str:
    if ckpt.is_relative_to(REPO_ROOT):
        return f"`{ckpt.relative_to(REPO_ROOT)}` (shipped)"
    if ckpt.parts[-4:-2] == ("p1_t1", "checkpoints"):
        return "the 1-process training of section 2"
    return f"`{ckpt}`"


def write_report(out: Path, results: dict, command: str) -> None:
    (out / "scaling.json").write_text(json.dumps(results, indent=1))
    m = results["machine"]
    meas = results["measured"]
    g, t, e = meas["generation"], meas["training"], meas["evaluation"]
    lines = ["## Scaling: generation, training, evaluation (issue 12)", "",
             f"Produced by `{command}` on {m['date']} ({m['cpus']} CPUs, {m['platform']}, Python {m['python']}, "
             f"torch {m['torch']} with {m['torch_threads']} threads by default; load average "
             f"{m['load_average_start'][0]:.2f} at the start, {m['load_average_end'][0]:.2f} at the end). Every row is "
             "a real command started as its own process and timed by wall clock; sections 1-3 and the inputs of "
             "section 4 are **measured**, the section-4 results are **projected**.", "",
             f"### 1. Generation ({g['task']}, {g['episodes']} episodes, `--state-only`, N = 1..8) — measured", "",
             "| run | processes | wall (s) | episodes | frames | episodes/s | frames/s | x `--workers 1` |",
             "|---|---|---|---|---|---|---|---|"]
    base = g["rows"]["workers_1"]["episodes_per_s"]
    for key, r in g["rows"].items():
        lines.append(f"| {r['label']} | {r['processes']} | {r['wall_s']:.1f} | {r['episodes']} | {r['frames']} | "
                     f"{r['episodes_per_s']:.2f} | {r['frames_per_s']:.0f} | "
                     + (f"{r['episodes_per_s'] / base:.2f} |" if key != "merge" else "- |"))
    lines += ["", "Wall times include each command's start-up (imports, the first MuJoCo model); the merge row is "
              "the `cyclemanip merge` alone, which the last row adds to the shards.", "",
              f"### 2. Training (`lerobot-train`, {' '.join(t['policy_flags'])}) — measured", "",
              "| run | batch / process | timed steps | step (ms) | data / update (ms) | samples/s "
              "| x 1 process 1 thread | wall with start-up (s) |", "|---|---|---|---|---|---|---|---|"]
    base = t["rows"]["p1_t1"]["samples_per_s"]
    for r in t["rows"].values():
        lines.append(f"| {r['label']} | {r['batch_per_process']} | {r['timed_steps']} | {r['step_s'] * 1000:.0f} | "
                     f"{r['data_s'] * 1000:.0f} / {r['update_s'] * 1000:.0f} | {r['samples_per_s']:.0f} | "
                     f"{r['samples_per_s'] / base:.2f} | {r['wall_s']:.1f}"
                     + (" (a process hung in gloo's teardown after training: ended 60 s later)" if r.get("teardown_hang")
                        else "") + " |")
    ratios = t["ratios"]
    lines += ["", "Samples/s = processes x batch / step, the step being LeRobot's logged data_s + updt_s (the slowest "
              "rank's) averaged after the first logged window (warm-up); start-up, logging and checkpointing are "
              "only in the wall column. `OMP_NUM_THREADS` is set per process, so the first two rows compare 1 core "
              "with 2 cores; the last row is the fair comparison on this machine: both cores in one process. "
              f"2 processes against 1 process x 2 threads: **{ratios['p2_t1_vs_p1_t2']:.2f}x**; against 1 thread: "
              f"{ratios['p2_t1_vs_p1_t1']:.2f}x, {ratios['p2_t1_vs_p1_t1'] / 2:.0%} of twice the 1-thread rate.", "",
              "Why there is little to gain on 2 cores: with 2 cores a second process can at best double the "
              "1-thread rate, and a single process with 2 threads already uses both cores; data parallelism then "
              "adds a gradient all-reduce over gloo in every step and runs the loader and the history lookup "
              "once per process, while the cpu_state model is small (well under a million parameters), so each "
              "step is short and these fixed costs weigh. It pays on GPUs, where each process has its own device.",
              "", f"### 3. Evaluation (`cyclemanip eval`, {e['episodes']} episodes from seed {e['seed']}, "
              f"`--env.obs_type=state`, {e['threads']} torch thread) — measured", "",
              f"Checkpoint: {checkpoint_name(Path(e['checkpoint']))}"
              + (f", episodes cut at {e['episode_length']} steps" if e["episode_length"] else "") + ".", "",
              "| run | episodes | env steps | rollouts (s) | episodes/s | env steps/s | x first row | wall with "
              "start-up (s) | success (%) |", "|---|---|---|---|---|---|---|---|---|"]
    base = next(iter(e["rows"].values()))["episodes_per_s"]
    for r in e["rows"].values():
        lines.append(f"| {r['label']} | {r['episodes']} | {r['env_steps']} | {r['rollout_s']:.1f} | "
                     f"{r['episodes_per_s']:.2f} | {r['env_steps_per_s']:.0f} | {r['episodes_per_s'] / base:.2f} | "
                     f"{r['wall_s']:.1f} | {r['success_rate']:.0f} |")
    lines += ["", "Rollout seconds are LeRobot's `eval_s` (the rollouts and the videos it always renders, up to 10 "
              "episodes), without the start-up. A batch runs until its slowest episode ends.", ""]
    lines += projection_report(results["projected"], meas["rendered_generation"], meas.get("paper_policy_cpu"))
    (out / "scaling.md").write_text("\n".join(lines))


def projection_report(p: dict, rendered: dict, paper_cpu: dict | None) -> list[str]:
    pp, mi, a, gen, tr = p["paper_preset"], p["measured_inputs"], p["assumed"], p["generation"], p["training"]
    ref = mi["docs_render"]
    n = len(pp["tasks"])

    def hours(value: float | None) -> str:
        return f"{value:.1f} h (projected)" if value is not None else "needs `--gpu-samples-per-s`"

    lines = [f"### 4. The paper preset on {a['gpus']} GPUs — projected", "",
             f"Paper preset: {pp['demos']} demonstrations x {n} tasks ({pp['image_size']} px images, "
             f"{pp['n_points']}-point clouds), {pp['steps']:,} steps at batch {pp['batch_size']}.", "",
             "| input | value | |", "|---|---|---|",
             f"| c_frame: rendered generation in one process ({rendered['episodes']} {TASK} episode(s), this run) | "
             f"{rendered['s_per_frame'] * 1000:.1f} ms/frame, {rendered['s_per_episode']:.1f} s/episode | measured |"]
    if ref:
        lines.append(f"| c_frame from docs/benchmarks.json ({ref['episodes']} episodes with {ref['workers']} workers, "
                     f"{ref['date']}): wall x workers / frames | {ref['c_frame_s'] * 1000:.1f} ms/frame "
                     "| measured there |")
    lines += [f"| F: frames of the {n} datasets (expert lengths per task and N from docs/benchmarks.json + hold "
              f"frames) | {mi['frames_all_tasks']:,.0f} | measured lengths, summed |",
              f"| training, cpu_state policy, 1 process x 1 thread | {mi['cpu_state_samples_per_s_1_thread']:.0f} "
              "samples/s | measured |"]
    if paper_cpu:
        lines.append(f"| training, {paper_cpu['label']} (batch {paper_cpu['batch_per_process']}) | "
                     f"{paper_cpu['samples_per_s']:.2f} samples/s | measured |")
    lines += [f"| 2-process efficiency of training on this CPU (2-process rate / twice the 1-process rate) | "
              f"{mi['cpu_2_process_efficiency']:.2f} | measured (CPU; says nothing about GPUs) |",
              f"| r_gpu: training samples/s of one GPU on the paper policy | {a['gpu_samples_per_s'] or 'not given'} | "
              "**assumed** (`--gpu-samples-per-s`) |",
              f"| e: data-parallel efficiency on {a['gpus']} GPUs | {a['gpu_efficiency']:.2f} | **assumed** "
              "(`--gpu-efficiency`) |",
              f"| P: generation processes (shards) | {a['gen_processes']} | **assumed** (`--gen-processes`) |", "",
              "| output | formula | value |", "|---|---|---|",
              f"| generation of the {n} datasets, 1 process | c_frame x F | {gen['hours_1_process']:.1f} h "
              "(projected) |",
              f"| the same on P = {a['gen_processes']} processes | c_frame x F / P | {gen['hours_P_processes']:.1f} h "
              f"(projected; linear, where 2 state-only shards gave {mi['state_only_2_shard_speedup']:.2f}x here) |"]
    if ref:
        lines.append(f"| the same with c_frame from docs/benchmarks.json | c_frame x F / P | "
                     f"{gen['docs_hours_1_process']:.1f} h on 1 process, {gen['docs_hours_P_processes']:.1f} h on "
                     f"{a['gen_processes']} (projected) |")
    lines += [f"| training of the {n} tasks, global batch {tr['batch']} ({tr['batch_per_gpu']:g} per GPU) | "
              f"tasks x steps x B / (G x r_gpu x e) | {hours(tr['hours'])} |",
              f"| the same with batch {tr['batch']} per GPU ({a['gpus']}x the samples) | tasks x steps x G x B / "
              f"(G x r_gpu x e) | {hours(tr['hours_with_batch_per_gpu'])} |",
              f"| r_gpu at which that training takes 24 h | tasks x steps x B / (G x e x 86400 s) | "
              f"{tr['gpu_samples_per_s_for_24_h']:.0f} samples/s per GPU (projected) |"]
    if tr["cpu_1_thread_days"]:
        lines.append(f"| the training on one CPU thread instead | tasks x steps x B / r_cpu | "
                     f"{tr['cpu_1_thread_days']:,.0f} days (projected) |")
    lines += ["", f"Per task {tr['samples_per_task']:,} samples ({tr['steps']:,} x {tr['batch']}). The preset's "
              "batch is taken as the global batch, each of the G processes getting B / G (LeRobot's `--batch_size` is per "
              "process); keeping 128 per GPU is the second training row, with the learning-rate question the README "
              "raises. Evaluation is not projected: its cost on a GPU depends on the paper policy's inference there, "
              "which was not measured. Every row's command is in scaling.json.", ""]
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True,
                   help="folder for scaling.json, scaling.md (and the scratch folder work/)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: checks that every part runs")
    p.add_argument("--episodes", type=int, help="generation episodes per run (default 48; 4 with --quick)")
    p.add_argument("--train-steps", type=int, help="training steps per run (default 200; 12 with --quick)")
    p.add_argument("--batch-size", type=int, help="training batch per process (default 64, the cpu preset's; 16 "
                   "with --quick)")
    p.add_argument("--log-freq", type=int, help="lerobot-train --log_freq; its first window is the excluded warm-up "
                   "(default 20; 4 with --quick)")
    p.add_argument("--eval-policy", default=None, help="checkpoint to evaluate: a path, or `trained` for the 1-process "
                   f"run of part 2 (default: the shipped {SHIPPED.relative_to(REPO_ROOT)} if present, else `trained`)")
    p.add_argument("--eval-episodes", type=int, help="episodes per evaluation (default 8; 2 with --quick)")
    p.add_argument("--eval-batches", help="comma-separated batch sizes (default 1,2,4,8; 2 with --quick)")
    p.add_argument("--async-batches", help="batch sizes also run with async envs (default 2,4,8; 2 with --quick)")
    p.add_argument("--eval-episode-length", type=int, help="cut episodes at this many steps (default: the task's "
                   "limit; 40 with --quick)")
    p.add_argument("--eval-threads", type=int, default=1, help="torch threads of each evaluation (default 1)")
    p.add_argument("--render-episodes", type=int,
                   help="episodes of the rendered generation (default 2; 1 with --quick)")
    p.add_argument("--paper-train-steps", type=int, help="steps of the paper policy on CPU, the first one excluded as "
                   "warm-up; below 2 skips it (default 4; 2 with --quick)")
    p.add_argument("--paper-train-batch", type=int, help="its batch (default 4; 2 with --quick)")
    p.add_argument("--gpu-samples-per-s", type=float, default=None,
                   help="ASSUMED training samples/s of one GPU on the paper policy; no default: without it the "
                   "projection gives the formula and the rate needed for 24 h, not hours")
    p.add_argument("--gpu-efficiency", type=float, default=1.0,
                   help="ASSUMED data-parallel efficiency on 8 GPUs (default 1.0: linear)")
    p.add_argument("--gen-processes", type=int, default=GPUS,
                   help="ASSUMED generation processes (shards) for the projection (default 8)")
    p.add_argument("--keep-work", action="store_true", help="keep DIR/work (datasets, logs, checkpoints)")
    args = p.parse_args()
    q = args.quick
    episodes = args.episodes or (4 if q else 48)
    steps = args.train_steps or (12 if q else 200)
    batch = args.batch_size or (16 if q else 64)
    log_freq = args.log_freq or (4 if q else 20)
    eval_episodes = args.eval_episodes or (2 if q else 8)
    batches = [int(b) for b in (args.eval_batches or ("2" if q else "1,2,4,8")).split(",")]
    async_batches = [int(b) for b in (args.async_batches or ("2" if q else "2,4,8")).split(",") if int(b) > 1]
    episode_length = args.eval_episode_length or (40 if q else None)
    render_episodes = args.render_episodes or (1 if q else 2)
    paper_steps = (2 if q else 4) if args.paper_train_steps is None else args.paper_train_steps
    paper_batch = args.paper_train_batch or (2 if q else 4)
    if steps <= log_freq:
        raise SystemExit("error: --train-steps must exceed --log-freq (the first logged window is warm-up)")

    import mujoco
    import torch

    out = args.out.resolve()
    work = out / "work"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    results = {"machine": {"date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(), "platform": platform.platform(),
                           "python": platform.python_version(), "torch": torch.__version__,
                           "torch_threads": torch.get_num_threads(), "mujoco": mujoco.__version__,
                           "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
                           "load_average_start": list(os.getloadavg())},
               "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
               "measured": {}}
    meas = results["measured"]
    t0 = time.perf_counter()
    meas["generation"] = generation(work, episodes)
    meas["training"] = training(work, Path(meas["generation"]["dataset"]), steps, batch, log_freq)
    if args.eval_policy in (None, "trained"):
        ckpt = SHIPPED if args.eval_policy is None and (SHIPPED / "config.json").exists() else \
            Path(meas["training"]["rows"]["p1_t1"]["checkpoint"])
    else:
        ckpt = Path(args.eval_policy).resolve()
    meas["evaluation"] = evaluation(work, ckpt, eval_episodes, batches, async_batches, episode_length,
                                    args.eval_threads, seed=10_000)
    meas["rendered_generation"] = rendered_generation(work, render_episodes)
    meas["paper_policy_cpu"] = (paper_policy_training(work, Path(meas["rendered_generation"]["dataset"]), paper_steps,
                                                      paper_batch, stand_in=q) if paper_steps >= 2 else None)
    results["projected"] = projection(meas["training"]["rows"], meas["generation"]["rows"],
                                      meas["rendered_generation"], meas["paper_policy_cpu"], args.gpu_samples_per_s,
                                      args.gpu_efficiency, args.gen_processes)
    results["machine"]["load_average_end"] = list(os.getloadavg())
    results["total_s"] = time.perf_counter() - t0
    shown_args = ["DIR" if a == str(args.out) else ("--out=DIR" if a.startswith("--out=") else a) for a in sys.argv[1:]]
    command = " ".join(["python benchmarks/scaling_bench.py", *shown_args])
    write_report(out, results, command)
    if not args.keep_work:
        shutil.rmtree(work, ignore_errors=True)
    print(f"[scaling] wrote {out / 'scaling.md'} and {out / 'scaling.json'} in {results['total_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
