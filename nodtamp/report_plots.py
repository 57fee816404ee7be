"""The PNG figures of ``nodtamp report`` (matplotlib, Agg backend): success against depth noise,
planning time against trajectory length, and the TableClearHard compatibility heatmap."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_heatmap", "plot_noise", "plot_time"]


def plot_noise(noise: dict[str, dict[float, tuple[int, int]]], path: Path) -> None:
    """Success rate against depth noise sigma (cm), a line per task: ``noise`` maps task -> sigma ->
    (successes, trials)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 3.2))
    for task, by_sigma in noise.items():
        xs = sorted(by_sigma)
        name = Path(task).stem if task.endswith(".pddl") else task
        ax.plot(xs, [by_sigma[x][0] / by_sigma[x][1] for x in xs], "o-", label=name)
    ax.set_xlabel("depth noise sigma (cm)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("ours vs depth noise")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_time(rows: list[dict[str, Any]], path: Path) -> None:
    """Planning time (s) against the adapted trajectory poses of each trial line, a colour per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for task in sorted({r["task"] for r in rows}):
        pts = [(r["trajectory_poses"], r["timings"].get("planning_total")) for r in rows if r["task"] == task]
        pts = [p for p in pts if p[0] > 0 and p[1] is not None]  # a trial that raised has no plan
        if pts:
            x, y = zip(*pts, strict=True)
            ax.scatter(x, y, s=12, label=task)
    ax.set_xlabel("adapted trajectory poses (all skills)")
    ax.set_ylabel("planning time (s)")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_heatmap(table: dict[str, Any], path: Path) -> None:
    """The compatibility table (``report_stats.heatmap_table``) as a heatmap with its values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    C = np.asarray(table["costs"], dtype=float)
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    im = ax.imshow(C, cmap="viridis_r")
    ax.set_xticks(range(len(table["cols"])), table["cols"], rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(table["rows"])), table["rows"], fontsize=7)
    for i in range(C.shape[0]):
        for j in range(C.shape[1]):
            ax.text(j, i, f"{C[i, j]:.2f}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(im, ax=ax, label="||z_eff - z_pre||")
    ax.set_title("grasp compatibility (feature distance)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
