"""The PNG figures of ``nodtamp report`` (matplotlib, Agg backend): success against depth noise,
planning time against trajectory length, success per task and method, and the TableClearHard
compatibility heatmap."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_heatmap", "plot_noise", "plot_success", "plot_time"]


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


def plot_success(
    cells: dict[str, dict[str, tuple[float, float, float]]], paper: dict[str, float | None], path: Path
) -> None:
    """Grouped bars of success rate per task (groups) and method (bars), each with its 95 % interval as an
    error bar; ``cells`` maps task -> method -> (rate, lo, hi); ``paper``: task -> the paper's NOD-TAMP
    figure, drawn as a black tick over the group (None: none)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(cells)
    methods = list(dict.fromkeys(m for t in tasks for m in cells[t]))
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.4 * len(tasks)), 3.9))
    for j, m in enumerate(methods):
        xs = [i + (j - (len(methods) - 1) / 2) * width for i, t in enumerate(tasks) if m in cells[t]]
        vals = [cells[t][m] for t in tasks if m in cells[t]]
        rates = [v[0] for v in vals]
        err = [[v[0] - v[1] for v in vals], [v[2] - v[0] for v in vals]]
        ax.bar(xs, rates, width * 0.9, yerr=err, capsize=2, label=m, error_kw={"lw": 0.7})
    for i, t in enumerate(tasks):
        if paper.get(t) is not None:
            ax.hlines(paper[t], i - 0.42, i + 0.42, colors="k", lw=1.2, label="paper" if i == 0 else None)
    ax.set_xticks(range(len(tasks)), tasks, fontsize=7)
    ax.set_ylim(0, 1.08)
    ax.set_ylabel("success rate (95 % CI)")
    ax.legend(fontsize=6, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
