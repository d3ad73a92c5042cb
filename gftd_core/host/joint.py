"""One ΠGDM system for the residuals several energy terms put on the same agent (docs/guidance.md).

:func:`~gftd_core.host.guidance.gaussian_energy` solves each term's residuals in a system of their
own. Two terms on the same agent then each take the Kalman step as if the other did not exist:
a keep-out push on the middle frames also moves the end (the prior correlates them), the goal
pulls the end back and with it the middle, and first-order steps zig-zag. The joint likelihood
of both, N(ρ; 0, S + (1-ᾱ_t) G) over the stacked residuals with the covariance G between them
included, is ΠGDM's estimate of p(c_1, c_2 | z_t); its step is the Kalman update of both at once.

A term joins by giving :class:`AgentResiduals` (``Term.agent_residuals``): each residual is a
frame combination (a row of ``rows``, as in ``gaussian_energy``) of the agent's positions, read
along a world direction u. Residual a then moves by J_a = Σ_t R_at u_aᵀ ∂p_t/∂x̂0 per unit of the
agent's latent (``StepContext.world_jacobian``, the decoder's own, rotation included), and two
residuals covary by J_a · J_b per unit latent variance. The exact Jacobian matters here: the
frame covariance ``gaussian_energy`` reads averages x and y, and a system of many correlated
residuals built from it no longer matches the gradient it scales, so its stiff directions leak
into the step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from gftd_core.host.errors import ParameterError
from gftd_core.host.guidance import StepContext, Term


@dataclass(frozen=True)
class AgentResiduals:
    """Residuals of each agent's own trajectory, in physical units, with what their covariance needs.

    ``value`` ``(B, N, M)``: M residuals per agent (0 where the constraint holds); ``rows``
    ``(M, T)``: the frame combination each is a function of (a one-hot row: a position);
    ``direction`` ``(B, N, M, 2)``: each one's gradient with respect to the positions that ``rows``
    combine (a unit vector for a distance, e_x or e_y for a coordinate, shorter where only part of
    a move counts), read without gradient; ``tolerance`` (a number or ``(M,)``) the accepted spread;
    ``mask`` ``(B, N, M)``: the residuals that count.
    """

    value: Tensor
    rows: Tensor
    direction: Tensor
    tolerance: float | Tensor
    mask: Tensor

    def __post_init__(self) -> None:
        """One-line :class:`ParameterError` for shapes that do not fit together."""
        value, rows = self.value, self.rows
        b, n, m = value.shape if value.ndim == 3 else (-1, -1, -1)
        expected = {"value": (value, (b, n, m)), "rows": (rows, (m, rows.shape[-1] if rows.ndim == 2 else -1))}
        expected |= {"direction": (self.direction, (b, n, m, 2)), "mask": (self.mask, (b, n, m))}
        for field, (tensor, shape) in expected.items():
            if -1 in shape or tuple(tensor.shape) != shape:
                raise ParameterError(
                    f"AgentResiduals.{field} has shape {tuple(tensor.shape)}; expected value (B, N, M), "
                    "rows (M, T), direction (B, N, M, 2), mask (B, N, M)"
                )


def _stacked(parts: Sequence[tuple[AgentResiduals, float]], what: str) -> Tensor:
    """``(M,)`` per-residual ``tolerance`` (``what="tolerance"``) or √weight (``"scale"``) over all ``parts``."""
    out = []
    for part, weight in parts:
        m = part.value.shape[-1]
        value = part.tolerance if what == "tolerance" else weight**0.5
        out.append(torch.as_tensor(value, dtype=part.value.dtype, device=part.value.device).expand(m))
    return torch.cat(out)


def _covariance(ctx: StepContext, rows: Tensor, direction: Tensor, active: Tensor) -> Tensor:
    """``(A, M, M)`` (1-ᾱ_t) J Jᵀ for the ``active`` agents' residuals; zeros for a problem without a frame
    covariance (which declares no prior spread, as for ``gaussian_energy``) or on a finished sample."""
    m = rows.shape[0]
    if ctx.problem.frame_cov is None or ctx.uncertainty == 0:
        return direction.new_zeros(direction.shape[0], m, m)
    latent = torch.einsum("mt,amc,atck->amk", rows, direction, ctx.world_jacobian[active])  # ∂ρ/∂x̂0
    return ctx.uncertainty * latent @ latent.transpose(-1, -2)


def joint_energy(parts: Sequence[tuple[AgentResiduals, float]], ctx: StepContext) -> Tensor:
    """``(B,)`` Σ_i ½ (√w∘ρ_i)ᵀ (S + (1-ᾱ_t) G_i)⁻¹ (√w∘ρ_i) over the real agents i, ρ_i all ``parts``' residuals
    stacked.

    ``parts``: ``(residuals, weight)`` pairs; S = diag(s²) the tolerances; √w each residual's √weight (alone,
    a term of weight w costs w times its energy, as ``Term.loss`` has it); G_i,ab = J_a · J_b the prior
    covariance of agent i's residuals per unit latent variance (module docstring). Residuals
    outside ``mask`` leave the system; agents with none cost nothing and are not solved for.
    """
    value = torch.cat([p.value for p, _ in parts], -1)
    mask = torch.cat([p.mask for p, _ in parts], -1)
    direction = torch.cat([p.direction for p, _ in parts], -2).detach()
    rows = torch.cat([p.rows for p, _ in parts], 0).to(value)
    s2 = _stacked(parts, "tolerance").square()
    residual = value * mask.to(value.dtype) * _stacked(parts, "scale")
    energy = residual.sum(-1) * 0  # zero where nothing counts, still on the autograd graph
    active = mask.any(-1)
    if not bool(active.any()):
        return (energy * ctx.problem.agent_mask.to(value.dtype)).sum(-1)
    counted, u, chosen = mask[active], direction[active], residual[active]  # (A, M), (A, M, 2), (A, M)
    cov = _covariance(ctx, rows, u, active)
    pair = counted.unsqueeze(-1) & counted.unsqueeze(-2)
    system = torch.diag_embed(s2.expand_as(chosen)) + torch.where(pair, cov, torch.zeros_like(cov))
    solved = torch.linalg.solve(system, chosen.unsqueeze(-1)).squeeze(-1)
    energy = energy.masked_scatter(active, 0.5 * (chosen * solved).sum(-1))
    return (energy * ctx.problem.agent_mask.to(value.dtype)).sum(-1)


def joinable(term: object) -> bool:
    """Whether ``term`` is an energy of positive weight that gives :class:`AgentResiduals`."""
    residuals = getattr(type(term), "agent_residuals", None)
    return (
        isinstance(term, Term)
        and term.rule() == "energy"
        and term.weight > 0
        and residuals is not None
        and residuals is not Term.agent_residuals
    )


def group_energy(terms: Sequence[Term], ctx: StepContext) -> Tensor:
    """``(B,)`` the weighted energy of ``terms`` together: the joint energy of their agent residuals
    (:func:`joint_energy`, each tempered by its weight) plus each one's weighted pair energy."""
    parts: list[tuple[AgentResiduals, float]] = []
    pairs: list[Tensor] = []
    for term in terms:
        residuals = term.agent_residuals(ctx)
        if not isinstance(residuals, AgentResiduals):
            raise ParameterError(f"guidance '{term.name}': agent_residuals() returned {type(residuals).__name__}")
        parts.append((residuals, term.weight))
        pair = term.pair_energy(ctx)
        if pair is not None:
            pairs.append(term.weight * pair)
    return sum(pairs, joint_energy(parts, ctx))
