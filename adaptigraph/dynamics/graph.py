"""Edges of a batch of particle graphs: radius test combined with top-k nearest, by KD-tree.

One implementation for training, rollout, estimation and planning. Node layout of a batch: the
object particles of every graph (graph by graph), then the tool particles of every graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

SEPARATION = 1.0e3  # m between graphs placed side by side in one tree; far beyond any radius


@dataclass(frozen=True)
class GraphParams:
    object_radius: float  # m
    object_neighbours: int
    tool_radius: float  # m
    tool_neighbours: int


@dataclass(frozen=True)
class Edges:
    """receivers, senders: [E] int64 node indices; tool: [E] bool, True for tool-to-object edges."""

    receivers: np.ndarray
    senders: np.ndarray
    tool: np.ndarray


def offsets(counts: list[int]) -> np.ndarray:
    """[G + 1] start of each graph's block in a concatenation of blocks of these sizes (and the total)."""
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _nearest(tree: cKDTree, points: np.ndarray, k: int, radius: float, skip_self: bool):
    k_query = min(k + int(skip_self), tree.n)
    dist, idx = tree.query(points, k=k_query, distance_upper_bound=radius)
    dist, idx = dist.reshape(len(points), -1), idx.reshape(len(points), -1)
    rows = np.repeat(np.arange(len(points)), idx.shape[1]).reshape(idx.shape)
    keep = np.isfinite(dist)
    if skip_self:
        keep &= idx != rows
    rows, idx = rows[keep], idx[keep]
    if skip_self:  # at most k per row once self is dropped
        order = np.argsort(rows, kind="stable")
        rows, idx = rows[order], idx[order]
        rank = np.arange(len(rows)) - np.searchsorted(rows, rows)
        rows, idx = rows[rank < k], idx[rank < k]
    return rows, idx


def build_edges(objects: list[np.ndarray], tools: list[np.ndarray], params: list[GraphParams]) -> Edges:
    """Edges of every graph: object<-object within `object_radius` (the k nearest), object<-tool likewise.

    Args:
        objects: per graph [N_g, 3] object positions, m.
        tools: per graph [M_g, 3] tool positions, m.
        params: per graph its GraphParams (graphs of different materials may share a batch).
    """
    obj_start = offsets([len(o) for o in objects])
    tool_start = obj_start[-1] + offsets([len(t) for t in tools])
    receivers, senders, is_tool = [], [], []
    groups: dict[GraphParams, list[int]] = {}
    for g, p in enumerate(params):
        groups.setdefault(p, []).append(g)
    for p, members in groups.items():
        shift = [np.array([SEPARATION * j, 0.0, 0.0]) for j in range(len(members))]
        obj = np.concatenate([np.asarray(objects[g], np.float64) + s for g, s in zip(members, shift)])
        obj_global = np.concatenate([obj_start[g] + np.arange(len(objects[g])) for g in members])
        tree = cKDTree(obj)
        rows, cols = _nearest(tree, obj, p.object_neighbours, p.object_radius, skip_self=True)
        receivers.append(obj_global[rows]), senders.append(obj_global[cols]), is_tool.append(np.zeros(len(rows), bool))
        tool = np.concatenate([np.asarray(tools[g], np.float64) + s for g, s in zip(members, shift)])
        tool_global = np.concatenate([tool_start[g] + np.arange(len(tools[g])) for g in members])
        rows, cols = _nearest(tree, tool, p.tool_neighbours, p.tool_radius, skip_self=False)
        receivers.append(obj_global[cols]), senders.append(tool_global[rows]), is_tool.append(np.ones(len(rows), bool))
    return Edges(receivers=np.concatenate(receivers).astype(np.int64),
                 senders=np.concatenate(senders).astype(np.int64), tool=np.concatenate(is_tool))


def tile(edges: Edges, objects: int, tools: int, copies: int) -> Edges:
    """The edges of `copies` copies of a batch side by side, in the batch node layout.

    A batch of `objects` object and `tools` tool vertices, repeated: every copy's objects first, then
    every copy's tools, so copy c's object i is c * objects + i and its tool k is
    copies * objects + c * tools + k. Edges come copy by copy, each copy's in the original order.
    """
    c = np.arange(copies, dtype=np.int64)[:, None]

    def moved(index: np.ndarray) -> np.ndarray:
        is_tool = index >= objects
        return np.where(is_tool, copies * objects + c * tools + (index - objects), c * objects + index).reshape(-1)

    return Edges(receivers=moved(edges.receivers), senders=moved(edges.senders), tool=np.tile(edges.tool, copies))
