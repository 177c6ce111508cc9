"""`cyclemanip bench` end to end: every task's dataset, then every (task, method) training with its validation and
evaluations, `parallel` at a time, then the report."""

from __future__ import annotations

import json
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

from lerobot_cyclemanip.bench.extrapolate import EXTRAPOLATE_DIR, run_extrapolation
from lerobot_cyclemanip.bench.presets import ALL_TASKS, COST_RANK, EVAL_ONLY, METHODS, PRESETS, Preset, method_flags
from lerobot_cyclemanip.bench.report import logged_params, plot, training_curve, write_results
from lerobot_cyclemanip.bench.steps import (
    Invocation,
    choose_ensemble_coeff,
    datasets_for,
    evaluate,
    evaluate_as_trained,
    record_time,
    select_action_latency_ms,
    train,
)


def measure_efficiency(out: Path, jobs: list[tuple[str, str]], ckpts: dict, roots: dict) -> dict:
    """Per method (on the first task that runs it): parameters, logged train step time, the training's peak
    memory and select_action latency. A rerun reuses a method's entry in efficiency.json while the checkpoint it
    was measured on is unchanged: the latency takes a child process per method, one after another (timed alone)."""
    saved = out / "efficiency.json"
    previous = json.loads(saved.read_text()) if saved.exists() else {}
    efficiency = {}
    for task, method in jobs:
        if method in efficiency:  # measured once per method, on the first task that runs it
            continue
        weights = ckpts[(task, method)] / "model.safetensors"
        measured_on = {"checkpoint": str(ckpts[(task, method)]), "checkpoint_mtime": weights.stat().st_mtime}
        if all(previous.get(method, {}).get(k) == v for k, v in measured_on.items()):
            efficiency[method] = previous[method]
            continue
        print(f"[bench] measuring {method}'s select_action latency", flush=True)
        log = out / "train" / task / f"{method}.log"
        curve = training_curve(log)[1:] or training_curve(log)
        mem_file = out / "train" / task / f"{method}.memory.json"
        efficiency[method] = {
            "params": logged_params(log),
            "train_step_s": sum(r.get("updt_s", 0) + r.get("data_s", 0) for r in curve) / max(len(curve), 1),
            "peak_rss_mb": json.loads(mem_file.read_text())["peak_rss_mb"] if mem_file.exists() else 0.0,
            "select_action_ms": select_action_latency_ms(ckpts[(task, method)], roots[task]), **measured_on}
    return efficiency


def earlier_results(out: Path, tasks: list[str], methods: list[str], preset: Preset) -> list[tuple[str, str]]:
    """The (task, method) pairs an earlier invocation finished in this folder and this one does not run: their
    final checkpoint and evaluation are there. The report keeps their rows, so that rerunning one task (or one
    method) in a folder does not drop the others' from results.json and results.md."""
    found = []
    for metrics in sorted(out.glob("eval/*/*/cycle_metrics.json")):
        task, method = metrics.parent.parent.name, metrics.parent.name
        if (task in tasks and method in methods) or task not in ALL_TASKS or method not in METHODS:
            continue
        steps = preset.for_task(task).steps
        final = out / "train" / task / method / "checkpoints" / f"{steps:06d}" / "pretrained_model"
        if preset.runs(task, method) and final.exists():
            found.append((task, method))
    # the paper's task order and the methods' order, as `--tasks all` and the method list give them
    return sorted(found, key=lambda j: (ALL_TASKS.index(j[0]), METHODS.index(j[1])))


# Where a task's datasets, trainings and evaluations live in a bench folder (out/<kind>/<task>).
TASK_FOLDERS = ("datasets", "train", "validation", "eval", "eval_as_trained")


