"""Energies on the same agent solved in one ΠGDM system (gftd_core/host/joint.py, docs/guidance.md)."""

from __future__ import annotations

import pytest
import torch

from gftd_core.host.errors import ParameterError
from gftd_core.host.guidance import Problem, StepContext, Term
from gftd_core.host.joint import AgentResiduals, group_energy, joinable, joint_energy
from gftd_core.host.sampler import GuidedSampler
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.testing.analytic import GaussianDenoiser

T, K = 20, 13  # frames; the mid future frame a sideways residual reads


def _linear_context(gen: torch.Generator) -> tuple[StepContext, torch.Tensor]:
    """One agent whose world trajectory ``(1, 1, T, 2)`` is W z for a latent z ``(1, 1, 2T)``, W ``(2T, 2T)`` mixing
    frames and coordinates (as a rotated PCA does), so that only the exact Jacobian W gives the prior covariance."""
    mixing = torch.randn(2 * T, 2 * T, generator=gen, dtype=torch.float64) / T**0.5

    def decoder(z: torch.Tensor, problem: Problem) -> torch.Tensor:
        return (z @ mixing.T).unflatten(-1, (T, 2))

    per_axis = mixing.view(T, 2, -1)
    frame_cov = torch.einsum("fck,gck->fg", per_axis, per_axis) / 2  # x and y averaged, as gaussian_energy reads
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool), decoder=decoder, frame_cov=frame_cov)
    schedule = NoiseSchedule.named("cosine", 10)
    z = torch.randn(1, 1, 2 * T, generator=gen, dtype=torch.float64, requires_grad=True)
    return StepContext(4, 4, 4 / 9, schedule, z, torch.zeros_like(z), z, problem, 1, 1), mixing


def _end_and_side(ctx: StepContext, side: torch.Tensor) -> tuple[AgentResiduals, AgentResiduals]:
    """The final position's offset from (1, 2) (two coordinates) and frame K's offset along ``side`` from 0.5 m."""
    world, eye = ctx.world, torch.eye(T, dtype=torch.float64)
    end = world[:, :, -1] - torch.tensor([1.0, 2.0], dtype=torch.float64)
    axes = torch.eye(2, dtype=torch.float64).expand(1, 1, 2, 2)
    goal = AgentResiduals(end, eye[-1:].expand(2, -1), axes, 0.1, torch.ones(1, 1, 2, dtype=torch.bool))
    lateral = (world[:, :, K] * side).sum(-1, keepdim=True) - 0.5
    across = AgentResiduals(
        lateral, eye[K : K + 1], side.expand(1, 1, 1, 2), 0.05, torch.ones(1, 1, 1, dtype=torch.bool)
    )
    return goal, across


def test_the_step_of_the_joint_energy_is_the_kalman_update_of_both_constraints():
    """For residuals linear in the latent, ρ = ρ0 + J z, ΠGDM's step -(1-ᾱ_t)∇E of the joint energy is the
    Kalman update -(1-ᾱ_t) Jᵀ (S + (1-ᾱ_t) J Jᵀ)⁻¹ ρ of both at once; the sum of the two separate energies is not."""
    gen = torch.Generator().manual_seed(0)
    ctx, mixing = _linear_context(gen)
    side = torch.tensor([0.6, 0.8], dtype=torch.float64)
    goal, across = _end_and_side(ctx, side)
    u = ctx.uncertainty
    rows = mixing.view(T, 2, -1)  # ∂(frame, coordinate)/∂z
    jac = torch.stack([rows[-1, 0], rows[-1, 1], side @ rows[K]])  # ∂ρ/∂z of the three residuals
    rho = torch.cat([goal.value, across.value], -1).reshape(3).detach()
    system = torch.diag(torch.tensor([0.1, 0.1, 0.05], dtype=torch.float64) ** 2) + u * jac @ jac.T
    kalman = -u * jac.T @ torch.linalg.solve(system, rho)

    (grad,) = torch.autograd.grad(joint_energy([(goal, 1.0), (across, 1.0)], ctx).sum(), ctx.z_t, retain_graph=True)
    torch.testing.assert_close(-u * grad.reshape(-1), kalman)
    separate = joint_energy([(goal, 1.0)], ctx) + joint_energy([(across, 1.0)], ctx)
    (apart,) = torch.autograd.grad(separate.sum(), ctx.z_t)
    assert float((-u * apart.reshape(-1) - kalman).norm()) > 0.05 * float(kalman.norm())


def test_a_weight_tempers_a_part_alone_and_masked_residuals_leave_the_system():
    gen = torch.Generator().manual_seed(1)
    ctx, _ = _linear_context(gen)
    goal, across = _end_and_side(ctx, torch.tensor([0.0, 1.0], dtype=torch.float64))
    alone = joint_energy([(goal, 1.0)], ctx)
    torch.testing.assert_close(joint_energy([(goal, 3.0)], ctx), 3 * alone)
    off = AgentResiduals(across.value, across.rows, across.direction, 0.05, torch.zeros(1, 1, 1, dtype=torch.bool))
    torch.testing.assert_close(joint_energy([(goal, 1.0), (off, 1.0)], ctx), alone)


def test_misshapen_residuals_get_a_one_line_error():
    value = torch.zeros(1, 2, 3)
    with pytest.raises(ParameterError, match=r"AgentResiduals.direction has shape \(1, 2, 2\)"):
        AgentResiduals(value, torch.zeros(3, T), torch.zeros(1, 2, 2), 0.1, torch.ones(1, 2, 3, dtype=torch.bool))
    with pytest.raises(ParameterError, match=r"AgentResiduals.rows has shape \(2, 20\)"):
        AgentResiduals(value, torch.zeros(2, T), torch.zeros(1, 2, 3, 2), 0.1, torch.ones(1, 2, 3, dtype=torch.bool))


class _Part(Term):
    """An energy that gives one of the two residual sets of :func:`_end_and_side`, and counts its loss calls."""

    step_rule = "energy"

    def __init__(self, which: int, **kw: float) -> None:
        super().__init__(**kw)
        self.which, self.name, self.calls = which, f"part{which}", 0

    def agent_residuals(self, ctx: StepContext) -> AgentResiduals:
        return _end_and_side(ctx, torch.tensor([0.6, 0.8], dtype=torch.float64))[self.which]

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        self.calls += 1
        return joint_energy([(self.agent_residuals(ctx), 1.0)], ctx)


def test_the_sampler_solves_two_joinable_energies_together_and_one_alone():
    ctx, _ = _linear_context(torch.Generator().manual_seed(2))
    schedule = NoiseSchedule.named("cosine", 10)
    goal, side = _Part(0), _Part(1, weight=2.0)
    sampler = GuidedSampler(GaussianDenoiser(torch.zeros(2), torch.eye(2), schedule), schedule, [goal, side])
    assert joinable(goal) and not joinable(_Part(0, weight=0.0))
    both = sampler._objective(ctx, [("part0", goal, 0.5), ("part1", side, 0.5)])
    torch.testing.assert_close(both, 0.5 * group_energy([goal, side], ctx))
    assert goal.calls == 0  # the joint energy replaces the separate ones
    single = sampler._objective(ctx, [("part0", goal, 0.5)])
    torch.testing.assert_close(single, 0.5 * goal.loss(ctx))
