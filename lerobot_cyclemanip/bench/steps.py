"""The bench's run, one step at a time: dataset -> train -> validate (choose the chunk execution) -> evaluate.

Each step is the real CLI (`cyclemanip generate`, `lerobot-train`, `cyclemanip eval`) in a child process, and
reuses what a finished earlier run left in the bench folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from lerobot_cyclemanip.bench.presets import Preset, method_flags

BIN = Path(sys.executable).parent


TIMELINE = "timeline.jsonl"  # in the bench folder: one line per child process the bench ran, with its wall time
_TIMELINE_LOCK = threading.Lock()  # parallel trainings append from their own threads


def record_time(root: Path, step: str, started: float, code: int = 0) -> None:
    """Append one step's wall time (`step`: its log's path in the bench folder, or "run" for a whole
    `cyclemanip bench` invocation) to the bench folder's timeline, so that a run's cost adds up over resumes."""
    entry = {"step": step, "start": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)),
             "seconds": round(time.time() - started, 1), "exit": code}
    if Invocation.active is not None and step != "run":  # a beat first: a kill right after the step loses nothing
        Invocation.active.beat()
    with _TIMELINE_LOCK, (root / TIMELINE).open("a") as f:
        f.write(json.dumps(entry) + "\n")


INVOCATIONS = "invocations"  # in the bench folder: one file per `cyclemanip bench` invocation, its wall time so far
HEARTBEAT_S = 10.0


class Invocation:
    """The wall time of one `cyclemanip bench` invocation, kept on disk while it runs (invocations/<start>.json,
    rewritten every HEARTBEAT_S seconds), so that a run cut off (a session's end, a killed shell) still adds
    its time, up to its last beat, to the folder's cost: the timeline's "run" entry is written only at the end.
    Every finished step beats too (record_time)."""

    active: Invocation | None = None  # the one running in this process

    def __init__(self, root: Path):
        self.started = time.time()
        (root / INVOCATIONS).mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(self.started))
        self.path = root / INVOCATIONS / f"{stamp}-{os.getpid()}.json"
        self._stop = threading.Event()
        self._lock = threading.Lock()  # the beat thread and the steps' threads write the same file
        self._write(finished=False)
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self._thread.start()
        Invocation.active = self

    def beat(self) -> None:
        self._write(finished=False)

    def _write(self, finished: bool) -> None:
        entry = {"start": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started)),
                 "seconds": round(time.time() - self.started, 1), "finished": finished}
        with self._lock:
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(entry))
            tmp.replace(self.path)  # a kill mid-write leaves the previous beat, never half a file

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            self.beat()

    def seconds(self) -> float:
        return time.time() - self.started

    def finish(self) -> None:
        self._stop.set()
        self._thread.join()
        self._write(finished=True)
        Invocation.active = None


def _record(log: Path, started: float, code: int) -> None:
    # every step logs under its bench folder, the one holding settings.json
    root = next((p for p in log.parents if (p / "settings.json").exists()), None)
    if root is not None:  # None: a step run by hand outside a bench folder
        record_time(root, str(log.relative_to(root).with_suffix("")), started, code)


def _run(cmd: list[str], log: Path, threads: int | None = None) -> None:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if threads:  # torch and BLAS read these at start-up: two trainings side by side, one core each
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    log.parent.mkdir(parents=True, exist_ok=True)
    started = time.time()
    with log.open("a") as f:
        f.write(f"\n$ {' '.join(cmd)}\n")
        f.flush()
        code = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    _record(log, started, code)
    if code != 0:
        tail = "\n".join(log.read_text().splitlines()[-25:])
        raise RuntimeError(f"{cmd[0]} failed (exit {code}); log: {log}\n{tail}")


def datasets_for(tasks: list[str], out: Path, preset: Preset) -> dict[str, Path]:
    """Each task's dataset in out/datasets/<task>, generating those not there yet in one `cyclemanip generate`
    per data plan (its start-up, mostly imports, is paid once instead of once per task; a task with its own
    demonstrations or noise in the preset's per_task gets its own). A dataset is there once complete:
    generate writes to <task>.partial/ and renames it at the end."""
    roots = {task: out / "datasets" / task for task in tasks}
    missing = [task for task in tasks if not (roots[task] / "meta" / "info.json").exists()]
    groups: dict[tuple, list[str]] = {}
    for task in missing:
        p = preset.for_task(task)
        groups.setdefault((p.demos, p.noise, p.noise_fraction), []).append(task)
    for group in groups.values():
        _generate(group, out, preset.for_task(group[0]), roots)
    return roots


def _generate(missing: list[str], out: Path, preset: Preset, roots: dict[str, Path]) -> None:
    for task in missing:
        print(f"[bench] generating {preset.demos} demonstrations of {task}", flush=True)
    # one task: datasets/<task>.log as before; several: datasets/generate.log (one timeline entry for them)
    several = len(missing) > 1
    cmd = [str(BIN / "cyclemanip"), "generate", "--task", ",".join(missing), "--episodes", str(preset.demos),
           "--cycles", "1-8", "--root", str(out / "datasets" if several else roots[missing[0]]),
           "--repo-id", "local/bench" if several else f"local/bench_{missing[0]}", "--image-size",
           str(preset.image_size), "--n-points", str(preset.n_points), "--overwrite"]
    if preset.state_only:
        cmd.append("--state-only")
    if preset.cloud_only:
        cmd.append("--cloud-only")
    if preset.depth_noise:
        cmd.append("--depth-noise")
    if preset.robot_margin != 0.01:
        cmd += ["--cloud-robot-margin", str(preset.robot_margin)]
    if preset.noise > 0:
        cmd += ["--noise", str(preset.noise), "--noise-fraction", str(preset.noise_fraction)]
    _run(cmd, out / "datasets" / f"{'generate' if several else missing[0]}.log")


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
    preset = preset.for_task(task)  # a task's own steps (per_task)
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
        # The saved config names the folders the run started in; a bench folder copied or moved since (one
        # preset's run carried on in another's folder, as cpu_cloud_28k does) must write here and read its data.
        args = [f"--config_path={last / 'train_config.json'}", "--resume=true", f"--steps={preset.steps}",
                f"--output_dir={run_dir}", f"--dataset.root={root}"]
    else:
        shutil.rmtree(run_dir, ignore_errors=True)  # a run without any checkpoint has nothing to keep
        print(f"[bench] training {method} on {task} for {preset.steps} steps", flush=True)
        args = [*method_flags(method, preset), f"--dataset.repo_id=local/bench_{task}", f"--dataset.root={root}",
                f"--output_dir={run_dir}", f"--steps={preset.steps}", f"--batch_size={preset.batch_size}",
                f"--save_freq={min(preset.save_freq, preset.steps)}", f"--log_freq={max(1, preset.steps // 50)}",
                "--num_workers=0", "--policy.push_to_hub=false", f"--policy.device={device}", f"--seed={preset.train_seed}"]
    _run([sys.executable, *memory, *args], log, preset.threads)
    return final


def trained_ensemble_coeff(ckpt: Path) -> float | None:
    """The temporal-ensembling coefficient a checkpoint executes with (None: it runs chunks open loop)."""
    return json.loads((ckpt / "config.json").read_text()).get("temporal_ensemble_coeff")


def eval_run(task: str, ckpt: Path, ev: Path, log: Path, preset: Preset, episodes: int, seed: int,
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
    if preset.depth_noise:
        flags.append("--env.depth_noise=true")
    if preset.robot_margin != 0.01:
        flags.append(f"--env.cloud_robot_margin={preset.robot_margin}")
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
        m = eval_run(task, ckpt, folder / f"coeff_{c:g}", out / "validation" / task / f"{method}.log", preset,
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
    eval_run(task, ckpt, ev, out / "eval" / task / f"{method}.log", preset, preset.eval_episodes, 1000, coeff,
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
    eval_run(task, ckpt, ev, out / "eval_as_trained" / task / f"{method}.log", preset, preset.eval_episodes, 1000,
              trained, device, f"evaluating {method} on {task} as trained")
    return ev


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
