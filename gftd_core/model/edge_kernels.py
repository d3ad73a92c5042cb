"""Mish and its slope on the GAT's edge hidden layer: an eager blockwise path and a fused kernel.

``φ = Mish(A + c)`` and ``Mish'(A + c)`` over ``(W, S, N, N, H)`` is the largest elementwise job
of a sampling step: about a dozen passes over ``B·N²·H`` values, one per torch operation.
:func:`torch.compile` fuses them into one vectorised loop, 1.5-4 × faster than the eager path from
about 10⁵ values up (``benchmarks/results/edge_kernel.md``). Compiling
costs seconds (tracing, then inductor's C++ build), so only tensors of at least
:data:`FUSE_MIN_ELEMENTS` take the fused kernel, and only once the process has pushed
:data:`COMPILE_AFTER_ELEMENTS` values through the eager path: a single ``gftd sample`` (a few hundred
million values) never pays for a compilation it cannot earn back, an evaluation compiles after its
first few large windows. The compiled code lands in inductor's on-disk cache, which
:func:`~gftd_core.host.runtime.configure_compile_cache` keeps in a persistent per-user folder, so it is
built once per machine and later processes only trace. ``GFTD_COMPILE=1`` compiles at the first large
call, ``GFTD_COMPILE=0`` never; a failed compilation (no working C++ compiler, say) warns once and falls
back to the eager path. Both paths compute the same closed forms, equal to float32 rounding.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable

import torch
from torch import Tensor

from gftd_core.host.runtime import COMPILE_ENV, check_compile_env, configure_compile_cache

__all__ = ["COMPILE_ENV", "check_compile_env", "fused_enabled", "mish_with_slope", "mish_slope", "tanh_softplus"]

FUSE_MIN_ELEMENTS = 1 << 16
"""Edge hidden layers with at least this many values use the fused kernel, smaller ones the blockwise eager
path (docs/choices.md, "The fused edge kernel from 2¹⁶ values")."""

COMPILE_AFTER_ELEMENTS = 3 << 30
"""With ``GFTD_COMPILE`` unset, the eager edge-layer values a process computes before it compiles.

