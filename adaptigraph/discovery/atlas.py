"""Where the model fails: one-step residuals stratified, each group against the same group of the null.

The null is the same model's residuals on its own in-distribution test data. Per group: the mean
residual vector (a bias says "systematic"), the RMS, and the RMS ratio to the null with a bootstrap
interval over pushes (particles of one push are not independent). A group is named when the ratio's
lower bound clears `flag_ratio`, or when its bias is far beyond the null's.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from adaptigraph.discovery.compare import Residuals

# Strata: name -> (field, bin edges or None for booleans, labels)
STRATA = {
    "distance to tool": ("tool_distance", [0.0, 0.02, 0.05, 0.1, np.inf], ["< 2 cm", "2-5 cm", "5-10 cm", "> 10 cm"]),
    "phase": ("pushing", None, ["settling", "pushing"]),
    "particle speed": ("speed", [0.0, 0.002, 0.008, np.inf], ["< 2 mm/step", "2-8 mm/step", "> 8 mm/step"]),
    "position in object": ("radial", [0.0, 0.5, 0.8, 1.0 + 1e-9], ["core", "middle", "rim / ends"]),
    "push direction": ("direction", [-np.pi - 1e-9, -np.pi / 2, 0.0, np.pi / 2, np.pi + 1e-9],
                       ["towards -y", "towards +x", "towards +y", "towards -x"]),
    "workspace side": ("x", [-np.inf, 0.0, np.inf], ["x < 0", "x >= 0"]),
}


@dataclass
class Group:
    stratum: str
    label: str
    rows: int
    pushes: int
    bias: list[float]  # mean residual vector, m
    rms: float  # m
    null_rms: float  # m; NaN when the null has no such rows
    ratio: float
    interval: tuple[float, float]  # bootstrap 5-95% of the ratio over pushes
    bias_z: float  # |bias − null bias| over its bootstrap std
    flagged: bool

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def _members(res: Residuals, field: str, edges) -> list[np.ndarray]:
    values = getattr(res, field)
    if edges is None:
        return [~values.astype(bool), values.astype(bool)]
    return [(values >= lo) & (values < hi) for lo, hi in itertools.pairwise(edges)]


def _push_sums(res: Residuals, mask: np.ndarray, pushes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per push: count, sum of squared residual norms, sum of residual vectors, of the masked rows."""
    p = res.push[mask]
    count = np.bincount(p, minlength=pushes).astype(float)
    sq = np.bincount(p, weights=(res.residual[mask] ** 2).sum(axis=1), minlength=pushes)
    vec = np.stack([np.bincount(p, weights=res.residual[mask][:, d], minlength=pushes) for d in range(3)], axis=1)
    return count, sq, vec


def atlas(measured: Residuals, null: Residuals, flag_ratio: float = 1.25, flag_z: float = 4.0,
          bootstrap: int = 300, seed: int = 0) -> list[Group]:
    """Every stratum's groups, measured against the null."""
    rng = np.random.default_rng(seed)
    n_meas, n_null = int(measured.push.max()) + 1, int(null.push.max()) + 1
    draw_m = rng.integers(0, n_meas, size=(bootstrap, n_meas))
    draw_n = rng.integers(0, n_null, size=(bootstrap, n_null))
    groups = []
    for stratum, (field, edges, labels) in STRATA.items():
        for label, m_mask, n_mask in zip(labels, _members(measured, field, edges), _members(null, field, edges)):
            if not m_mask.any():
                continue
            cm, sm, vm = _push_sums(measured, m_mask, n_meas)
            cn, sn, vn = _push_sums(null, n_mask, n_null)
            rms = float(np.sqrt(sm.sum() / cm.sum()))
            bias = vm.sum(axis=0) / cm.sum()
            if cn.sum() > 0:
                null_rms = float(np.sqrt(sn.sum() / cn.sum()))
                with np.errstate(invalid="ignore", divide="ignore"):
                    boot_m = np.sqrt(sm[draw_m].sum(1) / cm[draw_m].sum(1))
                    boot_n = np.sqrt(sn[draw_n].sum(1) / cn[draw_n].sum(1))
                    ratios = boot_m / boot_n
                    bias_m = vm[draw_m].sum(1) / cm[draw_m].sum(1)[:, None]
                    bias_n = vn[draw_n].sum(1) / cn[draw_n].sum(1)[:, None]
                ratios = ratios[np.isfinite(ratios)]
                diff = bias - vn.sum(axis=0) / cn.sum()
                spread = np.nanstd(bias_m - bias_n, axis=0)
                z = float(np.linalg.norm(diff) / max(np.linalg.norm(spread), 1e-12))
                interval = (float(np.quantile(ratios, 0.05)), float(np.quantile(ratios, 0.95))) if len(ratios) \
                    else (float("nan"), float("nan"))
                ratio = rms / null_rms if null_rms > 0 else float("inf")
            else:
                null_rms, ratio, interval, z = float("nan"), float("nan"), (float("nan"), float("nan")), float("nan")
            flagged = bool((np.isfinite(interval[0]) and interval[0] > flag_ratio) or (np.isfinite(z) and z > flag_z))
            groups.append(Group(stratum, label, int(m_mask.sum()), int((cm > 0).sum()), bias.tolist(), rms,
                                null_rms, ratio, interval, z, flagged))
    return groups
