"""Random interactions: straight pushes that start clear of the object and pass through it."""

from __future__ import annotations

import numpy as np

from registry import Material

MARCH_STEP = 0.002  # m, resolution of the search for a clear start point
OVERSHOOT = 0.02  # m, a push continues at least this far past the point it aims at
ATTEMPTS = 200


def sample_push_through(positions: np.ndarray, material: Material, rng: np.random.Generator) -> np.ndarray:
    """A push [x0, y0, x1, y1] in m aimed at a random object particle.

    The start lies at least `start_clearance` from every particle centre plus the tool radius
    (so the tool surface starts that far away); the length is drawn from `push_length` and always
    carries the tool `OVERSHOOT` past the aimed-at particle; both ends stay in the workspace.
    """
    interaction, tool = material.interaction, material.tool
    xy = np.asarray(positions, float)[:, :2]
    lo, hi = interaction.push_length
    clear = interaction.start_clearance + tool.radius
    x0, x1, y0, y1 = interaction.workspace
    margin = tool.radius
    march = np.arange(0.0, hi, MARCH_STEP)
    for _ in range(ATTEMPTS):
        target = xy[rng.integers(len(xy))]
        angle = rng.uniform(0.0, 2.0 * np.pi)
        direction = np.array([np.cos(angle), np.sin(angle)])
        ray = target - march[:, None] * direction
        gaps = np.min(np.linalg.norm(ray[:, None, :] - xy[None], axis=2), axis=1)
        free = np.flatnonzero(gaps >= clear)
        if len(free) == 0:
            continue
        back = march[free[0]]
        shortest = max(lo, back + OVERSHOOT)
        if shortest > hi:
            continue
        start = target - back * direction
        end = start + rng.uniform(shortest, hi) * direction
        ends = np.stack([start, end])
        if np.all((ends[:, 0] >= x0 + margin) & (ends[:, 0] <= x1 - margin)
                  & (ends[:, 1] >= y0 + margin) & (ends[:, 1] <= y1 - margin)):
            return np.concatenate([start, end])
    raise RuntimeError(f"no valid push found in {ATTEMPTS} attempts; is the object outside the workspace?")
