"""Every registered simulator is a `sim.scene.Scene`: the members the recording, replay and estimation
code call, with the documented parameters; the optional members, where present, as documented."""

import inspect

import pytest

import sim
from sim.scene import OPTIONAL, REQUIRED, Gripping, Laned, Scene


def _parameters(function) -> list[str]:
    return [p for p in inspect.signature(function).parameters if p != "self"]


@pytest.mark.parametrize("name", sorted(sim.SCENES))
def test_every_registered_scene_has_the_protocols_members_with_its_parameters(name):
    cls = sim._resolve(sim.SCENES, "simulator", name)  # the class: building it would start its engine
    assert isinstance(cls.parameters, frozenset) and cls.parameters, name
    laned = hasattr(cls, "advance_lanes")  # several objects side by side: every per-object member takes `lane`
    assert _parameters(cls.__init__)[:1] == ["material"], name
    assert ("lanes" in _parameters(cls.__init__)) == laned, name
    lane = ["lane"] if laned else []
    for member in REQUIRED:
        assert callable(getattr(cls, member, None)), f"{name} lacks {member}"
        assert _parameters(getattr(cls, member)) == _parameters(getattr(Scene, member)) + lane, (name, member)
    for member, protocol in OPTIONAL.items():
        if hasattr(cls, member):
            extra = lane if member == "place" else []
            assert _parameters(getattr(cls, member)) == _parameters(getattr(protocol, member)) + extra, (name, member)
    if laned:
        assert isinstance(cls.LANES, int) and cls.LANES > 1, name
        assert _parameters(cls.lane_key) == _parameters(Laned.lane_key), name
        assert _parameters(cls.lane_positions) == _parameters(Laned.lane_positions), name
    if hasattr(cls, "start_grasp"):
        assert _parameters(cls.grasping) == _parameters(Gripping.grasping), name


def test_the_protocol_names_what_the_callers_call():
    """The required members are exactly those sim/episode.py, sim/replay.py and estimation call on a scene."""
    import ast
    from pathlib import Path

    root = Path(sim.__file__).parents[1]
    called = set()
    for path in ("sim/episode.py", "sim/replay.py", "adaptigraph/estimation/interactive.py"):
        for node in ast.walk(ast.parse((root / path).read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "scene":
                called.add(node.attr)
    assert called == set(REQUIRED) | {"place", "advance_lanes", "lane_positions", "start_grasp", "grasping"}, called


def test_a_class_missing_a_member_is_not_a_scene():
    class Half:
        parameters = frozenset({"stiffness"})

        def reset(self, geometry, params, rng): ...

    assert not isinstance(Half(), Scene)
