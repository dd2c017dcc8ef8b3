"""Box coordinates, the spec's box rule: a box's first 4 particles are its top corners, counter-clockwise
from above; `x` runs along corner 0 -> 1 and `y` along 1 -> 2, each divided by that side, so the corners
sit at (+-0.5, +-0.5). Plain arithmetic on the last two axes: numpy arrays and torch tensors alike."""

from __future__ import annotations


def box_axes(corners):
    """Centre [..., 2] of the rectangle through `corners` [..., 4, 2] (their mean) and its two sides as
    vectors [..., 2]: along corner 0 -> 1 (the mean of sides 0 -> 1 and 3 -> 2) and across, 1 -> 2 (the
    mean of 0 -> 3 and 1 -> 2)."""
    c0, c1, c2, c3 = (corners[..., k, :] for k in range(4))
    centre = (c0 + c1 + c2 + c3) / 4
    return centre, (c1 - c0 + c2 - c3) / 2, (c3 - c0 + c2 - c1) / 2


def box_point(corners, x, y):
    """[..., 2] the point at box coordinates (x, y) [...] of the box with these `corners` [..., 4, 2]."""
    centre, along, across = box_axes(corners)
    return centre + x[..., None] * along + y[..., None] * across
