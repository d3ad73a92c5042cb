"""``torch.compile`` for gftd's hot calls: the training loss and the denoiser inside the guided sampler.

Both run thousands of small operations per step; at a few agents their per-call overhead costs
more than their arithmetic, and inductor fuses the elementwise work into generated loops. A call
is traced once per shape class (``dynamic=True``: one graph for most sizes, plus dynamo's
specialisations of sizes 0 and 1), and its compiled code lands in the per-user inductor cache
(:func:`~gftd_core.host.runtime.configure_compile_cache`), so a second process on the machine
skips most of the warm-up. Where the compiler backend fails (no working C++ compiler, say), the
call warns once and runs eager from then on; any other error is the call's own and is raised.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import torch
from torch import Tensor, nn

from gftd_core.host.runtime import configure_compile_cache

BACKEND: Any = "inductor"
"""The ``torch.compile`` backend (tests use dynamo's cheaper ``eager`` one)."""


class CompiledCall:
    """``fn`` called through ``torch.compile(dynamic=True)``; eager, after one warning, once the backend fails.

    ``what`` names the call and ``fallback`` says what happens then, in the warning:
    ``"gftd: torch.compile of {what} failed (cause); {fallback}"``.
    """

    def __init__(self, fn: Callable[..., Any], what: str, fallback: str) -> None:
        configure_compile_cache()
        self.eager = fn
        self.compiled = torch.compile(fn, dynamic=True, backend=BACKEND)
        self.what, self.fallback = what, fallback
        self.failure: str | None = None
        """Why compiling failed (None while it works)."""

    def __call__(self, *args: Any) -> Any:
        if self.failure is None:
            try:
                return self.compiled(*args)
            except torch._dynamo.exc.BackendCompilerFailed as err:
                cause = getattr(err, "inner_exception", None) or err
                self.failure = f"{type(cause).__name__}: {cause}".strip().splitlines()[0]
                warnings.warn(
                    f"gftd: torch.compile of {self.what} failed ({self.failure}); {self.fallback}",
                    RuntimeWarning,
                    stacklevel=2,
                )
        return self.eager(*args)


@contextlib.contextmanager
def frozen(params: tuple[nn.Parameter, ...]) -> Iterator[None]:
    """``params`` marked as needing no gradient for the block, then restored.

    A compiled graph differentiates every input that requires a gradient: the sampler asks only for
    ∇_{z_t}, and eager autograd skips the parameters' gradients by itself, a traced backward does not.
    """
    live = [p for p in params if p.requires_grad]
    for p in live:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in live:
            p.requires_grad_(True)


class CompiledDenoiser:
    """A :class:`~gftd_core.host.denoiser.Denoiser` whose two ε calls run through ``torch.compile``.

    What the guided sampler reads of a denoiser: :meth:`prepare` and ``latent_dim`` pass through
    (``prepare`` runs once per sampling call, eager); ``__call__`` and :meth:`forward_fast_jacobian`
    are one compiled function, with the denoiser's parameters frozen while it runs (:func:`frozen`), so
    a guided step's traced backward computes ∇_{z_t} alone. Same values and gradients as the eager
    denoiser, to float rounding. One instance serves every step count of a predictor, so its graphs
    are traced once.
    """

    def __init__(self, denoiser: nn.Module) -> None:
        self.denoiser = denoiser
        self.latent_dim: int = denoiser.latent_dim
        self._params = tuple(denoiser.parameters())
        self._call = CompiledCall(self._epsilon, "the denoiser", "sampling continues without it (compile off)")

    def _epsilon(self, z_t: Tensor, t: Tensor, cond: Any, fast: bool) -> Tensor:
        return self.denoiser.forward_fast_jacobian(z_t, t, cond) if fast else self.denoiser(z_t, t, cond)

    @property
    def failure(self) -> str | None:
        """Why compiling failed (None while it works)."""
        return self._call.failure

    def prepare(self, context: Any, samples: int) -> Any:
        return self.denoiser.prepare(context, samples)

    def __call__(self, z_t: Tensor, t: Tensor, cond: Any) -> Tensor:
        with frozen(self._params):
            return self._call(z_t, t, cond, False)

    def forward_fast_jacobian(self, z_t: Tensor, t: Tensor, cond: Any) -> Tensor:
        with frozen(self._params):
            return self._call(z_t, t, cond, True)
