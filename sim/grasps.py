"""Random grasps: the gripper closes on a point of the object's outline, lifts it and drags it."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from registry import Material

ATTEMPTS = 200


def sample_grasp_drag(positions: np.ndarray, material: Material, rng: np.random.Generator) -> np.ndarray:
    """A grasp [x0, y0, x1, y1, lift] in m: close on (x0, y0), lift by `lift`, drag to (x1, y1).

    The grasp point is a particle on the convex hull of the object seen from above (an edge or a corner
    of the cloth, wherever its particles lie); the lift is drawn from the registry's `lift`, the drag's
    length from `push_length` and its direction uniformly; both ends lie in the workspace.
    """
    interaction = material.interaction
    xy = np.asarray(positions, float)[:, :2]
    hull = ConvexHull(xy).vertices
    lo, hi = interaction.push_length
    x0, x1, y0, y1 = interaction.workspace
    for _ in range(ATTEMPTS):
        start = xy[hull[rng.integers(len(hull))]]
        angle = rng.uniform(0.0, 2.0 * np.pi)
        end = start + rng.uniform(lo, hi) * np.array([np.cos(angle), np.sin(angle)])
        lift = rng.uniform(*interaction.lift)
        if x0 <= end[0] <= x1 and y0 <= end[1] <= y1 and x0 <= start[0] <= x1 and y0 <= start[1] <= y1:
            return np.array([start[0], start[1], end[0], end[1], lift])
    raise RuntimeError(f"no valid grasp found in {ATTEMPTS} attempts; is the object outside the workspace?")
