"""One record of rows that several `cyclemanip bench` folders produced (a run resumed across sessions, a task
retrained in a folder of its own): their results.json rows merged (a later folder's row replaces an earlier
one's for the same task and method) into a JSON file, and their success per commanded N in one figure.

    .venv/bin/python benchmarks/combine_bench_results.py BENCH [BENCH ...] --json docs/results_all_tasks.json \
        --plot docs/images/results_all_tasks/success_by_n.png

The JSON keeps each row as the bench wrote it plus `bench` (the folder it came from), so that the numbers in
docs/ outlive the scratch folders they were measured in.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gym_cyclemanip.tasks import TASKS  # noqa: E402


def merged_rows(benches: list[Path]) -> list[dict]:
    rows: dict[tuple[str, str], dict] = {}
    for bench in benches:
        path = bench / "results.json"
        if not path.exists():
            raise SystemExit(f"error: {path} does not exist (is {bench} a finished `cyclemanip bench --out` folder?)")
        for row in json.loads(path.read_text()):
            rows[(row["task"], row["method"])] = {**row, "bench": str(bench)}
    order = list(TASKS)
    return sorted(rows.values(), key=lambda r: (order.index(r["task"]) if r["task"] in order else 99, r["method"]))


def plot_success_by_n(rows: list[dict], out: Path) -> None:
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    cols = min(4, len(tasks))
    n_rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(n_rows, cols, figsize=(4.2 * cols, 3.2 * n_rows), squeeze=False)
    for ax in axes.flat[len(tasks):]:
        ax.set_axis_off()
    for ax, task in zip(axes.flat, tasks):
        for r in (r for r in rows if r["task"] == task):
            ns = sorted(int(n) for n in r["per_n"])
            ax.plot(ns, [r["per_n"][str(n)]["success_rate"] for n in ns], marker="o",
                    label=f"{r['method']} ({r['training_steps']} steps)")
        ax.set(title=task, xlabel="commanded cycles N", ylabel="success (%)", ylim=(-5, 105))
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("benches", nargs="+", type=Path, help="bench folders, earliest first")
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--plot", type=Path, required=True)
    args = ap.parse_args()
    rows = merged_rows(args.benches)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1))
    plot_success_by_n(rows, args.plot)
    for r in rows:
        print(f"{r['task']:22s} {r['method']:12s} {r['success_rate']:5.1f}% Cyc {r['cycle_deviation']:.2f} "
              f"({r['demonstrations']} demos, {r['training_steps']} steps, {r['bench']})")
    print(f"[combine] {args.json}, {args.plot}")


if __name__ == "__main__":
    main()