def refuse_other_settings(out: Path, preset_name: str, preset: Preset) -> None:
    """Refuse a bench folder made with other settings than `preset`'s (nothing in it is touched).

    What datasets and trainings depend on must match; evaluation-only settings may differ (each evaluation
    records what it ran with). A change of the preset's `per_task` (one task's demonstrations, noise or steps)
    is accepted where that task has nothing in the folder yet, so one task's data can be changed without
    redoing the others: its old folders are moved aside first, and the refusal says which."""
    previous = out / "settings.json"
    if not previous.exists():
        return
    old = json.loads(previous.read_text())
    # a field added since that folder was made has its default there
    defaults = asdict(Preset(demos=0, steps=0, batch_size=0, eval_episodes=0))
    old_settings = {**defaults, **old["settings"]}

    def trained(s: dict) -> dict:  # what datasets and trainings depend on; per_task is checked task by task
        return {k: v for k, v in s.items() if k not in EVAL_ONLY and k != "per_task"}

    if (old["preset"], trained(old_settings)) != (preset_name, trained(asdict(preset))):
        raise SystemExit(f"error: {out} holds a bench with other settings (preset {old['preset']!r}); "
                         "use a new --out folder (nothing was changed)")
    before, now = old_settings["per_task"], preset.per_task
    changed = sorted(t for t in {*before, *now} if before.get(t) != now.get(t))
    found = {t: [str(p.relative_to(out)) for p in (*(out / kind / name for kind in TASK_FOLDERS
                                                     for name in (t, f"{t}.partial")),
                                                   *out.glob(f"{EXTRAPOLATE_DIR}/*/{t}")) if p.exists()]
             for t in changed}
    made = [t for t in changed if found[t]]
    if made:
        where = ", ".join(p for t in made for p in found[t])
        raise SystemExit(f"error: {out} holds {', '.join(made)} made with other per-task settings (the preset's "
                         f"per_task was {json.dumps({t: before.get(t, {}) for t in made})}, now "
                         f"{json.dumps({t: now.get(t, {}) for t in made})}); move {where} aside to redo "
                         f"{'it' if len(made) == 1 else 'them'} with these, or use a new --out folder "
                         "(nothing was changed)")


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
    refuse_other_settings(out, preset_name, preset)
    previous = out / "settings.json"
    previous.write_text(json.dumps(settings, indent=2))
    invocation = Invocation(out)  # from here on, this invocation's time counts even if it is cut off
    started = invocation.started
    roots = datasets_for(tasks, out, preset)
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
    # longest first (so that the last one to finish is a short one; a task's own steps count), over every
    # task's jobs together.
    order = sorted(jobs, key=lambda j: -COST_RANK.get(j[1], 0) * preset.for_task(j[0]).steps)
    with ThreadPoolExecutor(max_workers=max(1, preset.parallel)) as pool:
        ckpts = dict(zip(order, pool.map(train_and_evaluate, order), strict=True))
    earlier = earlier_results(out, tasks, methods, preset)
    for task, method in earlier:  # finished: train() only names the final checkpoint
        roots.setdefault(task, out / "datasets" / task)
        ckpts[(task, method)] = train(task, method, roots[task], out, preset, device)
    report_tasks = [*tasks, *dict.fromkeys(t for t, _ in earlier if t not in tasks)]
    report_methods = [*methods, *dict.fromkeys(m for _, m in earlier if m not in methods)]
    efficiency = measure_efficiency(out, [*jobs, *earlier], ckpts, roots)
    rows = write_results(out, report_tasks, report_methods, preset_name, preset, efficiency, invocation=invocation,
                         pairs={*jobs, *earlier})
    plot(out, report_tasks, report_methods, rows)
    invocation.finish()
    record_time(out, "run", started)
    print((out / "results.md").read_text())
    print(f"[bench] results in {out}/results.md, results.json, efficiency.md and plots/")
    if extrapolate:
        run_extrapolation(tasks, methods, out, preset, extrapolate, device)
        print(f"[bench] beyond the trained counts: {out / EXTRAPOLATE_DIR / extrapolate}/results.md")
    return rows
