"""`cyclemanip stats --plot FILE.png`: a picture of a generated dataset's cycle labels.

Left: when each counted cycle happened in each episode (one row per episode, sorted by N), so a
missing, doubled or late cycle stands out. Right: episode length against the commanded count.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_cycle_statistics(record: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt

    episodes = sorted(record["episodes"], key=lambda e: (e["target_cycles"], e["episode_index"]))
    fig, (ax_t, ax_l) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    colours = plt.get_cmap("viridis")
    n_max = max(e["target_cycles"] for e in episodes)
    for row, e in enumerate(episodes):
        colour = colours(e["target_cycles"] / max(1, n_max))
        ax_t.plot([0, e["length"]], [row, row], color="0.85", lw=1)
        ax_t.scatter(e["cycle_steps"], [row] * len(e["cycle_steps"]), s=10, color=colour)
    ax_t.set_xlabel("control step (20 Hz)")
    ax_t.set_ylabel("episode (sorted by commanded N)")
    ax_t.set_title("counted cycles over time (grey: episode length)")
    ns = np.array([e["target_cycles"] for e in episodes])
    lengths = np.array([e["length"] for e in episodes])
    ax_l.scatter(ns, lengths, s=12)
    ax_l.set_xlabel("commanded cycles N")
    ax_l.set_ylabel("episode length (steps)")
    ax_l.set_title("length by N")
    fig.suptitle(f"{record['plan']['task']}: {len(episodes)} episodes")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
