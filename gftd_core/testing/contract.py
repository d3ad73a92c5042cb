"""The contract every guidance term meets, checked on a synthetic step context.

:func:`check_guidance_term` runs each check of :data:`CHECKS` on a registered
guidance component and raises :class:`AssertionError` naming the term, its
provider, the check and the fix:

1. ``strict_parameters``: the parameter model has ``weight``/``start``/``stop``
   (subclass :class:`~gftd_core.host.guidance.TermParams`) and rejects unknown names.
2. ``documented``: a description, a factory docstring and a parameter-model docstring.
3. ``finite_per_row_loss``: at the first, a middle and the last reverse step
   ``loss(ctx)`` has shape ``(B,)``, one value per (window, sample) row, is
   finite and connected to ``ctx.z_t``, and ∇_{z_t} Σ_b L_b is finite; at the
   default step the gradient is non-zero somewhere (else the checks below
   would prove nothing).
4. ``weight_and_window``: L(weight=2) = 2 L(weight=1), and ``active(p)`` holds
   iff ``stop <= p <= start``.
5. ``independent_rows``: ∂L_b/∂z_t vanishes outside row b, and changing row b's
   latent and problem data changes no other row's loss or gradient.
6. ``padding_ignored``: garbage in padded agents, missing history frames and
   absent goals changes neither the loss nor the real agents' gradient, and
   padded agents get zero gradient.
7. ``energy_semantics``: a term with ``step_rule = "energy"`` (docs/guidance.md)
   has a loss ≥ 0 at every step, whose value on the clean sample does not
   depend on the schedule's step (ΠGDM's spread term vanishes there).
8. ``draws``: a term with a ``draw`` method draws onto a fresh matplotlib Axes
   without error (:func:`~gftd_core.testing.drawing.check_draw`); a term without
   one passes.

Parameters come from the caller or, failing that, from the first entry of
``json_schema_extra={"examples": [...]}`` in the parameter model's config
(:func:`example_params`), so a term that needs parameters (obstacles, say)
can be checked by code that does not know it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import torch
from torch import Tensor

from gftd_core.host.errors import GftdError, ParameterError
from gftd_core.host.guidance import Problem, StepContext
from gftd_core.host.joint import group_energy, joinable
from gftd_core.host.registry import Component
from gftd_core.testing.drawing import check_draw
from gftd_core.testing.synthetic import DEFAULT_STEP, SAMPLING_STEPS, context_at, make_step_context

WINDOW_FIELDS = ("weight", "start", "stop")
RTOL, ATOL = 1e-5, 1e-6


@dataclass(frozen=True)
class Case:
    """One guidance component under test with the parameters to build it from."""

    component: Component
    params: dict[str, Any]
    seed: int = 0

    def term(self, **override: Any) -> Any:
        """Build the term from ``params`` updated by ``override``."""
        values = {**self.params, **override}
        try:
            return self.component.create(**values)
        except (GftdError, TypeError) as exc:  # TypeError: a factory that does not take its parameters
            raise AssertionError(f"cannot be built from parameters {values}: {exc}") from None

    def context(self, step: int = DEFAULT_STEP) -> StepContext:
        return make_step_context(step=step, seed=self.seed)


def _require(condition: object, message: str) -> None:
    if not condition:
        raise AssertionError(message)


def _loss(term: Any, ctx: StepContext) -> Tensor:
    """``term.loss(ctx)``, checked to be a float tensor ``(B,)`` connected to ``ctx.z_t``."""
    loss = term.loss(ctx)
    rows = ctx.windows * ctx.samples
    shape = tuple(loss.shape) if isinstance(loss, Tensor) else type(loss).__name__
    _require(
        isinstance(loss, Tensor) and loss.shape == (rows,) and loss.is_floating_point(),
        f"loss(ctx) must be a float tensor with one value per (window, sample) row, shape ({rows},); got {shape}",
    )
    _require(
        loss.requires_grad,
        "loss is not connected to ctx.z_t: compute it from ctx.world or ctx.x0, without detach() or no_grad",
    )
    return loss


def _grad(loss: Tensor, z_t: Tensor, keep_graph: bool = False) -> Tensor:
    """∂loss/∂z_t, zeros where ``loss`` does not depend on ``z_t``."""
    (grad,) = torch.autograd.grad(loss, z_t, retain_graph=keep_graph, allow_unused=True)
    return torch.zeros_like(z_t) if grad is None else grad


def _loss_and_grad(term: Any, ctx: StepContext) -> tuple[Tensor, Tensor]:
    loss = _loss(term, ctx)
    return loss.detach(), _grad(loss.sum(), ctx.z_t)


def _close(a: Tensor, b: Tensor) -> bool:
    return a.shape == b.shape and torch.allclose(a, b, rtol=RTOL, atol=ATOL)


def _gap(a: Tensor, b: Tensor) -> float:
    return float((a - b).abs().max()) if a.numel() else 0.0


def strict_parameters(case: Case) -> None:
    """The parameter model has the shared window fields and rejects unknown names."""
    case.term()
    model = case.component.params
    missing = [name for name in WINDOW_FIELDS if name not in model.model_fields]
    _require(
        not missing,
        f"parameter model {model.__name__} lacks {missing}: subclass gftd_core.host.guidance.TermParams",
    )
    try:
        case.component.validate({**case.params, "no_such_parameter": 1})
    except ParameterError:
        return
    raise AssertionError(
        f"parameter model {model.__name__} accepts unknown parameters, so typos pass silently: "
        "set model_config = ConfigDict(extra='forbid') (TermParams does)"
    )


def documented(case: Case) -> None:
    """A one-line description, a factory docstring and a parameter-model docstring."""
    comp = case.component
    name = getattr(comp.factory, "__qualname__", repr(comp.factory))
    _require(comp.description, "no description: give the factory a docstring or pass description=")
    _require((comp.factory.__doc__ or "").strip(), f"factory {name} has no docstring: state its loss")
    _require((comp.params.__doc__ or "").strip(), f"parameter model {comp.params.__name__} has no docstring")


def finite_per_row_loss(case: Case) -> None:
    """Shape ``(B,)``, finite loss and gradient at the first, a middle and the last step."""
    term = case.term()
    _require(
        isinstance(getattr(term, "name", None), str) and callable(getattr(term, "active", None)),
        "the factory must return a guidance term: a str name, loss(ctx) and active(progress) "
        "(subclass gftd_core.host.guidance.Term)",
    )
    for step in (SAMPLING_STEPS - 1, SAMPLING_STEPS // 2, 0):
        loss, grad = _loss_and_grad(term, case.context(step))
        _require(torch.isfinite(loss).all(), f"non-finite loss at step {step}: {loss.tolist()}")
        _require(torch.isfinite(grad).all(), f"non-finite gradient at step {step}: guard norms and divisions")
    _, grad = _loss_and_grad(term, case.context())
    _require(
        grad.abs().max() > 0,
        "the gradient is zero everywhere on the synthetic context, so the other checks would prove "
        "nothing: pass parameters that make the term active near (0, 0) (see make_step_context)",
    )


def weight_and_window(case: Case) -> None:
    """L(weight=2) = 2 L(weight=1); active exactly while ``stop <= progress <= start``."""
    ctx = case.context()
    one = case.term(weight=1.0).loss(ctx).detach()
    two = case.term(weight=2.0).loss(ctx).detach()
    _require(_close(two, 2 * one), "loss(weight=2) is not twice loss(weight=1): multiply by self.weight")
    term = case.term(start=0.6, stop=0.3)
    got = [bool(term.active(p)) for p in (0.9, 0.45, 0.1)]
    _require(
        got == [False, True, False],
        f"with start=0.6, stop=0.3, active(0.9), active(0.45), active(0.1) gave {got}, expected "
        "[False, True, False]: pass start and stop on to Term.__init__",
    )


def _others(x: Tensor, row: int) -> Tensor:
    return torch.cat([x[:row], x[row + 1 :]])


def _map_tensors(problem: Problem, fn: Callable[[Tensor], Tensor]) -> Problem:
    """Apply ``fn`` to every float tensor of ``problem``, extras included."""

    def apply(x: Any) -> Any:
        return fn(x) if isinstance(x, Tensor) and x.is_floating_point() else x

    names = [f.name for f in fields(problem) if f.name not in ("extras", "meta")]
    changes = {name: apply(getattr(problem, name)) for name in names}
    return replace(problem, **changes, extras={k: apply(v) for k, v in problem.extras.items()})


def _perturb_row(ctx: StepContext, row: int, gen: torch.Generator) -> StepContext:
    """Row ``row`` with a new latent and every float problem tensor scaled by 1.1."""

    def scale(x: Tensor) -> Tensor:
        x = x.clone()
        x[row] *= 1.1
        return x

    z = ctx.z_t.detach().clone()
    z[row] += torch.randn(z[row].shape, generator=gen)
    problem = _map_tensors(ctx.problem, scale)
    return context_at(problem, z.requires_grad_(True), ctx.i, ctx.windows, ctx.samples)


def _jacobian_leaks(term: Any, ctx: StepContext) -> None:
    loss = _loss(term, ctx)
    for row in range(loss.shape[0]):
        leak = _others(_grad(loss[row], ctx.z_t, keep_graph=True), row).abs().max()
        _require(
            leak <= ATOL,
            f"∂L[{row}]/∂z_t reaches other rows (up to {float(leak):.2e}): a row's loss may depend on "
            "that row only (no sum, mean or max over the batch dimension)",
        )


def independent_rows(case: Case) -> None:
    """No row's loss or gradient depends on another row's latent or problem data."""
    term, ctx = case.term(), case.context()
    _jacobian_leaks(term, ctx)
    loss, grad = _loss_and_grad(term, ctx)
    gen = torch.Generator().manual_seed(case.seed + 1)
    for row in range(loss.shape[0]):
        loss2, grad2 = (_others(x, row) for x in _loss_and_grad(term, _perturb_row(ctx, row, gen)))
        before, grad_before = _others(loss, row), _others(grad, row)
        _require(
            _close(loss2, before) and _close(grad2, grad_before),
            f"changing row {row} (its latent and problem data) changed other rows' loss by up to "
            f"{_gap(loss2, before):.2e} and gradient by up to {_gap(grad2, grad_before):.2e}: "
            "rows must not interact",
        )


def _with_garbage(ctx: StepContext, gen: torch.Generator) -> StepContext:
    """Garbage (1 to 50) in padded agents (latent and problem data), missing history frames, absent goals."""
    prob = ctx.problem
    pad = ~prob.agent_mask

    def fill(x: Tensor, where: Tensor) -> Tensor:
        where = where.view(*where.shape, *[1] * (x.ndim - where.ndim))
        return torch.where(where, 1 + 49 * torch.rand(x.shape, generator=gen), x)

    def padded(x: Tensor) -> Tensor:
        return fill(x, pad) if x.shape[:2] == pad.shape else x

    problem = _map_tensors(prob, padded)
    problem = replace(
        problem,
        history=fill(problem.history, ~prob.history_mask),
        goals=fill(problem.goals, ~prob.goal_mask),
    )
    z = fill(ctx.z_t.detach(), pad).requires_grad_(True)
    return context_at(problem, z, ctx.i, ctx.windows, ctx.samples)


def padding_ignored(case: Case) -> None:
    """Values behind ``agent_mask``, ``history_mask`` and ``goal_mask`` change nothing."""
    term, ctx = case.term(), case.context()
    real = ctx.problem.agent_mask
    _require((~real).any(), "the synthetic context has no padded agent")
    loss, grad = _loss_and_grad(term, ctx)
    loss2, grad2 = _loss_and_grad(term, _with_garbage(ctx, torch.Generator().manual_seed(case.seed + 2)))
    hint = "multiply per-agent values by problem.agent_mask (and history_mask, goal_mask) before summing"
    _require(_close(loss2, loss), f"garbage behind the masks changed the loss by {_gap(loss2, loss):.2e}: {hint}")
    _require(
        _close(grad2[real], grad[real]),
        f"garbage behind the masks changed real agents' gradient by {_gap(grad2[real], grad[real]):.2e}: " + hint,
    )
    _require(grad2[~real].abs().max() <= ATOL, f"padded agents get a non-zero gradient: {hint}")


Check = Callable[[Case], None]


def energy_semantics(case: Case) -> None:
    """An energy term's loss is non-negative, and on a clean sample the same at any step index."""
    term = case.term()
    if getattr(term, "step_rule", None) != "energy":
        return
    for step in (SAMPLING_STEPS - 1, SAMPLING_STEPS // 2, 0):
        loss = term.loss(case.context(step)).detach()
        _require(bool((loss >= 0).all()), f"energy is negative at step {step}: {loss.tolist()}")
    rescored = [term.loss(replace(case.context(0), clean=True, i=i)).detach() for i in (SAMPLING_STEPS // 2, 0)]
    _require(
        _close(rescored[0], rescored[1]),
        "on a clean sample (ctx.clean) the energy depends on the step index: read the step's uncertainty "
        "through ctx.uncertainty (gaussian_energy does) instead of the schedule",
    )


def joins_as_alone(case: Case) -> None:
    """A term that gives agent residuals (``Term.agent_residuals``) has them well formed, and on a finished sample
    (``ctx.clean``: no prior uncertainty, so the covariance drops out) their joint energy plus its pair energy equals
    its loss: the residuals the sampler solves beside other terms are the term's own."""
    term = case.term()
    if not joinable(term):
        return
    ctx = replace(case.context(0), clean=True)
    try:
        joined = group_energy([term], ctx).detach()
    except ParameterError as exc:
        raise AssertionError(str(exc)) from None
    loss = term.loss(ctx).detach()
    _require(
        _close(joined, loss),
        f"on a finished sample, loss differs from the joint energy of agent_residuals() plus pair_energy() by "
        f"{_gap(joined, loss):.2e}: the sampler would change the term's meaning when it is solved beside another",
    )


def draws(case: Case) -> None:
    """A term that defines ``draw(ax, view)`` draws the synthetic scene onto a fresh Axes without error."""
    term = case.term()
    if callable(getattr(term, "draw", None)):
        check_draw(term, case.context())


CHECKS: tuple[Check, ...] = (
    strict_parameters,
    documented,
    finite_per_row_loss,
    weight_and_window,
    independent_rows,
    padding_ignored,
    energy_semantics,
    joins_as_alone,
    draws,
)
"""The contract, in the order :func:`check_guidance_term` runs it."""


def example_params(component: Component) -> dict[str, Any]:
    """The first ``json_schema_extra["examples"]`` entry of the parameter model, else ``{}``."""
    extra = component.params.model_config.get("json_schema_extra")
    examples = extra.get("examples") if isinstance(extra, dict) else None
    return dict(examples[0]) if examples else {}


def check_guidance_term(component: Component, params: Mapping[str, Any] | None = None, seed: int = 0) -> None:
    """Run every check of :data:`CHECKS`; raise :class:`AssertionError` at the first broken one.

    ``component`` is a registered guidance component, e.g.
    ``load_registries().guidance.get("speed")``; ``params`` default to
    :func:`example_params`; ``seed`` picks the synthetic scene.
    """
    if not isinstance(component, Component):
        raise TypeError(
            f"check_guidance_term needs a registered component, e.g. load_registries().guidance.get(name); "
            f"got {component!r}"
        )
    case = Case(component, example_params(component) if params is None else dict(params), seed)
    for check in CHECKS:
        try:
            check(case)
        except AssertionError as exc:
            raise AssertionError(
                f"guidance '{component.name}' from {component.provider} breaks the contract ({check.__name__}): {exc}"
            ) from None


def guidance_cases(components: Iterable[Component], params: Mapping[str, Mapping[str, Any]] | None = None) -> list[Any]:
    """``pytest.param(component, params, id=name)`` for ``@pytest.mark.parametrize("component,params", ...)``.

    ``params`` maps term names to parameters; terms not in it use :func:`example_params`.
    """
    import pytest  # only test code calls this; the kit itself must import without pytest

    chosen = params or {}
    return [pytest.param(c, chosen.get(c.name), id=c.name) for c in components]
