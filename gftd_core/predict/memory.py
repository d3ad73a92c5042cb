"""The memory bound of one guided sampling step: the estimate and its default limit (docs/reliability.md)."""

from __future__ import annotations

DEFAULT_MAX_MEMORY_GIB = 4.0
"""Bound on the estimated memory of one guided step (:func:`sampling_memory_bytes`); see docs/reliability.md."""

EDGE_BYTES_PER_HIDDEN = 14
EDGE_BYTES_FIXED = 100
PAIR_FRAME_BYTES = 24
"""Measured bytes per (sample, agent, agent) edge: per hidden unit (the GAT's φ, Mish' and block
temporaries), fixed (attention), and per frame of a pairwise guidance term such as ``rep``."""


def sampling_memory_bytes(agents: int, samples: int, hidden: int, frames: int = 20) -> int:
    """Estimated peak memory of one guided sampling step of one window, in bytes.

    ``samples × agents² × (14·hidden + 100 + 24·frames)``: the GAT keeps ``(K, N, N, hidden)``
    tensors (φ and its slope) for the guidance gradient, and a pairwise term such as ``rep``
    ``(K, N, N, frames)`` ones. Fitted to peak RSS on CPU (docs/reliability.md); an upper bound there.
    """
    per_edge = EDGE_BYTES_PER_HIDDEN * hidden + EDGE_BYTES_FIXED + PAIR_FRAME_BYTES * frames
    return samples * agents * agents * per_edge
