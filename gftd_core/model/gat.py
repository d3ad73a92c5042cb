"""The GAT denoiser ε_θ(z_t, t, E) (paper §IV "Framework Architecture", *Denoise Module*, Fig. 2).

Sizes follow §V-A *Implementation Details*: three GAT layers, hidden size 128,
feed-forward blocks that are two-layer Mish MLPs with post-layer-norm. With
``H = hidden``, ``L = layers``, ``h = heads``, ``D = latent_dim``, ``T = time_embed_dim``
(the edge hidden layer φ below has ``edge_hidden`` values where set, else ``H``: the one size
whose work grows with the agents squared):

1. time: sinusoidal embedding of ``t`` (``T``) through an MLP ``T → T → T``;
2. nodes: ``n^i = MLP_node([z_t^i ‖ τ(t)])``, ``D + T → H → H``;
3. edges (paper: ``E_t^{ij} = concat{E^{ij}, x_t^i}``):
   ``e^{ij} = W_2 φ^{ij} + b_2`` with ``φ^{ij} = Mish(W_e E^{ij} + W_n n^i + b_1)``
   (the first layer on the concatenation, split into its two column blocks);
4. processor: ``L`` GAT layers (paper Eqs. for ``α_t^{ij}`` and ``e_t^{ij}``, GATv1 with an edge
   term), each head ``k``::

       s^{ij} = LeakyReLU_0.2(a_dst·W_k x^i + a_src·W_k x^j + w_k·e^{ij}),  α^{ij} = softmax_j s^{ij}
       x^i ← LN(x^i + ‖_k Σ_j α^{ij} (W_k x^j + V_k e^{ij})),            x ← LN(x + FF(x))

5. head: ``ε̂ = z_t + MLP_out(x)``, ``H → H → D`` ("map the nodes to the same dimensions as
   x_t and add residual connection").

Graph: ``edges[w, i, j]`` is agent ``j`` seen from agent ``i`` (:mod:`gftd_core.data.edges`);
agent ``i`` attends over every real agent ``j`` of its window, itself included (the self loop
keeps each real agent's softmax well defined), or, with ``radius``, over those within that
distance: a far agent then changes nothing of the others' ε, whatever its distance (the paper's
dense graph is ``radius=None``). Pairs with a padding agent get zero attention,
so padding never reaches a real agent; a padding agent gets zero attention too and a finite,
meaningless output. Padding latents are read as 0 and their edges as 0, so non-finite garbage
there is harmless.

Efficiency (exact re-arrangements, not approximations; ``tests/test_gat.py`` checks values and
every gradient against a dense per-edge evaluation):

* folding: ``e^{ij}`` enters the processor only linearly (``w·e``, ``V e``), so the edge MLP's
  output layer folds into per-layer vectors ``u = W_2^T w`` and matrices ``M = V W_2``:
  ``Σ_j α^{ij} V e^{ij} = M Σ_j α^{ij} φ^{ij} + V b_2`` for a real agent (``Σ_j α^{ij} = 1``);
* :meth:`GATDenoiser.prepare`, once per sampling run or training batch, computes
  ``A = W_e E + b_1`` at window granularity ``(W, N, N, H)`` (broadcast over the ``samples``
  rows by a view inside ``forward``), the masks and the parameter-only folds;
* a step forms φ and ``Mish'`` once (:func:`~gftd_core.model.edge_kernels.mish_with_slope`: blockwise
  in cache, or one fused compiled kernel on large scenes); φ is read by
  the edge logits of all layers (one matmul) and by one ``α``-weighted sum per layer. The
  backward to ``z_t`` reads φ and the stored slope but never forms a ``(B, N, N, H)`` gradient
  (:class:`EdgeHidden`). These custom autograd functions are first-order only;
* training (a condition prepared with autograd on) instead differentiates φ by ordinary autograd:
  every parameter's gradient is wanted there, and one Mish backward for all read-outs costs less
  than a parameter gradient per read-out. A call traced by ``torch.compile`` (training's or the
  sampler's ``compile``) takes the same graph: it is made of traceable operations only, and inductor
  fuses its elementwise passes itself.

Guidance may ask for less: :meth:`GATDenoiser.forward_fast_jacobian` gives the same ε through a
graph that holds the edge path constant (the one approximation here, of the Jacobian only), so a
guided step's backward runs through the node work alone.

FLOPs per forward step (a multiply-add counts 2; defaults in brackets; with ``edge_hidden`` set,
the per-edge ``H`` and one ``H`` of ``W_n`` and ``M`` are that width):

* per edge ``(b, i, j)``: ``2·H·L·(2h + 1)`` in matmuls [2 304] plus about a dozen elementwise
  operations on ``H`` values for ``A + W_n n^i``, Mish and its slope, plus ``O(L·h)`` for the
  logits and softmax; folding saves the ``2·H²·(L + 1)`` [131 072] of applying ``W_2`` and ``V``
  to every edge;
* per node ``(b, i)``: ``2·H·(D + T) + 4·H² + L·(8·H² + 4·H) + 2·H·(H + D)`` [513 536]: the node
  MLP, ``W_n n^i``, per layer ``W``, ``M``, the FF block, then the output head;
* per row: the time MLP ``4·T²`` [16 384].

The backward pass to ``z_t`` costs about the same matmul FLOPs again and no per-edge
elementwise pass; the fast Jacobian's backward costs the node matmuls only. In FLOPs the node work
dominates up to about N = 130 agents; in time the memory-bound per-edge passes weigh more
(``benchmarks/denoiser_speed.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.model.edge_kernels import mish_slope, mish_with_slope, tanh_softplus

MASKED_LOGIT = -1e9
"""Logit given to pairs with a padding agent: finite, so a row with no real pair stays NaN-free."""

LEAKY_SLOPE = 0.2
"""Negative slope of the LeakyReLU in the attention logits (GAT's value)."""


class GATParams(BaseModel):
    """Parameters of :class:`GATDenoiser` (defaults: paper §V-A *Implementation Details*)."""

    model_config = ConfigDict(extra="forbid")

    latent_dim: int = Field(8, ge=1, description="size D of an agent's latent (PCA) vector")
    hidden: int = Field(128, ge=1, description="hidden size H of nodes and blocks, and of edges unless edge_hidden")
    edge_hidden: int | None = Field(
        None, ge=1, description="size of the edge hidden layer φ^{ij} (None: hidden); its work grows as N²"
    )
    layers: int = Field(3, ge=1, description="number of stacked GAT layers")
    heads: int = Field(1, ge=1, description="attention heads per GAT layer; must divide hidden")
    edge_dim: int = Field(6, ge=1, description="size of the edge features E^{ij}")
    time_embed_dim: int = Field(64, ge=2, description="size T of the sinusoidal time embedding; even")
    max_timesteps: int = Field(1000, ge=1, description="trained timesteps; t must lie in [0, this)")
    radius: float | None = Field(
        None, gt=0, description="interaction radius in metres: farther pairs get no attention (None: every pair)"
    )

    @model_validator(mode="after")
    def _check_sizes(self) -> GATParams:
        if self.hidden % self.heads:
            raise ValueError(f"hidden ({self.hidden}) must be a multiple of heads ({self.heads})")
        if self.time_embed_dim % 2:
            raise ValueError(f"time_embed_dim ({self.time_embed_dim}) must be even")
        return self

    @property
    def edge_width(self) -> int:
        """Values per edge of the hidden layer φ^{ij}: ``edge_hidden``, else ``hidden``."""
        return self.edge_hidden or self.hidden


@dataclass(frozen=True)
class GATCondition:
    """What :meth:`GATDenoiser.prepare` returns: step-independent tensors for ``W`` windows.

    ``edge_pre``: ``(W, N, N, H)`` ``W_e E^{ij} + b_1``; ``pad_pairs``: ``(W, 1, 1, N, N)`` bool,
    ``True`` where ``i`` or ``j`` is padding or the pair lies beyond the radius;
    ``real``: ``(W, 1, N, 1)`` bool agent mask;
    ``logit_vec`` ``(H, L·h)`` and ``logit_bias`` ``(L·h,)``: folded edge-logit terms of all
    layers (layer-major); ``messages``: per layer ``(M (H, h·H), V b_2 (H,))``, ``M`` block-diagonal over heads.
    ``carries_grad`` (set at construction, read every step): whether the folded terms hold parameter
    gradients, i.e. the condition was prepared with autograd on (training).
    """

    edge_pre: Tensor
    pad_pairs: Tensor
    real: Tensor
    logit_vec: Tensor
    logit_bias: Tensor
    messages: tuple[tuple[Tensor, Tensor], ...]
    samples: int
    carries_grad: bool = field(init=False)

    def __post_init__(self) -> None:
        folded = (self.edge_pre, self.logit_vec, self.logit_bias, *(t for pair in self.messages for t in pair))
        object.__setattr__(self, "carries_grad", any(t.requires_grad for t in folded))

    @property
    def windows(self) -> int:
        return int(self.edge_pre.shape[0])


def sinusoidal_embedding(t: Tensor, dim: int) -> Tensor:
    """DDPM/Transformer sinusoidal embedding of timesteps ``(B,)`` -> ``(B, dim)`` (``dim`` even)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / half)
    angles = t.to(freqs.dtype)[:, None] * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class _Mish(torch.autograd.Function):
    """Mish ``x·tanh(softplus(x))`` (§V-A) with the same values and gradient as ATen's, faster."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:
        sig, tsp = tanh_softplus(x)
        ctx.save_for_backward(x, sig, tsp)
        return x * tsp

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad: Tensor) -> Tensor:
        x, sig, tsp = ctx.saved_tensors
        return mish_slope(x, sig, tsp, out=torch.empty_like(x)).mul_(grad)


