"""The learned simulator: features from particle histories, the network, and autoregressive rollout.

Only differences of positions enter the features (relative positions on edges, velocities on
nodes), so a prediction shifts exactly with its input: translation equivariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from adaptigraph.dynamics.config import ModelConfig, ModelInputError
from adaptigraph.dynamics.graph import Edges, GraphParams, build_edges, offsets, tile
from adaptigraph.dynamics.network import GraphNetwork
from adaptigraph.episodes.boxes import box_point
from adaptigraph.episodes.tools import GRASP_REACH
from registry.schema import from_unit, to_unit


@dataclass
class State:
    """A batch of graphs at one model step.

    objects: [h, No, 3] object positions of the last h steps (oldest first), all graphs concatenated, m.
    tools: [h, Mt, 3] tool positions likewise, m.
    object_counts, tool_counts: per graph N_g and M_g.
    materials: per graph the material name.
    phi: [G, P_slots] normalized properties placed in the model's property slots (zeros elsewhere).
    contact: [G] m, per graph the radius about each tool particle's vertical axis that its object's
    particles stay out of (`steps.contact_radius`; 0: no rule); None: no rule for any graph.
    holding: [G] int, per graph the steps ahead during which its gripper holds the object (`PushSteps.holding`:
    the particles within `GRASP_REACH` of the fingertips move with them); None: no gripper in the batch.
    """

    objects: torch.Tensor
    tools: torch.Tensor
    object_counts: list[int]
    tool_counts: list[int]
    materials: list[str]
    phi: torch.Tensor
    contact: torch.Tensor | None = None
    holding: torch.Tensor | None = None

    def head(self, graphs: int) -> State:
        """The first `graphs` graphs of the batch."""
        objects, tools = sum(self.object_counts[:graphs]), sum(self.tool_counts[:graphs])
        return State(self.objects[:, :objects], self.tools[:, :tools], self.object_counts[:graphs],
                     self.tool_counts[:graphs], self.materials[:graphs], self.phi[:graphs],
                     None if self.contact is None else self.contact[:graphs],
                     None if self.holding is None else self.holding[:graphs])

    def to(self, device: torch.device) -> State:
        """The same batch on `device` (itself when already there)."""
        if self.objects.device == device:
            return self
        return State(self.objects.to(device), self.tools.to(device), self.object_counts, self.tool_counts,
                     self.materials, self.phi.to(device), None if self.contact is None else self.contact.to(device),
                     None if self.holding is None else self.holding.to(device))

    def advanced(self, objects_next: torch.Tensor, tools_next: torch.Tensor) -> State:
        """The state one step later: histories shifted by one, each gripper's hold one step shorter."""
        return State(torch.cat([self.objects[1:], objects_next[None]]), torch.cat([self.tools[1:], tools_next[None]]),
                     self.object_counts, self.tool_counts, self.materials, self.phi, self.contact,
                     None if self.holding is None else (self.holding - 1).clamp_min(0))


@dataclass(frozen=True)
class SharedEdges:
    """A step's edges and their encoded latents, which depend on positions alone, not on φ.

    Built once for a batch (`LearnedSimulator.shared_edges`) and tiled for copies of it that differ
    only in φ (estimation candidates): the KD-tree, the edge inputs and the edge encoder run once.
    edges: [E] receivers, senders and tool flags over `objects` object then `tools` tool vertices;
    latents: [E, hidden].
    """

    edges: Edges
    latents: torch.Tensor
    objects: int
    tools: int

    @property
    def receivers(self) -> torch.Tensor:
        return torch.from_numpy(self.edges.receivers)

    @property
    def senders(self) -> torch.Tensor:
        return torch.from_numpy(self.edges.senders)

    def tiled(self, copies: int) -> SharedEdges:
        """The same edges for `copies` copies of the batch in one (every copy's objects, then tools)."""
        return SharedEdges(tile(self.edges, self.objects, self.tools, copies), self.latents.repeat(copies, 1),
                           copies * self.objects, copies * self.tools)


