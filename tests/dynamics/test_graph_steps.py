"""Graph edges against brute force; model steps cut by tool travel whatever the frame rate."""

import numpy as np

from adaptigraph.dynamics.graph import GraphParams, build_edges, tile
from adaptigraph.dynamics.steps import step_frames


def brute_force(points, radius, k):
    pairs = set()
    for i, p in enumerate(points):
        d = np.linalg.norm(points - p, axis=1)
        d[i] = np.inf
        order = [j for j in np.argsort(d, kind="stable") if d[j] <= radius][:k]
        pairs |= {(i, j) for j in order}
    return pairs


def test_object_edges_are_radius_and_top_k_like_brute_force():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 0.1, (40, 3)), rng.uniform(0, 0.1, (25, 3))
    params = GraphParams(object_radius=0.04, object_neighbours=6, tool_radius=0.03, tool_neighbours=4)
    e = build_edges([a, b], [np.zeros((1, 3)), np.full((2, 3), 0.05)], [params, params])
    obj = ~e.tool
    got = set(zip(e.receivers[obj].tolist(), e.senders[obj].tolist()))
    want = brute_force(a, 0.04, 6) | {(i + 40, j + 40) for i, j in brute_force(b, 0.04, 6)}
    assert got == want


def test_tool_edges_point_from_tool_nodes_to_near_object_nodes_of_their_own_graph():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, 0.1, (30, 3)), rng.uniform(0, 0.1, (30, 3))
    tools = [np.array([[0.05, 0.05, 0.05]]), np.array([[0.5, 0.5, 0.5]])]  # the second touches nothing
    params = GraphParams(0.04, 6, 0.03, 5)
    e = build_edges([a, b], tools, [params, params])
    assert set(e.senders[e.tool].tolist()) == {60}  # tool node of graph 0 sits after all 60 object nodes
    receivers = e.receivers[e.tool]
    assert len(receivers) <= 5 and receivers.max() < 30
    assert np.all(np.linalg.norm(a[receivers] - tools[0], axis=1) <= 0.03)


def test_no_edge_crosses_graphs():
    pts = np.zeros((5, 3))
    params = GraphParams(1.0, 10, 1.0, 10)
    e = build_edges([pts, pts], [pts[:1], pts[:1]], [params, params])
    graph = lambda i: 0 if i < 5 or i == 10 else 1  # noqa: E731
    assert all(graph(r) == graph(s) for r, s in zip(e.receivers, e.senders))


def test_tiled_edges_are_the_edges_of_the_copies_built_together():
    """Copies of a batch side by side (every copy's objects, then every copy's tools) have the edges a
    KD-tree finds on them, copy by copy in the original order."""
    rng = np.random.default_rng(2)
    objects = [rng.uniform(0, 0.1, (12, 3)), rng.uniform(0, 0.1, (7, 3))]
    tools = [rng.uniform(0, 0.1, (2, 3)), rng.uniform(0, 0.1, (1, 3))]
    params = [GraphParams(0.05, 4, 0.06, 3)] * 2
    one = build_edges(objects, tools, params)
    got = tile(one, 19, 3, copies=3)
    want = build_edges(objects * 3, tools * 3, params * 3)
    key = lambda e: sorted(zip(e.receivers.tolist(), e.senders.tolist(), e.tool.tolist()))  # noqa: E731
    assert key(got) == key(want) and len(got.receivers) == 3 * len(one.receivers)
    assert np.array_equal(got.receivers[:len(one.receivers)], one.receivers)  # copy 0 first, as built
    assert got.senders[got.tool].min() == 3 * 19  # tools of every copy come after all objects


def path(frames, speed=0.1, length=0.1, settle=0.5):
    t = np.arange(frames) / frames * (length / speed + settle)
    x = np.minimum(t * speed, length)
    return np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)[:, None, :]


def test_steps_follow_tool_travel_not_frame_rate():
    for rate in (30, 90, 15):
        tool = path(int(1.5 * rate))
        idx = step_frames(tool, 0.015)
        travel = np.diff(tool[idx, 0, 0])
        assert idx[0] == 0 and idx[-1] == len(tool) - 1
        assert 6 <= len(idx) - 1 <= 8  # 10 cm at 1.5 cm per step, plus the settling step
        assert np.all(travel[:-1] >= 0.015 - 1e-9) and np.all(travel[:-2] < 0.015 + 0.1 / rate * 1.01)


def test_a_still_tool_gives_one_step():
    assert step_frames(np.zeros((10, 1, 3)), 0.015).tolist() == [0, 9]