Compiling is a fixed cost per process (less from inductor's cache) and the fused kernel saves a roughly
constant time per value, so the kernel compiles once the values already seen say the process is long
enough for the saving to repay the compile (docs/choices.md, "When the fused edge kernel compiles")."""

_eager_work: list[int] = [0]
"""Edge-layer values this process computed on the eager path (what :data:`COMPILE_AFTER_ELEMENTS` counts)."""

EDGE_BLOCK = 1 << 16
"""Elements per block of the eager path's elementwise passes (256 KiB of float32)."""

_broken: list[str] = []
"""Why the fused kernel failed in this process (empty while it works or was never tried)."""


def tanh_softplus(x: Tensor) -> tuple[Tensor, Tensor]:
    """``σ = sigmoid(x)`` and ``tanh(softplus(x)) = σ(1 + s) / (1 + s²)`` with ``s = 1 - σ`` (exact).

    Mish from one vectorised sigmoid: ATen's CPU Mish goes through a slow ``log1p``.
    """
    sig = torch.sigmoid(x)
    s = torch.rsub(sig, 1.0)
    return sig, torch.addcmul(sig, sig, s).div_(s.square_().add_(1.0))


def mish_slope(x: Tensor, sig: Tensor, tsp: Tensor, out: Tensor) -> Tensor:
    """``Mish'(x) = tanh(softplus(x)) + x·σ·(1 - tanh²(softplus(x)))`` written into ``out``."""
    return torch.mul(tsp, tsp, out=out).neg_().add_(1.0).mul_(sig).mul_(x).add_(tsp)


def _phi(edge_pre: Tensor, node_part: Tensor) -> Tensor:
    """``Mish(A + c)`` in one expression (the fused kernel's source)."""
    pre = edge_pre[:, None] + node_part
    return pre * tanh_softplus(pre)[1]


def _phi_slope(edge_pre: Tensor, node_part: Tensor) -> tuple[Tensor, Tensor]:
    """``Mish(A + c)`` and ``Mish'(A + c)`` in one expression (the fused kernel's source)."""
    pre = edge_pre[:, None] + node_part
    sig, tsp = tanh_softplus(pre)
    return pre * tsp, mish_slope(pre, sig, tsp, out=torch.empty_like(pre))


@functools.cache
def _compiled(slope: bool) -> Callable[[Tensor, Tensor], Tensor | tuple[Tensor, Tensor]]:
    """One compiled kernel per variant, so that neither spends its recompilations on the other."""
    configure_compile_cache()
    return torch.compile(_phi_slope if slope else _phi, dynamic=True)


def worth_compiling(elements: int) -> bool:
    """Whether a fused-eligible call of ``elements`` values compiles now (else it runs eager, counted).

    ``GFTD_COMPILE=1``: always. Unset: once :data:`COMPILE_AFTER_ELEMENTS` eager values were computed in
    this process, or when a kernel was compiled already (``_compiled`` cached).
    """
    built = getattr(_compiled, "cache_info", None)
    if os.environ.get(COMPILE_ENV) == "1" or (built is not None and built().currsize):
        return True
    if _eager_work[0] >= COMPILE_AFTER_ELEMENTS:
        return True
    _eager_work[0] += elements
    return False


def fused_enabled(elements: int) -> bool:
    """Whether an edge hidden layer of ``elements`` values takes the fused kernel."""
    return elements >= FUSE_MIN_ELEMENTS and os.environ.get(COMPILE_ENV, "1") != "0" and not _broken


def _blockwise(edge_pre: Tensor, node_part: Tensor, slope: bool) -> tuple[Tensor, Tensor | None]:
    """The eager path, in blocks of about :data:`EDGE_BLOCK` elements of (window, sample) rows.

    The dozen elementwise passes of a block stay in cache and only the results take fresh memory.
    """
    windows, samples, n, _, hid = node_part.shape
    phi = edge_pre.new_empty(windows, samples, n, n, hid)
    deriv = torch.empty_like(phi) if slope else None
    rows = max(1, EDGE_BLOCK // (n * n * hid))
    win_step, sample_step = max(1, rows // samples), min(samples, rows)
    for w0 in range(0, windows, win_step):
        for s0 in range(0, samples, sample_step):
            block = (slice(w0, w0 + win_step), slice(s0, s0 + sample_step))
            pre = edge_pre[block[0], None] + node_part[block]
            sig, tsp = tanh_softplus(pre)
            if deriv is not None:
                mish_slope(pre, sig, tsp, out=deriv[block])
            torch.mul(pre, tsp, out=phi[block])
    return phi, deriv


@torch.no_grad()
def mish_with_slope(
    edge_pre: Tensor, node_part: Tensor, slope: bool, fused: bool | None = None
) -> tuple[Tensor, Tensor | None]:
    """``Mish(A + c)`` and, if ``slope``, ``Mish'(A + c)``, as ``(W, S, N, N, H)``, without autograd.

    ``A`` is ``(W, N, N, H)``, ``c`` ``(W, S, N, 1, H)``. ``fused`` forces a path (tests);
    None chooses by size (:func:`fused_enabled`).
    """
    windows, samples, n, _, hid = node_part.shape
    if fused is None:
        elements = windows * samples * n * n * hid
        fused = fused_enabled(elements) and worth_compiling(elements)
    if fused:
        try:
            out = _compiled(slope)(edge_pre, node_part)
            return out if slope else (out, None)
        except Exception as err:  # noqa: BLE001 - inductor raises many types when it cannot build
            _broken.append(f"{type(err).__name__}: {err}".splitlines()[0])
            warnings.warn(
                f"gftd: the fused edge kernel failed to compile ({_broken[-1]}); using the eager path. "
                f"Set {COMPILE_ENV}=0 to skip the attempt.",
                RuntimeWarning,
                stacklevel=2,
            )
    return _blockwise(edge_pre, node_part, slope)
