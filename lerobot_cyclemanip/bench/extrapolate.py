"""`cyclemanip bench --extrapolate 9-12`: the trained policies at commanded counts beyond the trained range."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_cyclemanip.bench.presets import Preset
from lerobot_cyclemanip.bench.report import OUTCOMES, outcome_counts
from lerobot_cyclemanip.bench.steps import eval_run, trained_ensemble_coeff

EXTRAPOLATE_DIR = "extrapolate"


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
            steps = preset.for_task(task).steps
            ckpt = out / "train" / task / method / "checkpoints" / f"{steps:06d}" / "pretrained_model"
            record = out / "eval" / task / method / "execution.json"
            coeff = (json.loads(record.read_text())["temporal_ensemble_coeff"] if record.exists()
                     else trained_ensemble_coeff(ckpt))
            ev = folder / task / method
            m = eval_run(task, ckpt, ev, folder / task / f"{method}.log", preset, preset.extrapolate_episodes, 1000,
                          coeff, device, f"extrapolating {method} on {task}", cycles)
            outcomes = outcome_counts(ev)
            rows.append({"task": task, "method": method, "cycles": [lo, hi], "temporal_ensemble_coeff": coeff,
                         "success_rate": m["overall"]["success_rate"], "cycle_deviation": m["overall"]["cycle_deviation"],
                         "episodes": m["overall"]["episodes"], "per_n": m["per_n"], "outcomes": outcomes})
    (folder / "results.json").write_text(json.dumps(rows, indent=2))
    ns = list(range(lo, hi + 1))
    lines = [f"# Commanded counts beyond the trained range: N = {lo}..{hi}", "",
             f"Policies trained on N = 1..8 ({preset.describe('steps', tasks)} steps), evaluated at N = {lo}..{hi} on "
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
