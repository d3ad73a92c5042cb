"""The contracts of condition operators and selectors, checked on synthetic data.

:func:`check_conditioner` builds a registered conditioner and checks, on the synthetic step
context of :func:`~gftd_core.testing.synthetic.make_step_context` (whose problem carries the
decoder's history and final-frame maps):

1. ``strict_parameters`` and ``documented``, as for guidance terms;
2. ``shape_and_finite``: at the first, a middle and the last reverse step ``apply(z_prev, ctx)``
   returns a finite tensor of ``z_prev``'s shape;
3. ``independent_rows``: changing one row's ``z_prev`` changes no other row's output (the same
   generator seed on both calls);
4. ``padding_untouched``: padded agents come out as they went in;
5. ``draws``: a conditioner with a ``draw(ax, view)`` method draws onto a fresh matplotlib Axes
   without error (:func:`~gftd_core.testing.drawing.check_draw`).

:func:`check_selector` builds a registered selector and checks ``strict_parameters``,
``documented``, an integer ``candidates`` of at least 2, and that ``selector(samples, agent_mask, k)``
returns a finite ``(W, k, N, T, 2)`` tensor, the same on a second call.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from gftd_core.host.errors import GftdError, ParameterError
from gftd_core.host.guidance import StepContext
from gftd_core.host.registry import Component
from gftd_core.testing.drawing import check_draw
from gftd_core.testing.synthetic import DEFAULT_STEP, SAMPLING_STEPS, make_step_context

Build = Callable[[], Any]


def _require(condition: object, message: str) -> None:
    if not condition:
        raise AssertionError(message)


def _builder(component: Component, params: Mapping[str, Any]) -> Build:
    def build() -> Any:
        try:
            return component.create(**params)
        except (GftdError, TypeError) as exc:
            raise AssertionError(f"cannot be built from parameters {dict(params)}: {exc}") from None

    return build


def _strict_and_documented(component: Component, params: Mapping[str, Any]) -> None:
    """Unknown parameter names are refused; the factory and its parameter model have docstrings."""
    _builder(component, params)()
    try:
        component.validate({**params, "no_such_parameter": 1})
    except ParameterError:
        pass
    else:
        raise AssertionError(
            f"parameter model {component.params.__name__} accepts unknown parameters: "
            "set model_config = ConfigDict(extra='forbid')"
        )
    name = getattr(component.factory, "__qualname__", repr(component.factory))
    _require(component.description, "no description: give the factory a docstring or pass description=")
    _require((component.factory.__doc__ or "").strip(), f"factory {name} has no docstring")
    _require((component.params.__doc__ or "").strip(), f"parameter model {component.params.__name__} has no docstring")


def _apply(op: Any, z_prev: Tensor, ctx: StepContext) -> Tensor:
    """``op.apply`` with a fresh generator of seed 0, so that two calls draw the same noise."""
    out = op.apply(z_prev.clone(), replace(ctx, generator=torch.Generator().manual_seed(0)))
    _require(
        isinstance(out, Tensor) and out.shape == z_prev.shape,
        f"apply(z_prev, ctx) must return a tensor of z_prev's shape {tuple(z_prev.shape)}",
    )
    return out.detach()


def _conditioner_checks(op: Any, seed: int) -> None:
    for step in (SAMPLING_STEPS - 1, DEFAULT_STEP, 0):
        ctx = make_step_context(step=step, seed=seed)
        z_prev = torch.randn(ctx.z_t.shape, generator=torch.Generator().manual_seed(seed + 1))
        out = _apply(op, z_prev, ctx)
        _require(bool(torch.isfinite(out).all()), f"apply returned NaN or inf at step {step}")
        padded = ~ctx.problem.agent_mask
        _require(
            torch.equal(out[padded], z_prev[padded]),
            f"apply changed padded agents at step {step}: leave rows of problem.agent_mask False alone",
        )
        moved = z_prev.clone()
        moved[0] += 1.0
        again = _apply(op, moved, ctx)
        _require(
            torch.allclose(again[1:], out[1:], rtol=1e-5, atol=1e-6),
            f"changing row 0 of z_prev changed other rows' output at step {step}: operate row by row",
        )


def check_conditioner(component: Component, params: Mapping[str, Any] | None = None, seed: int = 0) -> None:
    """Run the conditioner contract (module doc) on a registered conditioner; AssertionError names the break."""
    chosen = dict(params or {})
    try:
        _strict_and_documented(component, chosen)
        op = _builder(component, chosen)()
        _conditioner_checks(op, seed)
        if callable(getattr(op, "draw", None)):
            check_draw(op, make_step_context(seed=seed))
    except AssertionError as exc:
        raise AssertionError(
            f"conditioner '{component.name}' from {component.provider} breaks the contract: {exc}"
        ) from None


def check_selector(component: Component, params: Mapping[str, Any] | None = None, seed: int = 0) -> None:
    """Run the selector contract (module doc) on a registered selector; AssertionError names the break."""
    chosen = dict(params or {})
    try:
        _strict_and_documented(component, chosen)
        selector = _builder(component, chosen)()
        m = selector.candidates
        _require(isinstance(m, int) and m >= 2, f"candidates must be an integer >= 2, got {m!r}")
        gen = torch.Generator().manual_seed(seed)
        samples = torch.randn(2, m, 3, 20, 2, generator=gen)
        agent_mask = torch.tensor([[True, True, False], [True, True, True]])
        samples[0, :, 2] = 0
        out = selector(samples, agent_mask, 2)
        _require(isinstance(out, Tensor) and out.shape == (2, 2, 3, 20, 2), "selector must return (W, k, N, T, 2)")
        _require(bool(torch.isfinite(out).all()), "selector returned NaN or inf")
        _require(torch.equal(out, selector(samples, agent_mask, 2)), "selector is not deterministic")
    except AssertionError as exc:
        raise AssertionError(
            f"selector '{component.name}' from {component.provider} breaks the contract: {exc}"
        ) from None
