"""Where a new rope lies before its first push: a random smooth curve at a random pose in the workspace.

Pure NumPy, shared by every rope scene whatever its engine.
"""

from __future__ import annotations

import numpy as np

from registry import Material

WORKSPACE_FILL = 0.3  # the rope's centre lies in the central 30% of the workspace


def rope_centreline(length: float, count: int, curvature: float, rng: np.random.Generator) -> np.ndarray:
    """[count, 2] equally spaced points along a smooth planar curve, centred at the origin.

    The curvature along the rope is a random mix of one and two half-waves with peak `curvature` (1/m).
    """
    s = np.linspace(0.0, length, count)
    phases = rng.uniform(0, 2 * np.pi, size=2)
    mix = rng.dirichlet([1.0, 1.0])
    kappa = curvature * (mix[0] * np.sin(np.pi * s / length + phases[0])
                         + mix[1] * np.sin(2 * np.pi * s / length + phases[1]))
    seg = length / (count - 1)
    heading = np.concatenate([[0.0], np.cumsum(kappa[1:-1] * seg)])
    steps = seg * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return xy - xy.mean(axis=0)


def laid_rope(material: Material, geometry: dict[str, float], count: int, rng: np.random.Generator) -> np.ndarray:
    """[count, 2] m: a rope of the sampled geometry's length and curvature, turned to a random angle and
    placed at a random centre in the middle of the workspace."""
    xy = rope_centreline(geometry["length"], count, geometry["curvature"], rng)
    angle = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    x0, x1, y0, y1 = material.interaction.workspace
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    half = WORKSPACE_FILL * np.array([x1 - x0, y1 - y0]) / 2
    return xy @ rot.T + centre + rng.uniform(-half, half)
