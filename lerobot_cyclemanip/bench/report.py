"""The bench's report: results.md / .json, efficiency.md / .json and the plots, from what the run left on disk."""

from __future__ import annotations

import json
import re
from pathlib import Path

from lerobot_cyclemanip.bench.presets import USES_LANGUAGE, Preset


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


def logged_params(log: Path) -> int | None:
    m = re.findall(r"num_learnable_params=(\d+)", log.read_text()) if log.exists() else []
    return int(m[0]) if m else None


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
        return ("noisy-depth " if preset.depth_noise else "") + "point cloud + joints" + (" + ee-pose history" if method in (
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


def paper_table(rows: list[dict], tasks: list[str], methods: list[str]) -> list[str]:
    """Suc (%) / Cyc with tasks as columns and methods as rows and an average over the tasks: the layout of the
    paper's Table 1. A method that runs on only some tasks averages those and says how many."""
    lines = ["| method | " + " | ".join(tasks) + " | average |", "|---|" + "---|" * (len(tasks) + 1)]
    for method in methods:
        by = {r["task"]: r for r in rows if r["method"] == method}
        if not by:
            continue
        cells = [f"{by[t]['success_rate']:.1f} / {by[t]['cycle_deviation']:.2f}" if t in by else "-" for t in tasks]
        mean = lambda key: sum(r[key] for r in by.values()) / len(by)  # noqa: E731
        average = f"{mean('success_rate'):.1f} / {mean('cycle_deviation'):.2f}" + (
            f" ({len(by)} of {len(tasks)} tasks)" if len(by) < len(tasks) else "")
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {average} |")
    return lines


def run_cost(out: Path, invocation=None) -> dict:
    """What the bench folder's work cost: the wall seconds of every `cyclemanip bench` invocation of the folder
    (steps.Invocation's files, a cut-off one up to its last beat; `invocation`, the one still running, up to now;
    and the timeline's "run" entries of invocations from before those files), and from its timeline
    (steps.TIMELINE) the summed wall seconds of each kind of step (datasets, train, validation, eval,
    eval_as_trained, extrapolate). Parallel steps overlap, so the kinds add up to more than the wall time."""
    from lerobot_cyclemanip.bench.steps import INVOCATIONS, TIMELINE

    path = out / TIMELINE
    entries = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
    runs, cut = [], 0
    for f in sorted((out / INVOCATIONS).glob("*.json")):
        beat = json.loads(f.read_text())
        current = invocation is not None and f == invocation.path
        runs.append({"start": beat["start"], "seconds": invocation.seconds() if current else beat["seconds"]})
        cut += not (current or beat["finished"])
    known = {r["start"] for r in runs}
    runs += [e for e in entries if e["step"] == "run" and e["start"] not in known]  # older folders
    steps: dict[str, float] = {}
    for e in entries:
        if e["step"] != "run":
            kind = e["step"].split("/", 1)[0]
            steps[kind] = steps.get(kind, 0.0) + e["seconds"]
    starts = [r["start"] for r in runs] + [e["start"] for e in entries]
    return {"wall_s": sum(r["seconds"] for r in runs), "invocations": len(runs), "cut_off": cut, "step_s": steps,
            "first_start": min(starts) if starts else None}


def _cost_lines(cost: dict) -> list[str]:
    if not cost["step_s"]:
        return []
    hours = lambda s: f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"  # noqa: E731
    kinds = ", ".join(f"{kind} {seconds / 60:.0f} min" for kind, seconds in cost["step_s"].items())
    from lerobot_cyclemanip.bench.steps import HEARTBEAT_S

    cut = (f", {cost['cut_off']} of them cut off before the end (counted up to their last beat, within "
           f"{HEARTBEAT_S:g} s; a training cut off resumes from its last checkpoint, so the steps it redid are in this time)"
           if cost.get("cut_off") else "")
    return ["", f"What this folder's run cost: **{hours(cost['wall_s'])}** of wall time over {cost['invocations']} "
            f"`cyclemanip bench` invocation(s) from {cost['first_start']}{cut}; the steps' own wall times, summed "
            f"per kind (steps run side by side overlap): {kinds}. Per step: timeline.jsonl; per invocation: "
            f"invocations/."]


def _share(preset: Preset, tasks: list[str]) -> str:
    own = preset.describe("noise_fraction", tasks)
    return own if "(" in own else f"{preset.noise_fraction:.0%}"


def write_results(out: Path, tasks: list[str], methods: list[str], preset_name: str, preset: Preset,
                  efficiency: dict, invocation=None, pairs: set[tuple[str, str]] | None = None) -> list[dict]:
    """results.json / results.md / efficiency.md of the (task, method) pairs in `pairs` (default: every pair of
    `tasks` x `methods` the preset runs), rows in task-then-method order."""
    rows = []
    for task in tasks:
        for method in methods:
            if not preset.runs(task, method) or (pairs is not None and (task, method) not in pairs):
                continue
            own = preset.for_task(task)  # the task's own data and steps (per_task)
            ev = out / "eval" / task / method
            m = json.loads((ev / "cycle_metrics.json").read_text())
            execution = ev / "execution.json"
            choice = out / "validation" / task / method / "choice.json"
            rows.append({"task": task, "method": method, "success_rate": m["overall"]["success_rate"],
                         "cycle_deviation": m["overall"]["cycle_deviation"],
                         "exact_count_rate": m["overall"]["exact_count_rate"], "episodes": m["overall"]["episodes"],
                         "seeds": [min(m["seeds"]), max(m["seeds"])], "training_steps": own.steps,
                         "demonstrations": own.demos, "uses_instruction": USES_LANGUAGE[method],
                         "per_n": m["per_n"], "failures": m["failures"], "outcomes": outcome_counts(ev),
                         "preset": preset_name, "obs": _obs_description(method, preset),
                         "head": _head(method, preset),
                         "temporal_ensemble_coeff": json.loads(execution.read_text())["temporal_ensemble_coeff"]
                         if execution.exists() else None,
                         "validation": json.loads(choice.read_text()) if choice.exists() else None})
            rows[-1]["as_trained"] = _as_trained(out, task, method, rows[-1])
    (out / "results.json").write_text(json.dumps(rows, indent=2))
    noise = {own.noise for own in map(preset.for_task, tasks)}
    data = (f"{preset.describe('demos', tasks)} demonstrations per task (N = 1..8 evenly"
            + (f"; {_share(preset, tasks)} of them noise-injected, sigma {preset.describe('noise', tasks)} rad"
               if noise != {0.0} else "")
            + ("; state only: no rendering, the policies see the simulator's object state" if preset.state_only
               else "; cloud only: the policies see the head camera's point cloud, no object state"
               if preset.cloud_only else "")
            + ("; the depth is a real camera's (noise, missing pixels, calibration error) in the datasets and "
               "the evaluations" if preset.depth_noise else "") + ")")
    lines = [f"# cyclemanip bench, preset `{preset_name}`", "",
             f"{data}, {preset.describe('steps', tasks)} training steps at batch "
             f"{preset.batch_size} for every method, {preset.eval_episodes} evaluation episodes per task and method "
             "(seeds 1000.., N = 1 + seed mod 8). Suc = episodes with exactly N cycles and the end condition met; "
             "Cyc = mean |counted - N|. Settings: settings.json.", "",
             "Suc (%) / Cyc, tasks as columns (the paper's Table 1 layout):", "",
             *paper_table(rows, tasks, methods), "",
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
    cost = run_cost(out, invocation)
    lines += _cost_lines(cost)
    (out / "results.md").write_text("\n".join(lines) + "\n")
    (out / "cost.json").write_text(json.dumps(cost, indent=2))

    base = efficiency.get("diffusion")
    eff = ["# Efficiency, measured on this folder's checkpoints (a rerun keeps an unchanged checkpoint's numbers)", "",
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
    cols = min(4, len(tasks))  # eight tasks read as two rows of four
    rows_n = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(5 * cols, 3.5 * rows_n), squeeze=False)
    for ax in axes.flat[len(tasks):]:
        ax.set_axis_off()
    for ax, task in zip(axes.flat[:len(tasks)], tasks, strict=True):
        for r in (r for r in rows if r["task"] == task):
            ns = sorted(int(n) for n in r["per_n"])
            ax.plot(ns, [r["per_n"][str(n)]["success_rate"] for n in ns], marker="o", label=r["method"])
        ax.set(title=task, xlabel="commanded cycles N", ylabel="success (%)", ylim=(-5, 105))
    axes.flat[0].legend(fontsize=7)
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
            # commanded 1..8, or more for a task with a fixed count (morse tapping's SOS is always 9 taps)
            hi = max([8, *(int(r["target_cycles"]) for r in reps)])
            conf = np.zeros((hi + 4, hi))
            for r in reps:
                conf[min(int(r["counted_cycles"]), hi + 3), int(r["target_cycles"]) - 1] += 1
            axes[i][j].imshow(conf, origin="lower", cmap="Blues", aspect="auto", extent=(0.5, hi + 0.5, -0.5, hi + 3.5))
            axes[i][j].plot([1, hi], [1, hi], "r:", lw=0.8)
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
