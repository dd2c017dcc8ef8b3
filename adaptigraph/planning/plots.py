"""Figures of planning: error against step and success against threshold (the paper's planning figure),
and one episode's executed pushes as an animation with the target drawn."""

from __future__ import annotations

import numpy as np

from adaptigraph.planning.control import PlannedEpisode, errors_by_step, success_rates
from registry import Task

LABELS = {"adapted": "adapted", "without_adaptation": "w/o adaptation", "true_phi": "true φ"}


def plot_summary(episodes: list[PlannedEpisode], task: Task, steps: int, path: str, title: str = "") -> None:
    """Left: median error after each push with the 25-75% band; right: success rate against threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = "m" if task.cost == "chamfer" else "m²"
    by_step = errors_by_step(episodes, steps)
    top = max(float(rows[:, 0].max()) for rows in by_step.values())
    thresholds = np.linspace(0.0, max(top, 2 * task.threshold), 200)
    rates = success_rates(episodes, thresholds)
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    for method, rows in by_step.items():
        q = np.percentile(rows, [25, 50, 75], axis=0)
        a.plot(q[1], label=LABELS.get(method, method))
        a.fill_between(range(len(q[1])), q[0], q[2], alpha=0.2)
        b.plot(thresholds, rates[method], label=LABELS.get(method, method))
    a.axhline(task.threshold, color="grey", ls=":", label="threshold")
    a.set_xlabel("pushes"), a.set_ylabel(f"{task.cost} to target ({unit})"), a.legend(fontsize=8)
    b.axvline(task.threshold, color="grey", ls=":")
    b.set_xlabel(f"threshold ({unit})"), b.set_ylabel("success rate"), b.set_ylim(-0.02, 1.02)
    fig.suptitle(title or f"{len(episodes)} episodes")
    fig.tight_layout(), fig.savefig(path, dpi=110), plt.close(fig)


def animate_episode(episode: PlannedEpisode, method: str, workspace: tuple[float, float, float, float],
                    path: str, fps: int = 2) -> None:
    """A GIF: the object (blue) after each executed push, the push drawn as an arrow, the target (grey)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    x0, x1, y0, y1 = workspace
    frames, actions, errors = episode.frames[method], episode.actions[method], episode.errors[method]
    fig, ax = plt.subplots(figsize=(4.8, 4.8 * (y1 - y0) / (x1 - x0) + 0.4))

    def draw(k: int):
        ax.clear()
        ax.set_xlim(x0, x1), ax.set_ylim(y0, y1), ax.set_aspect("equal")
        ax.scatter(episode.target[:, 0], episode.target[:, 1], s=8, c="0.7", label="target")
        ax.scatter(frames[k][:, 0], frames[k][:, 1], s=8, c="tab:blue", label="object")
        if k > 0:
            a = actions[k - 1]
            ax.annotate("", xy=a[2:], xytext=a[:2], arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.set_title(f"{LABELS.get(method, method)}: push {k}, error {errors[k]:.3g}", fontsize=9)
        ax.legend(loc="upper right", fontsize=7)

    FuncAnimation(fig, draw, frames=len(frames)).save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