class Mish(nn.Module):
    """Mish activation module backed by :class:`_Mish`."""

    def forward(self, x: Tensor) -> Tensor:
        return _Mish.apply(x)


class _SlopeHub(torch.autograd.Function):
    """The one backward read of the stored slope: the gradient to ``c`` of every read-out of φ.

    Each read-out's ``∂/∂c`` has the form ``Σ_r U_r ⊙ (T_r @ slope)`` per (row, agent), with a
    ``(k, N)`` weight ``T`` and a ``(k, H)`` coefficient ``U`` of its own. The read-outs' backward
    passes only append their ``(T, U)`` to ``pending`` and send a zero to ``token`` (this node's
    output, an input of every read-out); autograd runs this node after all of them, and it reads
    the slope once for all: one ``(R, N) @ (N, H)`` product instead of ``R`` passes of ``(1, N)``.
    """

    @staticmethod
    def forward(ctx: Any, c: Tensor, slope: Tensor, pending: list[tuple[Tensor, Tensor]]) -> Tensor:
        ctx.save_for_backward(slope)
        ctx.pending = pending
        return c.new_zeros(())

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, _: Tensor) -> tuple[Tensor | None, ...]:
        (slope,) = ctx.saved_tensors
        weights, coefs = zip(*ctx.pending, strict=True)
        ctx.pending.clear()
        summed = torch.cat(weights, dim=-2) @ slope
        return (summed.mul_(torch.cat(coefs, dim=-2))).sum(-2), None, None


