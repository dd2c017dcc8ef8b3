"""Point-set operations shared by simulators and models: farthest-point sampling, ordering, resampling and
smoothing of sampled curves."""

from __future__ import annotations

import numpy as np

# generalized cross-validation's degrees of freedom counted 1.4 times (Kim and Gu 2004): plain GCV
# undersmoothed noisy rope samples now and then, their length 10% too long (measured on 2 mm noise)
GCV_GAMMA = 1.4
DISTINCT = 1e-9  # m: consecutive curve points closer than this are one point


def farthest_point_indices(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of `count` points chosen by farthest-point sampling, deterministic.

    Starts from the point farthest from the centroid, then repeatedly adds the point
    farthest from those chosen so far (ties: lowest index).

    Args:
        points: [N, D] coordinates.
        count: how many to keep, 1 <= count; all N are returned (in FPS order) if count >= N.
    Returns:
        [min(count, N)] int64 indices, in the order they were chosen.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0 or count < 1:
        raise ValueError(f"farthest-point sampling needs points and count >= 1, got N={n}, count={count}")
    count = min(count, n)
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    nearest = np.linalg.norm(points - points[chosen[0]], axis=1)
    for k in range(1, count):
        chosen[k] = int(np.argmax(nearest))
        nearest = np.minimum(nearest, np.linalg.norm(points - points[chosen[k]], axis=1))
    return chosen


def order_chain(points: np.ndarray) -> np.ndarray:
    """Indices that order an unordered sample of a curve (a rope's centreline) from one end to the other.

    The longest path of the Euclidean minimum spanning tree gives the curve's two ends and its course;
    points off that path are placed by the nearest path point (then by distance along the path).

    Args:
        points: [N, D] points sampled along one open curve, N >= 2, in any order.
    Returns:
        [N] int64 permutation of range(N).
    """
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree, shortest_path
    from scipy.spatial.distance import pdist, squareform

    points = np.asarray(points, np.float64)
    n = len(points)
    if n < 2:
        return np.arange(n, dtype=np.int64)
    dist = squareform(pdist(points)) + 1e-12 * (1 - np.eye(n))  # zero distances would drop edges
    tree = minimum_spanning_tree(dist)
    hops = shortest_path(tree, directed=False)
    end = int(np.argmax(hops[0]))
    other = int(np.argmax(hops[end]))
    _, parents = breadth_first_order(tree, end, directed=False)
    path = [other]
    while path[-1] != end:
        path.append(int(parents[path[-1]]))
    path = np.array(path[::-1])
    along = hops[end][path]  # arc length of the path points from `end`
    nearest = np.argmin(dist[:, path], axis=1)
    key = along[nearest] + np.where(np.isin(np.arange(n), path), 0.0, 1e-9 * np.arange(n))
    return np.argsort(key, kind="stable").astype(np.int64)


def resample_polyline(points: np.ndarray, count: int) -> np.ndarray:
    """[count, D] points equally spaced by arc length along the polyline through `points` (in order)."""
    points = np.asarray(points, np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    target = np.linspace(0.0, s[-1], count)
    return np.stack([np.interp(target, s, points[:, d]) for d in range(points.shape[1])], axis=1)


def natural_spline(s: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """[..., M, D] the natural cubic spline through (s, y) at `x`: s [..., N] increasing, y [..., N, D]
    (N >= 2), x [..., M], with at most one leading batch axis. scipy's CubicSpline(bc_type="natural") to
    rounding, in a third of its time (a replay's outlines pay it at every check frame)."""
    from scipy.linalg import solveh_banded

    if np.ndim(s) == 1:
        return natural_spline(s[None], y[None], x[None])[0]
    h = np.diff(s, axis=1)  # [B, N - 1]
    slope = np.diff(y, axis=1) / h[..., None]
    m = np.zeros_like(y)  # second derivatives, zero at the ends
    n = s.shape[1]
    if n > 2:
        rhs = 6 * np.diff(slope, axis=1)  # [B, N - 2, D]
        for b in range(len(s)):
            bands = np.empty((2, n - 2))  # the symmetric tridiagonal system, upper form
            bands[0, 1:] = h[b, 1:-1]
            bands[1] = 2 * (h[b, :-1] + h[b, 1:])
            # (LAPACK's banded solver refuses a 1 x 1 system)
            m[b, 1:-1] = rhs[b] / bands[1, :, None] if n == 3 else solveh_banded(bands, rhs[b], check_finite=False)
    coef = np.stack([y[:, :-1], slope - h[..., None] * (2 * m[:, :-1] + m[:, 1:]) / 6, m[:, :-1] / 2,
                     (m[:, 1:] - m[:, :-1]) / (6 * h[..., None])], axis=1)  # [B, 4, N - 1, D]: powers 0..3
    i = np.clip(np.stack([np.searchsorted(sb, xb, side="right") for sb, xb in zip(s, x)]) - 1, 0, n - 2)  # [B, M]
    t = (x - np.take_along_axis(s, i, axis=1))[..., None]
    c = np.take_along_axis(coef, i[:, None, :, None], axis=2)  # [B, 4, M, D]
    return c[:, 0] + t * (c[:, 1] + t * (c[:, 2] + t * c[:, 3]))


def _second_differences(s: np.ndarray) -> np.ndarray:
    """[B, N - 2, N] second divided differences over the parameter values `s` ([B, N], increasing)."""
    b, n = s.shape
    h = np.diff(s, axis=1)
    d = np.zeros((b, n - 2, n))
    rows = np.arange(n - 2)
    d[:, rows, rows] = 2 / (h[:, :-1] * (h[:, :-1] + h[:, 1:]))
    d[:, rows, rows + 1] = -2 / (h[:, :-1] * h[:, 1:])
    d[:, rows, rows + 2] = 2 / (h[:, 1:] * (h[:, :-1] + h[:, 1:]))
    return d


def smooth_curve(points: np.ndarray, count: int) -> np.ndarray:
    """[count, D] points equally spaced by arc length along a smooth curve through `points` (in order along it).

    The points are smoothed by penalized least squares (a Whittaker smoother: squared second divided
    differences over chord length), with the weight of the penalty chosen by generalized cross-validation
    shared by all coordinates, so noise-free samples are kept (interpolated) and noisy ones smoothed
    as much as their scatter asks; then a natural cubic spline through them is resampled. A polyline
    through sparse samples would put the whole curvature into its corners: a rope rebuilt so from 30 of
    its 40 particles moved 9 mm on its own where its recording lay still (measured).
    """
    points = np.asarray(points, np.float64)
    if len(points) >= 2:
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > DISTINCT])
        points = points[keep]
    if len(points) < 4:
        return resample_polyline(points, count) if len(points) >= 2 else np.repeat(points, count, axis=0)
    return _smooth(points[None], count)[0]


def smooth_curves(points: np.ndarray, count: int) -> np.ndarray:
    """[B, count, D] `smooth_curve` of each of B curves of N points ([B, N, D]), the same bits, in a
    fraction of the time when they come together (a replay group's lanes and check frames)."""
    points = np.asarray(points, np.float64)
    if points.shape[1] < 4 or (np.linalg.norm(np.diff(points, axis=1), axis=2) <= DISTINCT).any():
        return np.stack([smooth_curve(p, count) for p in points])
    return _smooth(points, count)


def _smooth(points: np.ndarray, count: int) -> np.ndarray:
    """`smooth_curve` of [B, N, D] curves of N >= 4 distinct consecutive points."""
    b, n, _ = points.shape
    from scipy.linalg import eig_banded

    s = np.concatenate([np.zeros((b, 1)), np.cumsum(np.linalg.norm(np.diff(points, axis=1), axis=2), axis=1)], axis=1)
    d = _second_differences(s)
    penalty = np.swapaxes(d, 1, 2) @ d  # [B, N, N], five bands
    bands = np.stack([np.pad(np.diagonal(penalty, k, axis1=1, axis2=2), ((0, 0), (k, 0))) for k in (2, 1, 0)], axis=1)
    # the banded eigensolver: half the time of a dense one at N = 40
    e, u = (np.stack(a) for a in zip(*(eig_banded(band, check_finite=False) for band in bands)))
    e = np.clip(e, 0.0, None)  # [B, N]
    coef = np.swapaxes(u, 1, 2) @ (points - points.mean(axis=1, keepdims=True))  # [B, N, D] in the penalty's eigenbasis
    lam = np.logspace(-5, 5, 41)[None, :, None] / np.maximum(e.mean(axis=1), 1e-300)[:, None, None]  # [B, L, 1]
    shrink = lam * e[:, None, :] / (1 + lam * e[:, None, :])  # [B, L, N]: the share of each mode removed
    rss = ((shrink ** 2) @ (coef ** 2).sum(axis=2)[..., None])[..., 0]  # [B, L]
    dof = (1 / (1 + lam * e[:, None, :])).sum(axis=2)
    gcv = n * rss / np.maximum(n - GCV_GAMMA * dof, 1e-12) ** 2
    best = np.argmin(gcv, axis=1)
    smooth = points - u @ (shrink[np.arange(b), best][..., None] * coef)
    dense = natural_spline(s, smooth, np.linspace(0.0, s[:, -1], max(4 * count, 8 * n), axis=1))
    return np.stack([resample_polyline(curve, count) for curve in dense])
