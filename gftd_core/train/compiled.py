"""Training through ``torch.compile``: the loss as one traced graph, forward and backward.

A training step of the GAT runs a few thousand small operations; at the agent counts of ETH/UCY
batches, their per-call overhead costs as much as their arithmetic. ``torch.compile`` (inductor)
traces the loss once per batch shape class (``dynamic=True``: one graph for most agent counts, a
few specialisations) and fuses the elementwise work into generated loops. The graph GAT training
takes (:meth:`~gftd_core.model.gat.EdgeHidden.with_autograd`) is made of traceable operations only.
Compiled graphs land in the per-user inductor cache (:func:`~gftd_core.host.runtime.configure_compile_cache`),
so a second run on the machine skips most of the warm-up.
"""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torch import Tensor, nn

from gftd_core.host.runtime import configure_compile_cache

BACKEND = "inductor"
"""The ``torch.compile`` backend (tests use a cheaper one)."""


class CompiledLoss:
    """``module`` called through ``torch.compile``; at the first compiler failure it warns once and stays eager.

    Errors of the loss itself (bad shapes, say) are raised as they are: only a failure of the compiler
    backend (no working C++ compiler, for one) falls back.
    """

    def __init__(self, module: nn.Module) -> None:
        configure_compile_cache()
        self.eager = module
        self.compiled = torch.compile(module, dynamic=True, backend=BACKEND)
        self.failure: str | None = None
        """Why compiling failed (None while it works)."""

    def __call__(self, *args: Any) -> Tensor:
        if self.failure is None:
            try:
                return self.compiled(*args)
            except torch._dynamo.exc.BackendCompilerFailed as err:
                cause = getattr(err, "inner_exception", None) or err
                self.failure = f"{type(cause).__name__}: {cause}".strip().splitlines()[0]
                warnings.warn(
                    f"gftd: torch.compile of the training loss failed ({self.failure}); training continues "
                    "without it (compile=false)",
                    RuntimeWarning,
                    stacklevel=2,
                )
        return self.eager(*args)