class _EdgeReduce(torch.autograd.Function):
    """``w @ φ`` per (row, agent), ``(k, N) @ (N, H)``, for ``φ = Mish(A + c)``.

    Backward: to ``w`` (reads φ); to ``c`` it is ``Σ_k G_k ⊙ (w_k @ slope)``, left to
    :class:`_SlopeHub` as ``(T, U) = (w, G)``, so the ``(B, N, N, H)`` gradient of φ is never formed.
    """

    @staticmethod
    def forward(ctx: Any, w: Tensor, token: Tensor, phi: Tensor, pending: list) -> Tensor:
        ctx.save_for_backward(w, phi)
        ctx.pending = pending
        return w @ phi

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        w, phi = ctx.saved_tensors
        ctx.pending.append((w, grad))
        grad_w = grad @ phi.transpose(-1, -2) if ctx.needs_input_grad[0] else None
        return grad_w, grad.new_zeros(()), None, None


class _EdgeProject(torch.autograd.Function):
    """``φ @ u`` per edge, ``(H,) @ (H, m)``, for ``φ = Mish(A + c)``.

    Backward: to ``c`` only, ``Σ_m u_m ⊙ (G_m^T @ slope)``, left to :class:`_SlopeHub` as
    ``(T, U) = (G^T, u^T)``; ``u`` is a constant here (a condition prepared without gradients).
    """

    @staticmethod
    def forward(ctx: Any, u: Tensor, token: Tensor, phi: Tensor, pending: list) -> Tensor:
        ctx.save_for_backward(u)
        ctx.pending = pending
        return phi @ u

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        (u,) = ctx.saved_tensors
        weights = grad.transpose(-1, -2)
        ctx.pending.append((weights, u.T.expand(*weights.shape[:-1], u.shape[0])))
        return None, grad.new_zeros(()), None, None


