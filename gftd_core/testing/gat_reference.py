"""A plain dense evaluation of the GAT denoiser: the reference for its folded, fused forward.

:func:`dense_reference` evaluates one row of a :class:`~gftd_core.model.gat.GATDenoiser`
straight from the equations of its module docstring, materialising every edge embedding
``e^{ij}``; ``tests/test_gat.py`` checks the fast path's values and gradients against it and
``benchmarks/speed.py`` times it as the "before".
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.model.gat import sinusoidal_embedding


def dense_reference(model: nn.Module, z: Tensor, t: Tensor, edges: Tensor) -> Tensor:
    """One row, all agents real, every edge embedding e^{ij} materialised: the docstring's equations.

    ``model``: a ``GATDenoiser``; ``z``: ``(N, D)`` noisy latents; ``t``: a 0-d timestep;
    ``edges``: ``(N, N, F)`` edge features. Returns ``(N, D)`` ε̂.
    """
    n, hid, h = z.shape[0], model.params.hidden, model.params.heads
    tau = model.time_mlp(sinusoidal_embedding(t[None], model.params.time_embed_dim).to(z))[0]
    x = model.node_mlp(torch.cat([z, tau.expand(n, -1)], dim=-1))
    e = model.edge_out(F.mish(model.edge_in(torch.cat([edges, x[:, None].expand(n, n, hid)], dim=-1))))
    for layer in model.layers:
        wx = layer.proj(x).view(n, h, -1)
        ve = layer.edge_msg(e).view(n, n, h, -1)
        outs = []
        for k in range(h):
            nodes = (wx[:, k] @ layer.att_dst[k])[:, None] + (wx[:, k] @ layer.att_src[k])[None]
            s = nodes + e @ layer.att_edge[k]
            alpha = F.leaky_relu(s, 0.2).softmax(dim=-1)
            outs.append((alpha[..., None] * (wx[None, :, k] + ve[:, :, k])).sum(dim=1))
        x = layer.ff(layer.norm(x + torch.cat(outs, dim=-1)))
    return z + model.head(x)


def dense_batched(model: nn.Module, z: Tensor, t: Tensor, edges: Tensor, mask: Tensor) -> Tensor:
    """:func:`dense_reference` for a padded batch: ``(B, N, D)``, ``(B,)``, ``(B, N, N, F)``, ``(B, N)`` bool.

    The dense graph (no radius); padding agents neither attend nor are attended, and their rows come out
    as zeros plus the head's output. ``benchmarks/train_speed.py --dense`` trains through it as the plain
    dense implementation the folded forward is measured against.
    """
    b, n, _ = z.shape
    hid, h = model.params.hidden, model.params.heads
    pairs = (mask[:, :, None] & mask[:, None, :])[..., None]
    z = torch.where(mask[..., None], z, 0.0)
    tau = model.time_mlp(sinusoidal_embedding(t, model.params.time_embed_dim).to(z))
    x = model.node_mlp(torch.cat([z, tau[:, None].expand(-1, n, -1)], dim=-1))
    clean = edges.masked_fill(~pairs, 0.0)
    e = model.edge_out(F.mish(model.edge_in(torch.cat([clean, x[:, :, None].expand(b, n, n, hid)], dim=-1))))
    for layer in model.layers:
        wx = layer.proj(x).view(b, n, h, -1)
        ve = layer.edge_msg(e).view(b, n, n, h, -1)
        nodes = (wx * layer.att_dst).sum(-1)[:, :, None] + (wx * layer.att_src).sum(-1)[:, None]
        s = F.leaky_relu(nodes + torch.einsum("bijc,kc->bijk", e, layer.att_edge), 0.2)
        alpha = s.masked_fill(~pairs, -torch.inf).softmax(dim=2).nan_to_num(0.0)
        out = torch.einsum("bijk,bjkd->bikd", alpha, wx) + torch.einsum("bijk,bijkd->bikd", alpha, ve)
        x = layer.ff(layer.norm(x + out.reshape(b, n, hid)))
    return z + model.head(x)


class DenseGAT(Denoiser):
    """A :class:`~gftd_core.model.gat.GATDenoiser`'s weights evaluated by :func:`dense_batched`: the plain dense
    implementation that ``benchmarks/train_speed.py --dense`` and ``benchmarks/startup.py`` measure against."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.latent_dim = model.latent_dim

    def prepare(self, context: SceneContext, samples: int) -> SceneContext:
        """Each window's edges and mask repeated for its ``samples`` rows."""
        return SceneContext(context.edges.repeat_interleave(samples, 0), context.mask.repeat_interleave(samples, 0))

    def forward(self, z: Tensor, t: Tensor, context: SceneContext) -> Tensor:
        return dense_batched(self.model, z, t, context.edges, context.mask)
