"""The learnable core: encode - propagate (L message-passing steps) - decode over vertices and edges.

Aggregation is a scatter-add over an edge list (no dense incidence matrices).
"""

from __future__ import annotations

import torch
from torch import nn


def mlp(inputs: int, hidden: int, outputs: int, layers: int, layer_norm: bool) -> nn.Sequential:
    """`layers` hidden ReLU layers, then a linear output (and LayerNorm when asked)."""
    sizes = [inputs] + [hidden] * layers
    modules: list[nn.Module] = []
    for a, b in zip(sizes, sizes[1:]):
        modules += [nn.Linear(a, b), nn.ReLU(inplace=True)]  # in place: a Linear's output is not saved
    modules.append(nn.Linear(sizes[-1], outputs))
    if layer_norm:
        modules.append(nn.LayerNorm(outputs))
    return nn.Sequential(*modules)


def initialize(module: nn.Module, seed: int) -> None:
    """Re-draw every Linear layer as PyTorch's default does, U(±1/√fan_in), from a private generator.

    Independent of the global RNG, so models built concurrently in threads are still reproducible.
    """
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, nn.Linear):
                bound = 1.0 / layer.in_features ** 0.5
                layer.weight.uniform_(-bound, bound, generator=generator)
                if layer.bias is not None:
                    layer.bias.uniform_(-bound, bound, generator=generator)


class Propagation(nn.Module):
    """One message-passing step with residual updates of edges and vertices.

    e' = e + f_E(e, v_r, v_s);  v' = v + f_V(v, Σ_{edges into v} e' [, g])
    The first linear layer of f_E is split so node terms are computed per node, then gathered.
    With `global_context`, g = f_G(mean of v over the vertex's graph) is broadcast back to every vertex:
    one hop to the whole object, so a stiff rope can move as one piece whatever L is.
    """

    def __init__(self, hidden: int, layers: int, layer_norm: bool, global_context: bool = False):
        super().__init__()
        self.global_context = global_context
        if global_context:
            self.graph = mlp(hidden, hidden, hidden, 1, layer_norm)
        self.edge_in = nn.Linear(hidden, hidden)
        self.receiver_in = nn.Linear(hidden, hidden, bias=False)
        self.sender_in = nn.Linear(hidden, hidden, bias=False)
        self.edge_rest = mlp(hidden, hidden, hidden, layers - 1, layer_norm)
        self.node = mlp((2 + global_context) * hidden, hidden, hidden, layers, layer_norm)

    def forward(self, v: torch.Tensor, e: torch.Tensor, receivers: torch.Tensor, senders: torch.Tensor,
                graph_of: torch.Tensor | None = None, graph_size: torch.Tensor | None = None):
        # Gathers, sums and the edge term fused into in-place passes over the [E, hidden] buffer (none of
        # these buffers is saved for backward, so autograd allows it): memory passes dominate on a CPU.
        pre = (self.receiver_in(v) + self.edge_in.bias).index_select(0, receivers)
        pre.add_(self.sender_in(v).index_select(0, senders)).addmm_(e, self.edge_in.weight.t()).relu_()
        e = self.edge_rest(pre).add_(e)
        incoming = torch.zeros_like(v).index_add_(0, receivers, e)
        parts = [v, incoming]
        if self.global_context:
            pooled = torch.zeros(len(graph_size), v.shape[1], dtype=v.dtype, device=v.device).index_add_(0, graph_of, v)
            parts.append(self.graph(pooled / graph_size[:, None]).index_select(0, graph_of))
        v = self.node(torch.cat(parts, dim=-1)).add_(v)
        return v, e


class GraphNetwork(nn.Module):
    """Maps vertex and edge features to one 3-vector per vertex.

    Shapes:
        nodes [V, node_features], edges [E, edge_features], receivers/senders [E],
        graph_of [V] (the graph of each vertex; needed with global context or graph outputs) -> [V, 3],
        and with graph outputs also [G, graph_outputs] decoded from each graph's mean latent
    """

    def __init__(self, node_features: int, edge_features: int, hidden: int, steps: int, layers: int,
                 layer_norm: bool, global_context: bool = False, graph_outputs: int = 0, peak_outputs: int = 0):
        super().__init__()
        self.node_encoder = mlp(node_features, hidden, hidden, layers, layer_norm)
        self.edge_encoder = mlp(edge_features, hidden, hidden, layers, layer_norm)
        self.steps = nn.ModuleList(Propagation(hidden, layers, layer_norm, global_context) for _ in range(steps))
        self.decoder = mlp(hidden, hidden, 3, layers, layer_norm=False)
        # optional per-graph outputs decoded from the mean latent of each graph (e.g. a rigid motion)
        self.graph_decoder = mlp(hidden, hidden, graph_outputs, layers, layer_norm=False) if graph_outputs else None
        # optional per-graph outputs from the mean and the elementwise maximum of each graph's latents: a few
        # vertices (where the tool touches) can decide them, which a mean over all vertices dilutes
        self.peak_decoder = mlp(2 * hidden, hidden, peak_outputs, layers, layer_norm=False) if peak_outputs else None

    def forward(self, nodes, edges, receivers, senders, graph_of=None, edge_latents=None):
        """[V, 3] per vertex; with graph outputs, also [G, graph_outputs] per graph (and with peak
        outputs [G, peak_outputs] from the mean and maximum latents).

        `edge_latents` [E, hidden]: the edges already encoded (`edges` is then not used).
        """
        v = self.node_encoder(nodes)
        e = self.edge_encoder(edges) if edge_latents is None else edge_latents
        size = None
        if graph_of is not None:
            size = torch.bincount(graph_of).to(v.dtype).clamp_min(1.0)
        for step in self.steps:
            v, e = step(v, e, receivers, senders, graph_of, size)
        if self.graph_decoder is None:
            return self.decoder(v)
        pooled = torch.zeros(len(size), v.shape[1], dtype=v.dtype, device=v.device).index_add_(0, graph_of, v) / size[:, None]
        if self.peak_decoder is None:
            return self.decoder(v), self.graph_decoder(pooled)
        peak = torch.zeros_like(pooled).scatter_reduce_(0, graph_of[:, None].expand_as(v), v, reduce="amax", include_self=False)
        return self.decoder(v), self.graph_decoder(pooled), self.peak_decoder(torch.cat([pooled, peak], dim=1))