@dataclass(frozen=True)
class EdgeHidden:
    """``φ^{ij} = Mish(A^{ij} + c^i)`` of one forward pass (``A = W_e E + b_1``, ``c = W_n n``).

    Two graphs, one value. :meth:`build` (sampling and guidance, where only ``∇_{z_t}`` is asked for)
    stores φ as a constant ``(B, N, N, H)``; its linear read-outs :meth:`reduce` and :meth:`project`
    carry the exact gradients to the read-out weights ``w`` directly and to ``c`` through one read of
    the stored slope for all read-outs (:class:`_SlopeHub`), never forming a ``(B, N, N, H)`` gradient.
    :meth:`with_autograd` (training: the condition carries parameter gradients; any call ``torch.compile``
    traces) builds φ with ordinary autograd, so the gradients of every read-out meet in one Mish backward
    and reach ``A`` and the folded parameters; it uses only traceable operations.
    ``slope`` and ``token`` are None when no stored-slope gradient can be asked for.
    """

    phi: Tensor
    slope: Tensor | None
    token: Tensor | None
    pending: list[tuple[Tensor, Tensor]]

    @classmethod
    def build(cls, edge_pre: Tensor, node_part: Tensor) -> EdgeHidden:
        """From ``A`` ``(W, N, N, H)`` (no gradient) and ``c`` ``(B, N, H)``; ``A`` broadcasts over samples (a view)."""
        b, n, hid = node_part.shape
        grad = torch.is_grad_enabled() and node_part.requires_grad
        c = node_part.detach().view(edge_pre.shape[0], -1, n, 1, hid)
        phi, slope = mish_with_slope(edge_pre.detach(), c, slope=grad)
        pending: list[tuple[Tensor, Tensor]] = []
        if slope is None:
            return cls(phi.view(b, n, n, hid), None, None, pending)
        slope = slope.view(b, n, n, hid)
        token = _SlopeHub.apply(node_part, slope, pending)
        return cls(phi.view(b, n, n, hid), slope, token, pending)

    @classmethod
    def with_autograd(cls, edge_pre: Tensor, node_part: Tensor) -> EdgeHidden:
        """φ from ``A`` and ``c`` as :meth:`build` takes them, differentiable in both by autograd."""
        b, n, hid = node_part.shape
        pre = edge_pre[:, None] + node_part.view(edge_pre.shape[0], -1, n, 1, hid)
        return cls(_Mish.apply(pre).view(b, n, n, hid), None, None, [])

    def reduce(self, w: Tensor) -> Tensor:
        """``Σ_j w[b, i, k, j] φ^{ij}`` as ``(B, N, k, H)`` for weights ``w`` ``(B, N, k, N)``."""
        if self.slope is None:
            return w @ self.phi
        return _EdgeReduce.apply(w, self.token, self.phi, self.pending)

    def project(self, u: Tensor) -> Tensor:
        """``φ^{ij} @ u`` as ``(B, N, N, m)`` for ``u`` ``(H, m)``."""
        if self.slope is None:
            return self.phi @ u
        return _EdgeProject.apply(u, self.token, self.phi, self.pending)


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    """Two-layer MLP with Mish (§V-A)."""
    return nn.Sequential(nn.Linear(inp, hidden), Mish(), nn.Linear(hidden, out))


