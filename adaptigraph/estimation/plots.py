"""Figures of one estimation, as in the paper's Fig. 7: the search trajectory and the error landscape."""

from __future__ import annotations

import numpy as np

from adaptigraph.estimation.search import Estimate


def plot_estimate(estimate: Estimate, names: list[str], path: str, truth: np.ndarray | None = None,
                  cost: str = "chamfer") -> None:
    """Left: each trial's φ (colour: cost) and the best so far. Right: cost over φ (1-D) or a heat map (2-D).

    truth: [P] normalized true φ, drawn when known. cost: the distance the costs are in (chamfer, m;
    corner_mse, m²), for the axis unit.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scale, unit = (1e6, "mm²") if cost == "corner_mse" else (1e3, "mm")
    x = np.array([t[0] for t in estimate.trials])
    c = np.array([t[1] for t in estimate.trials])
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    left.scatter(np.arange(len(c)), x[:, 0], c=c * scale, cmap="viridis_r", s=14)
    best = np.minimum.accumulate(c)
    left.plot(np.arange(len(c)), x[[int(np.flatnonzero(c == b)[0]) for b in best], 0], color="k", lw=1,
              label="best so far")
    if truth is not None:
        left.axhline(truth[0], color="tab:red", ls="--", label="true")
    left.set_xlabel("trial"), left.set_ylabel(f"normalized {names[0]}"), left.legend(fontsize=8)
    left.set_title("optimization trajectory")
    grid, land = estimate.grid, estimate.grid_costs
    if grid is not None and grid.shape[1] == 1:
        right.plot(grid[:, 0], land * scale, color="tab:blue")
        right.axvline(estimate.phi[0], color="k", lw=1, label="estimate")
        right.axvspan(estimate.mean[0] - estimate.std[0], estimate.mean[0] + estimate.std[0], alpha=0.15,
                      label="belief mean ± std")
        if truth is not None:
            right.axvline(truth[0], color="tab:red", ls="--", label="true")
        right.set_xlabel(f"normalized {names[0]}"), right.set_ylabel(f"mean cost ({unit})"), right.legend(fontsize=8)
    elif grid is not None:
        n = int(round(np.sqrt(len(grid))))
        half = (grid[:, 0].max() - grid[:, 0].min()) / max(n - 1, 1) / 2  # each cell centred on its grid point
        image = right.imshow(land.reshape(n, n).T * scale, origin="lower", cmap="viridis_r", aspect="auto",
                             extent=[grid[:, 0].min() - half, grid[:, 0].max() + half,
                                     grid[:, 1].min() - half, grid[:, 1].max() + half])
        fig.colorbar(image, ax=right, label=f"mean cost ({unit})")
        right.scatter(x[:, 0], x[:, 1], s=6, c="w", edgecolors="k", linewidths=0.3, label="trials")
        right.plot(*estimate.phi[:2], "k+", ms=10, label="estimate")
        if truth is not None:
            right.plot(*truth[:2], "x", color="tab:red", ms=8, label="true")
        right.set_xlabel(f"normalized {names[0]}"), right.set_ylabel(f"normalized {names[1]}"), right.legend(fontsize=8)
    right.set_title("error landscape")
    fig.tight_layout(), fig.savefig(path, dpi=110), plt.close(fig)