def normalize_phi(scales, values) -> np.ndarray:
    """Registry-unit property values -> [0, 1] over the training range (log scale where declared)."""
    return np.asarray([to_unit(float(v), s.low, s.high, s.log) for s, v in zip(scales, values)], np.float64)


def denormalize_phi(scales, unit_values) -> np.ndarray:
    return np.asarray([from_unit(float(u), s.low, s.high, s.log) for s, u in zip(scales, unit_values)], np.float64)


CONTACT_SLACK = 1e-6  # m: a particle this close to the tool's circle is on it (where the contact rule left it
# last step, up to rounding), not inside it: it is swept on, never moved radially to the far side
GATE_OFFSET = 2.0  # the deformation gate's logit offset: an untrained gate keeps 88% of a deformation


class LearnedSimulator(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.slots = {slot: i for i, slot in enumerate(config.property_slots)}
        self.rigid = {m.name: m.rigid for m in config.materials}
        self.planar = {m.name: m.planar for m in config.materials}
        if any(self.rigid.values()) and not config.rigid_motion:
            rigid = ", ".join(n for n, r in self.rigid.items() if r)
            raise ModelInputError(f"material(s) {rigid} move rigidly: the model needs rigid_motion (its rigid head)")
        self.network = GraphNetwork(self.node_features, self.edge_features, config.hidden,
                                    config.propagation_steps, config.mlp_layers, config.layer_norm,
                                    config.global_context, (3 + self.gated) * config.rigid_motion,
                                    3 * (config.rigid_fit and config.rigid_motion and any(self.rigid.values())))

    @property
    def gated(self) -> bool:
        """Whether deformable objects' steps go through the deformation gate (`ModelConfig.deformation_gate`)."""
        c = self.config
        return c.deformation_gate and c.rigid_motion and c.rigid_fit and not all(self.rigid.values())

    @property
    def device(self) -> torch.device:
        """Where the weights are: inputs are moved there by `step`, rollouts come back where they came from."""
        return next(self.parameters()).device

    # ---- features ---------------------------------------------------------------------------
    @property
    def node_features(self) -> int:
        c = self.config
        return (2 + len(c.materials) * c.use_material + len(self.scalar_slots) * c.use_properties
                + 2 * len(self.point_materials) * c.use_properties + 3 * (c.history - 1) + 3)

    @property
    def scalar_slots(self) -> list[int]:
        """Property slots fed to the nodes as numbers: all but those naming a point (fed as offsets to it,
        since the bare coordinates depend on which corner a file lists first)."""
        point = {f"{m.name}.{m.properties[i]}" for m in self.config.materials if m.point is not None for i in m.point}
        return [i for i, slot in enumerate(self.config.property_slots) if slot not in point]

    @property
    def point_materials(self) -> list[str]:
        """Materials whose properties name a point on the object (the box's CoP), in the model's order."""
        return [m.name for m in self.config.materials if m.point is not None]

    def node_feature_names(self) -> list[str]:
        """What each column of the node features holds, in the order `features` builds them."""
        c = self.config
        names = ["object", "tool"]
        if c.use_material:
            names += [f"material:{m.name}" for m in c.materials]
        if c.use_properties:
            names += [f"property:{c.property_slots[i]}" for i in self.scalar_slots]
            names += [f"point:{m}:{axis}" for m in self.point_materials for axis in "xy"]
        names += [f"velocity:{k}:{axis}" for k in range(c.history - 1) for axis in "xyz"]
        return names + [f"tool_move:{axis}" for axis in "xyz"]

    @property
    def edge_features(self) -> int:
        return 3 + 3 * (self.config.history - 1) + 2 + 3 * self.config.tool_lookahead

    def phi_slots(self, material: str, unit_phi) -> np.ndarray:
        """[P_slots] with this material's normalized properties in its slots."""
        info = self.config.material(material)
        out = np.zeros(len(self.slots))
        for name, value in zip(info.properties, unit_phi):
            out[self.slots[f"{material}.{name}"]] = value
        return out

    def graph_params(self, material: str) -> GraphParams:
        m = self.config.material(material)
        return GraphParams(m.object_radius, m.object_neighbours, m.tool_radius, m.tool_neighbours)

    def graph(self, state: State) -> Edges:
        """Rebuilt from the current positions (a KD-tree; not differentiated through)."""
        objs = state.objects[-1].detach().cpu().numpy()
        tools = state.tools[-1].detach().cpu().numpy()
        ob, tb = offsets(state.object_counts), offsets(state.tool_counts)
        return build_edges([objs[ob[g]:ob[g + 1]] for g in range(len(ob) - 1)],
                           [tools[tb[g]:tb[g + 1]] for g in range(len(tb) - 1)],
                           [self.graph_params(m) for m in state.materials])

    def edges(self, state: State) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """receivers, senders [E] and the tool-edge flag [E] of `graph`, as tensors."""
        e = self.graph(state)
        return tuple(torch.from_numpy(x).to(state.objects.device) for x in (e.receivers, e.senders, e.tool))

    def shared_edges(self, state: State, tools_next: torch.Tensor) -> SharedEdges:
        """This step's edges and edge latents, to share among copies of the batch that differ only in φ."""
        state, tools_next = state.to(self.device), tools_next.to(self.device)
        e = self.graph(state)
        receivers, senders, tool_edge = (torch.from_numpy(x).to(self.device) for x in (e.receivers, e.senders, e.tool))
        latents = self.network.edge_encoder(self.edge_inputs(state, tools_next, receivers, senders, tool_edge))
        return SharedEdges(e, latents, state.objects.shape[1], state.tools.shape[1])

    def features(self, state: State, tools_next: torch.Tensor, receivers, senders, tool_edge):
        """nodes [V, node_features], edges [E, edge_features] (float32) and the graph of each vertex [V]."""
        nodes, graph_of = self.node_inputs(state, tools_next)
        return nodes, self.edge_inputs(state, tools_next, receivers, senders, tool_edge), graph_of

    def node_inputs(self, state: State, tools_next: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Kind, material, φ (objects only), velocities and the tool's next move of each vertex."""
        c, norm = self.config, self.config.normalization
        n_obj, n_tool = state.objects.shape[1], state.tools.shape[1]
        pos = torch.cat([state.objects, state.tools], dim=1)  # [h, V, 3]
        vel = (pos[1:] - pos[:-1]) / norm.velocity  # [h-1, V, 3]
        device = pos.device
        graph_of = torch.cat([torch.repeat_interleave(torch.arange(len(state.materials), device=device),
                                                      torch.tensor(counts, device=device))
                              for counts in (state.object_counts, state.tool_counts)])
        is_object = torch.cat([torch.ones(n_obj, device=device), torch.zeros(n_tool, device=device)])
        parts = [torch.stack([is_object, 1 - is_object], dim=1)]
        if c.use_material:
            names = [m.name for m in c.materials]
            onehot = torch.eye(len(names), device=device)[[names.index(m) for m in state.materials]]
            parts.append(onehot[graph_of])
        if c.use_properties:
            parts.append(state.phi.to(pos.dtype)[:, self.scalar_slots][graph_of] * is_object[:, None])
            if self.point_materials:
                parts.append(self.point_offsets(state))
        parts.append(vel.permute(1, 0, 2).reshape(len(is_object), -1))
        tool_move = torch.cat([torch.zeros(n_obj, 3, dtype=pos.dtype, device=device),
                               (tools_next - state.tools[-1]) / norm.tool])
        parts.append(tool_move)
        return torch.cat(parts, dim=1).float(), graph_of

    def point_offsets(self, state: State) -> torch.Tensor:
        """[V, 2 per point material]: for each object particle of such a material, the planar vector from it to
        the point its properties name, in position units (zeros elsewhere, tools included).

        The point is found from the object's first 4 particles, its corners (the spec's box rule,
        `box_point`), at box coordinates (x, y), the two properties in registry units. Turning the box turns the vector
        with it; the bare numbers would not say which end of the box is corner 0.
        """
        objects = state.objects[-1]
        counts = torch.tensor(state.object_counts, device=objects.device)
        graph_of = torch.repeat_interleave(torch.arange(len(counts), device=objects.device), counts)
        starts = torch.cumsum(counts, 0) - counts
        out = torch.zeros(objects.shape[0] + state.tools.shape[1], 2 * len(self.point_materials),
                          dtype=objects.dtype, device=objects.device)
        for column, name in enumerate(self.point_materials):
            info = self.config.material(name)
            mine = torch.tensor([m == name for m in state.materials], device=objects.device)
            if not bool(mine.any()):
                continue
            if bool((counts[mine] < 4).any()):
                raise ModelInputError(f"a {name} object needs its 4 corners as its first particles; one has "
                                      f"{int(counts[mine].min())}")
            corners = torch.stack([objects[(starts + k).clamp_max(len(objects) - 1), :2] for k in range(4)], dim=1)
            x, y = (from_unit(state.phi[:, self.slots[f"{name}.{info.properties[i]}"]].to(objects.dtype),
                              info.scales[i].low, info.scales[i].high, info.scales[i].log) for i in info.point)
            point = box_point(corners, x, y)  # [G, 2]
            offset = (point[graph_of] - objects[:, :2]) / self.config.normalization.position
            out[: len(objects), 2 * column:2 * column + 2] = offset * mine[graph_of][:, None]
        return out

    def edge_inputs(self, state: State, tools_next: torch.Tensor, receivers, senders, tool_edge) -> torch.Tensor:
        """Relative positions and velocities along each edge, its kind, and (tool edges) the tool's next offset."""
        norm = self.config.normalization
        pos = torch.cat([state.objects, state.tools], dim=1)  # [h, V, 3]
        rel = pos[:, receivers] - pos[:, senders]  # [h, E, 3]
        edge = [rel[-1] / norm.position, ((rel[1:] - rel[:-1]) / norm.velocity).permute(1, 0, 2).reshape(len(receivers), -1),
                torch.stack([(~tool_edge).float(), tool_edge.float()], dim=1)]
        if self.config.tool_lookahead:
            ahead = torch.cat([state.objects[-1], tools_next])  # tools at their next position
            edge.append((ahead[receivers] - ahead[senders]) / norm.position * tool_edge[:, None])
        return torch.cat(edge, dim=1).float()

    # ---- dynamics ---------------------------------------------------------------------------
    def step(self, state: State, tools_next: torch.Tensor, shared: SharedEdges | None = None) -> torch.Tensor:
        """Predicted object positions one step ahead, [No, 3] m; the tool moves to `tools_next` [Mt, 3].

        `shared`: this state's edges, built beforehand (`shared_edges`); by default built here.
        Inputs are moved to the model's device; the prediction is there.
        """
        state, tools_next = state.to(self.device), tools_next.to(self.device)
        if shared is None:
            receivers, senders, tool_edge = self.edges(state)
            edges, latents = self.edge_inputs(state, tools_next, receivers, senders, tool_edge), None
        else:
            receivers, senders = shared.receivers.to(self.device), shared.senders.to(self.device)
            edges, latents = None, shared.latents
        nodes, graph_of = self.node_inputs(state, tools_next)
        need_graphs = self.config.global_context or self.config.rigid_motion
        out = self.network(nodes, edges, receivers, senders, graph_of if need_graphs else None, edge_latents=latents)
        if self.config.rigid_motion:
            out, motion, *peak = out
            objects = graph_of[: state.objects.shape[1]]
            rigid_graph = torch.tensor([self.rigid[m] for m in state.materials], device=out.device)
            rigid = rigid_graph[objects]
            if peak:  # a rigid object's motion is decoded from its peak latents too
                motion = torch.cat([torch.where(rigid_graph[:, None], peak[0], motion[:, :3]), motion[:, 3:]], dim=1)
            if self.config.rigid_fit:
                gate = motion[:, 3] if self.gated else None
                out = out[: state.objects.shape[1]] + self.rigid_displacement(state, motion[:, :3], objects)
                if gate is not None:  # rigid objects: the fitted motion alone (g = 0)
                    fitted = self.fitted_rigid(state, out, objects)
                    lifted = torch.tensor([not self.planar[m] for m in state.materials], device=out.device)
                    g = torch.sigmoid(gate + GATE_OFFSET).masked_fill(rigid_graph, 0.0).masked_fill(lifted, 1.0)[objects]
                    out = fitted + g[:, None] * (out - fitted)
                elif bool(rigid.any()):
                    out = torch.where(rigid[:, None], self.fitted_rigid(state, out, objects), out)
            else:
                out = (out[: state.objects.shape[1]] * ~rigid[:, None]  # a rigid object does not deform
                       + self.rigid_displacement(state, motion, objects, rigid))
        else:
            out = out[: state.objects.shape[1]]
        nxt = state.objects[-1] + out * self.config.normalization.velocity
        nxt = self.kept_out(state, tools_next, nxt) if self.config.tool_contact else nxt
        return self.held(state, tools_next, nxt)

    def held(self, state: State, tools_next: torch.Tensor, objects_next: torch.Tensor) -> torch.Tensor:
        """`objects_next` [No, 3] m with what a gripper holds carried by it: in each graph whose gripper holds the
        object through this step (`State.holding` > 0), every particle within `GRASP_REACH` of the fingertips'
        centre moves by the centre's motion, whatever the network predicted (no planar rule: a lift is a lift)."""
        if state.holding is None or not bool((state.holding > 0).any()):
            return objects_next
        device, dtype = objects_next.device, objects_next.dtype
        tool_counts = torch.tensor(state.tool_counts, device=device)
        tool_graph = torch.repeat_interleave(torch.arange(len(tool_counts), device=device), tool_counts)
        sizes = tool_counts.clamp_min(1).to(dtype)[:, None]
        centre = lambda x: torch.zeros(len(tool_counts), 3, dtype=dtype, device=device).index_add_(  # noqa: E731
            0, tool_graph, x.to(dtype)) / sizes
        before, after = centre(state.tools[-1]), centre(tools_next)
        graph_of = torch.repeat_interleave(torch.arange(len(tool_counts), device=device),
                                           torch.tensor(state.object_counts, device=device))
        current = state.objects[-1].to(dtype)
        near = (current - before[graph_of]).norm(dim=1) <= GRASP_REACH
        holds = (state.holding.to(device) > 0)[graph_of] & near
        return torch.where(holds[:, None], current + (after - before)[graph_of], objects_next)

    def kept_out(self, state: State, tools_next: torch.Tensor, objects_next: torch.Tensor) -> torch.Tensor:
        """`objects_next` [No, 3] m with every particle of a deformable object kept out of the tool (a vertical
        cylinder of radius `state.contact` about each tool particle; the table plane only, z untouched).

        Swept, in the tool's frame: a particle whose path this step, from where it was relative to the
        tool to where the network put it, enters the disc stops at the entry point on the circle and then
        slides along it by its remaining tangential motion (frictionless), so a stick pushes what it meets
        ahead of itself and grazes past what it passes, however far it travels in a step. A particle that
        began inside (noisy measurements) is moved radially to the circle. Rigid objects are left to their
        rigid motion. Continuous in the prediction; particles that never meet the tool are untouched.
        """
        if state.contact is None:
            return objects_next
        dtype, device = objects_next.dtype, objects_next.device
        deformable = torch.tensor([not self.rigid[m] for m in state.materials], device=device)
        radius = state.contact.to(device=device, dtype=dtype) * deformable
        if not bool((radius > 0).any()):
            return objects_next
        counts = torch.tensor(state.object_counts, device=device)
        tool_counts = torch.tensor(state.tool_counts, device=device)
        graph_of = torch.repeat_interleave(torch.arange(len(counts), device=device), counts)
        first_tool = torch.cumsum(tool_counts, 0) - tool_counts
        q0, p0, p1 = state.objects[-1, :, :2].to(dtype), state.tools[-1, :, :2].to(dtype), tools_next[:, :2].to(dtype)
        planar = objects_next[:, :2]
        for k in range(int(tool_counts.max()) if len(tool_counts) else 0):
            r = torch.where(tool_counts > k, radius, torch.zeros_like(radius))[graph_of]  # [No]
            mine = r > 0
            if not bool(mine.any()):
                continue
            tool = (first_tool + k).clamp_max(max(len(p1) - 1, 0))[graph_of]
            rel0, rel1 = q0 - p0[tool], planar - p1[tool]
            w = rel1 - rel0
            a, b = (w * w).sum(1), 2 * (rel0 * w).sum(1)
            began_inside = rel0.norm(dim=1) < r - CONTACT_SLACK
            c = ((rel0 * rel0).sum(1) - r * r).clamp_min(0) * ~began_inside - began_inside.to(dtype)  # < 0: inside
            discriminant = b * b - 4 * a * c
            s = (-b - discriminant.clamp_min(1e-30).sqrt()) / (2 * a).clamp_min(1e-30)  # first time at the circle
            enters = mine & (c >= 0) & (a > 0) & (discriminant > 0) & (s >= 0) & (s <= 1)
            entry = rel0 + s.clamp(0, 1)[:, None] * w
            tangent = torch.stack([-entry[:, 1], entry[:, 0]], 1) / r.clamp_min(1e-30)[:, None]
            slid = entry + ((1 - s.clamp(0, 1)) * (w * tangent).sum(1))[:, None] * tangent
            swept = slid * (r / slid.norm(dim=1).clamp_min(1e-30))[:, None]
            norm1 = rel1.norm(dim=1)
            inside = mine & (c < 0) & (norm1 < r)
            radial = rel1 * (r / norm1.clamp_min(1e-30))[:, None]
            moved = p1[tool] + torch.where(enters[:, None], swept, radial)
            planar = torch.where((enters | inside)[:, None], moved, planar)  # the others bit for bit
        return torch.cat([planar, objects_next[:, 2:]], 1)

    def fitted_rigid(self, state: State, displacement: torch.Tensor, graph_of: torch.Tensor) -> torch.Tensor:
        """[No, 3] displacement units: per graph, the planar rigid motion closest in least squares to the
        particles' `displacement` [No, 3] (2-D Kabsch: the mean shift, and the turn about the centroid whose
        angle is atan2 of the summed cross and dot products of arms before and after); no motion out of the
        table plane. Exact: the object keeps every distance."""
        objects = state.objects[-1]  # float64
        d = displacement.to(objects.dtype) * self.config.normalization.velocity  # m
        counts = torch.tensor(state.object_counts, dtype=objects.dtype, device=objects.device).clamp_min(1.0)
        mean = lambda x: torch.zeros(len(counts), x.shape[1], dtype=x.dtype, device=x.device).index_add_(0, graph_of, x) / counts[:, None]  # noqa: E731
        centroid, shift = mean(objects[:, :2]), mean(d[:, :2])
        arm = objects[:, :2] - centroid[graph_of]
        moved = arm + d[:, :2] - shift[graph_of]
        cross = arm[:, 0] * moved[:, 1] - arm[:, 1] * moved[:, 0]
        dot = (arm * moved).sum(dim=1)
        sums = torch.zeros(len(counts), 2, dtype=objects.dtype, device=objects.device).index_add_(0, graph_of, torch.stack([cross, dot], 1))
        angle = torch.atan2(sums[:, 0], sums[:, 1])[graph_of]
        cos, sin = torch.cos(angle), torch.sin(angle)
        turned = torch.stack([cos * arm[:, 0] - sin * arm[:, 1], sin * arm[:, 0] + cos * arm[:, 1]], dim=1)
        planar = shift[graph_of] + turned - arm
        return torch.cat([planar, torch.zeros_like(planar[:, :1])], dim=1) / self.config.normalization.velocity

    def rigid_displacement(self, state: State, motion: torch.Tensor, graph_of: torch.Tensor,
                           exact: torch.Tensor | None = None) -> torch.Tensor:
        """[No, 3] per object particle, in displacement units: each graph's translation (x, y) plus its turn
        about its object's centroid. motion: [G, 3] = (dx, dy) in displacement units and the turn, whose
        unit moves a particle one edge-length scale away from the centroid by one displacement unit.
        `exact` [No] bool: particles of rigid objects, turned by the rotation itself rather than its first
        order (which would stretch a rigid object a little at every step)."""
        norm = self.config.normalization
        objects = state.objects[-1]  # float64: arms from the centroid, exact under any shift
        counts = torch.tensor(state.object_counts, dtype=objects.dtype, device=objects.device).clamp_min(1.0)
        centroid = (torch.zeros(len(counts), 3, dtype=objects.dtype, device=objects.device)
                    .index_add_(0, graph_of, objects) / counts[:, None])
        r = (objects - centroid[graph_of]) / norm.position
        m = motion.to(objects.dtype)[graph_of]
        linear = torch.stack([m[:, 0] - m[:, 2] * r[:, 1], m[:, 1] + m[:, 2] * r[:, 0], torch.zeros_like(m[:, 0])], dim=1)
        if exact is None or not bool(exact.any()):
            return linear
        scale = norm.position / norm.velocity  # displacement units per edge-length unit
        angle = m[:, 2] / scale  # rad: the turn's unit moves an arm of one position unit by one displacement unit
        cos, sin = torch.cos(angle), torch.sin(angle)
        turned = torch.stack([m[:, 0] + scale * ((cos - 1) * r[:, 0] - sin * r[:, 1]),
                              m[:, 1] + scale * (sin * r[:, 0] + (cos - 1) * r[:, 1]), torch.zeros_like(m[:, 0])], dim=1)
        return torch.where(exact[:, None], turned, linear)

    def rollout(self, state: State, tools_future: torch.Tensor, first: SharedEdges | None = None) -> torch.Tensor:
        """Autoregressive prediction along a known tool path.

        Args:
            tools_future: [S, Mt, 3] tool positions at the next S steps, m.
            first: the first step's edges, built beforehand (`shared_edges`).
        Returns:
            [S, No, 3] predicted object positions, m, on the device `state` came on.
        """
        home = state.objects.device
        state, tools_future = state.to(self.device), tools_future.to(self.device)
        out = []
        for s, tools_next in enumerate(tools_future):
            nxt = self.step(state, tools_next, first if s == 0 else None)
            out.append(nxt)
            state = state.advanced(nxt, tools_next)
        return torch.stack(out).to(home)

    def trajectories(self, state: State, tools_future: torch.Tensor, steps: list[int]) -> list[torch.Tensor]:
        """Each graph's predicted object positions at each of its own steps, [S_g, N_g, 3] m per graph.

        Graphs must come longest first (`steps` non-increasing); a graph leaves the batch once it has
        its outcome, so pushes of different lengths roll out together without stepping padded tool paths.
        """
        if any(a < b for a, b in zip(steps, steps[1:])):
            raise ValueError("trajectories needs the graphs ordered by non-increasing step count")
        out: list[list[torch.Tensor]] = [[] for _ in steps]
        home = state.objects.device
        state, tools_future = state.to(self.device), tools_future.to(self.device)
        tool_end = np.cumsum(state.tool_counts)
        for s, tools_next in enumerate(tools_future[: max(steps, default=0)]):
            active = sum(n > s for n in steps)
            state = state.head(active)
            tools_next = tools_next[: tool_end[active - 1]]
            nxt = self.step(state, tools_next)
            starts = np.concatenate([[0], np.cumsum(state.object_counts)])
            for g in range(active):
                out[g].append(nxt[starts[g]:starts[g + 1]])
            state = state.advanced(nxt, tools_next)
        return [torch.stack(t).to(home) for t in out]