class FeedForward(nn.Module):
    """Post-layer-norm feed-forward block ``LN(x + MLP(x))`` with a two-layer Mish MLP (§V-A)."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.mlp = mlp(hidden, hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(x + self.mlp(x))


def masked_softmax(logits: Tensor, pad_pairs: Tensor) -> Tensor:
    """Softmax over ``j`` of ``(B, h, N, N)`` logits restricted to real pairs.

    ``pad_pairs`` is ``(W, 1, 1, N, N)``; rows are window-major, so the mask broadcasts over the
    samples of a window through a view. Rows without a real pair get all-zero attention.
    """
    w = pad_pairs.shape[0]
    shaped = logits.reshape(w, -1, *logits.shape[1:])
    alpha = shaped.masked_fill(pad_pairs, MASKED_LOGIT).softmax(dim=-1).masked_fill(pad_pairs, 0.0)
    return alpha.view_as(logits)


class GATLayer(nn.Module):
    """One processor layer: edge-aware graph attention (paper Eqs. for α_t^{ij}, e_t^{ij}) + FF block."""

    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.proj = nn.Linear(hidden, hidden, bias=False)
        self.att_dst = nn.Parameter(torch.empty(heads, hidden // heads))
        self.att_src = nn.Parameter(torch.empty(heads, hidden // heads))
        self.att_edge = nn.Parameter(torch.empty(heads, hidden))
        self.edge_msg = nn.Linear(hidden, hidden, bias=False)
        self.norm = nn.LayerNorm(hidden)
        self.ff = FeedForward(hidden)
        for p in (self.att_dst, self.att_src, self.att_edge):
            nn.init.xavier_uniform_(p)

    def fold_logits(self, edge_out: nn.Linear) -> tuple[Tensor, Tensor]:
        """``(W_2^T w_k)`` as ``(h, H)`` and ``w_k·b_2`` as ``(h,)``: the edge logit term on ``φ``."""
        return self.att_edge @ edge_out.weight, self.att_edge @ edge_out.bias

    def fold_messages(self, edge_out: nn.Linear) -> tuple[Tensor, Tensor]:
        """``M = V W_2`` and ``V b_2`` ``(H,)``: the edge message term on ``φ`` (``H_e`` values, ``edge_hidden``).

        ``M`` is laid out block-diagonally as ``(H, h·H_e)``: head ``k``'s ``H/h`` output rows read only its
        own ``Σ_j α_k^{ij} φ^{ij}``, so one :func:`~torch.nn.functional.linear` applies every head's block
        (one plain matrix product with one head).
        """
        v, w_2 = self.edge_msg.weight, edge_out.weight
        rows = (v @ w_2).view(self.heads, -1, w_2.shape[1])
        return torch.block_diag(*rows.unbind(0)) if self.heads > 1 else rows[0], v @ edge_out.bias

    def forward(
        self,
        x: Tensor,
        edges: EdgeHidden,
        edge_logits: Tensor,
        pad_pairs: Tensor,
        messages: tuple[Tensor, Tensor],
        edge_jacobian: bool = True,
    ) -> Tensor:
        """Nodes ``x`` ``(B, N, H)``, φ, this layer's edge logits ``(B, h, N, N)`` and folded messages.

        ``edge_jacobian=False``: the attention weights reach the edge read-out as constants of the graph.
        """
        b, n, hid = x.shape
        wx = self.proj(x).view(b, n, self.heads, -1)
        s_dst = (wx * self.att_dst).sum(-1).transpose(1, 2)
        s_src = (wx * self.att_src).sum(-1).transpose(1, 2)
        logits = F.leaky_relu(s_dst[..., :, None] + s_src[..., None, :] + edge_logits, LEAKY_SLOPE)
        alpha = masked_softmax(logits, pad_pairs)
        from_nodes = (alpha @ wx.transpose(1, 2)).transpose(1, 2)
        mat, bias = messages
        weights = (alpha if edge_jacobian else alpha.detach()).transpose(1, 2)
        from_edges = F.linear(edges.reduce(weights).flatten(-2), mat)
        x = self.norm(x + (from_nodes.reshape(b, n, hid) + from_edges) + bias)
        return self.ff(x)


class GATDenoiser(Denoiser):
    """ε_θ(z_t, t, E) of §IV: node and edge MLP encoders, a GAT processor and a residual head."""

    def __init__(
        self,
        latent_dim: int = 8,
        hidden: int = 128,
        layers: int = 3,
        heads: int = 1,
        edge_dim: int = 6,
        time_embed_dim: int = 64,
        max_timesteps: int = 1000,
        radius: float | None = None,
        edge_hidden: int | None = None,
    ) -> None:
        super().__init__()
        self.params = GATParams(
            latent_dim=latent_dim,
            hidden=hidden,
            edge_hidden=edge_hidden,
            layers=layers,
            heads=heads,
            edge_dim=edge_dim,
            time_embed_dim=time_embed_dim,
            max_timesteps=max_timesteps,
            radius=radius,
        )
        self.latent_dim = latent_dim
        self.time_mlp = mlp(time_embed_dim, time_embed_dim, time_embed_dim)
        self.node_mlp = mlp(latent_dim + time_embed_dim, hidden, hidden)
        self.edge_in = nn.Linear(edge_dim + hidden, self.params.edge_width)
        self.edge_out = nn.Linear(self.params.edge_width, hidden)
        self.layers = nn.ModuleList(GATLayer(hidden, heads) for _ in range(layers))
        self.head = mlp(hidden, hidden, latent_dim)

    @property
    def interaction_radius(self) -> float | None:
        return self.params.radius

    def prepare(self, context: SceneContext, samples: int) -> GATCondition:
        """Step-independent work: ``W_e E + b_1`` per window, masks and the folded edge terms."""
        edges, mask = context.edges, context.mask
        w, n = mask.shape
        f = self.params.edge_dim
        if edges.shape != (w, n, n, f):
            raise ValueError(f"edges must be (W, N, N, {f}) = {(w, n, n, f)}, got {tuple(edges.shape)}")
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        weight = self.edge_in.weight
        real = mask.to(device=weight.device, dtype=torch.bool)
        pad_pairs = ~(real[:, :, None] & real[:, None, :])
        if self.params.radius is not None:  # E^{ij}[0] is the distance (gftd_core.data.edges)
            pad_pairs = pad_pairs | (edges[..., 0].to(weight.device) > self.params.radius)
        clean = edges.to(weight).masked_fill(pad_pairs[..., None], 0.0)
        logits = [layer.fold_logits(self.edge_out) for layer in self.layers]
        return GATCondition(
            edge_pre=F.linear(clean, weight[:, :f], self.edge_in.bias),
            pad_pairs=pad_pairs[:, None, None],
            real=real[:, None, :, None],
            logit_vec=torch.cat([vec for vec, _ in logits]).T,
            logit_bias=torch.cat([bias for _, bias in logits]),
            messages=tuple(layer.fold_messages(self.edge_out) for layer in self.layers),
            samples=samples,
        )

    def forward(self, z_t: Tensor, t: Tensor, cond: GATCondition) -> Tensor:
        """Predict ε for ``z_t`` ``(B, N, D)`` at timesteps ``t`` ``(B,)``; ``B = W × samples``."""
        return self._epsilon(z_t, t, cond, edge_jacobian=True)

    def forward_fast_jacobian(self, z_t: Tensor, t: Tensor, cond: GATCondition) -> Tensor:
        """:meth:`forward`'s values; the graph to ``z_t`` runs through the node path only.

        The edge hidden layer φ^{ij} = Mish(A^{ij} + W_n n^i) and the attention weights of its
        read-outs Σ_j α^{ij} φ^{ij} are constants of the graph, so the backward never touches a
        per-edge tensor: no stored slope, no ``(B, N, N, H)`` pass. Kept: every node path (node
        MLP, the node messages Σ_j α^{ij} W x^j with α's dependence on the nodes, the norms, FF
        blocks and head), so agents still see each other's gradients. Val: as accurate as the
        exact Jacobian (the sampling policy's ``fast_jacobian``).
        """
        return self._epsilon(z_t, t, cond, edge_jacobian=False)

    def _epsilon(self, z_t: Tensor, t: Tensor, cond: GATCondition, edge_jacobian: bool) -> Tensor:
        """ε of §IV; ``edge_jacobian=False`` holds the edge path constant in the graph (same values)."""
        self._check_inputs(z_t, t, cond)
        b, n, _ = z_t.shape
        z = torch.where(cond.real, z_t.reshape(cond.windows, cond.samples, n, -1), 0.0).view_as(z_t)
        tau = self.time_mlp(sinusoidal_embedding(t, self.params.time_embed_dim).to(z))
        x = self.node_mlp(torch.cat([z, tau[:, None].expand(-1, n, -1)], dim=-1))
        node_part = F.linear(x, self.edge_in.weight[:, self.params.edge_dim :])
        node_part = node_part if edge_jacobian else node_part.detach()
        if torch.compiler.is_compiling() or (torch.is_grad_enabled() and cond.carries_grad):
            edges = EdgeHidden.with_autograd(cond.edge_pre, node_part)
        else:
            edges = EdgeHidden.build(cond.edge_pre, node_part)
        edge_logits = (edges.project(cond.logit_vec) + cond.logit_bias).permute(0, 3, 1, 2)
        h = self.params.heads
        for i, (layer, messages) in enumerate(zip(self.layers, cond.messages, strict=True)):
            logits = edge_logits[:, i * h : (i + 1) * h]
            x = layer(x, edges, logits, cond.pad_pairs, messages, edge_jacobian=edge_jacobian)
        return z + self.head(x)

    def _check_inputs(self, z_t: Tensor, t: Tensor, cond: GATCondition) -> None:
        """Shapes against ``cond`` and timesteps against ``max_timesteps`` (not while ``torch.compile`` traces:
        a data-dependent test would split its graph; training draws the timesteps in range); one-line errors."""
        n = cond.edge_pre.shape[1]
        want = (cond.windows * cond.samples, n, self.latent_dim)
        if tuple(z_t.shape) != want:
            raise ValueError(f"z_t must be (W*samples, N, D) = {want}, got {tuple(z_t.shape)}")
        if tuple(t.shape) != (want[0],):
            raise ValueError(f"t must be ({want[0]},), got {tuple(t.shape)}")
        if not torch.compiler.is_compiling() and bool(((t < 0) | (t >= self.params.max_timesteps)).any()):
            raise ValueError(f"timesteps must lie in [0, {self.params.max_timesteps})")
