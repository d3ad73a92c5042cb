"""The sampler against closed-form Gaussian answers (Algorithm 1, exactly).

With the exact ε-denoiser of a Gaussian prior, DDPM sampling must reproduce
the prior; adding the exact likelihood score of a linear-Gaussian observation
must reproduce the exact posterior. Tolerances: with n = 6000 samples the
standard error of a mean is ≤ 0.02 (unit-scale variances) and of a covariance
entry ≤ 0.03; the 200-step discretisation adds well under 0.02 here
(measured). We allow 0.08 for means and 0.12 for covariance entries, about
4 standard errors, so a sign, scale or index error (which moves these by
≥ 0.3) fails while sampling noise does not.
"""

from __future__ import annotations

import pytest
import torch

from gftd_core.host.denoiser import SceneContext
from gftd_core.host.guidance import FunctionTerm, Problem, StepContext
from gftd_core.host.sampler import GuidedSampler, SamplerOptions
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.testing.analytic import GaussianDenoiser, gaussian_posterior
from gftd_core.testing.projection import project_affine

N_SAMPLES = 6000
MEAN = torch.tensor([1.0, -0.5, 0.3])
COV = torch.tensor([[1.0, 0.6, 0.2], [0.6, 1.2, -0.3], [0.2, -0.3, 0.8]])
A = torch.tensor([[1.0, 0.0, 0.0]])  # observe the first coordinate
OBS = torch.tensor([2.5])


def _setup(steps: int = 200):
    schedule = NoiseSchedule.named("linear", steps)
    denoiser = GaussianDenoiser(MEAN, COV, schedule)
    context = SceneContext(edges=torch.zeros(1, 1, 1, 6), mask=torch.ones(1, 1, dtype=torch.bool))
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool))
    return schedule, denoiser, context, problem


def _moments(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    x = z[:, 0, :].to(torch.float64)
    return x.mean(0), torch.cov(x.T)


def _run(sampler: GuidedSampler, context, problem, seed: int = 0):
    out = sampler.sample(context, problem, N_SAMPLES, generator=torch.Generator().manual_seed(seed))
    return _moments(out.z0)


def test_unguided_samples_match_the_prior():
    schedule, denoiser, context, problem = _setup()
    mean, cov = _run(GuidedSampler(denoiser, schedule), context, problem)
    assert torch.allclose(mean, MEAN.double(), atol=0.08), mean
    assert torch.allclose(cov, COV.double(), atol=0.12), cov


def test_respaced_unguided_sampling_still_matches_the_prior():
    schedule, denoiser, context, problem = _setup(1000)
    sampler = GuidedSampler(denoiser, schedule.respaced(100), options=SamplerOptions(variance="posterior"))
    mean, cov = _run(sampler, context, problem)
    assert torch.allclose(mean, MEAN.double(), atol=0.08), mean
    assert torch.allclose(cov, COV.double(), atol=0.12), cov


def _exact_likelihood(denoiser: GaussianDenoiser, noise_std: float):
    """-log p(c | z_t), exact for a Gaussian prior: N(c; A x̂0, σ²I + A Σ_{0|t} Aᵀ)."""

    def nll(ctx: StepContext) -> torch.Tensor:
        s = noise_std**2 * torch.eye(1, dtype=torch.float64) + A.double() @ denoiser.x0_covariance(ctx.t) @ A.T.double()
        r = OBS - ctx.x0[:, 0, :] @ A.T
        return 0.5 * (r.double() @ torch.linalg.inv(s) * r.double()).sum(-1).float()

    return FunctionTerm(nll, name="exact_nll")


def test_exact_likelihood_guidance_reproduces_the_posterior():
    schedule, denoiser, context, problem = _setup()
    noise_std = 0.5
    sampler = GuidedSampler(
        denoiser,
        schedule,
        _exact_likelihood(denoiser, noise_std),
        options=SamplerOptions(step_size="posterior"),
    )
    mean, cov = _run(sampler, context, problem)
    post_mean, post_cov = gaussian_posterior(MEAN, COV, A, OBS, noise_std)
    assert torch.allclose(mean, post_mean, atol=0.08), (mean, post_mean)
    assert torch.allclose(cov, post_cov, atol=0.12), (cov, post_cov)


def test_guidance_with_the_wrong_sign_fails_the_posterior_check():
    """The check above can fail: flipping the guidance sign lands far away."""
    schedule, denoiser, context, problem = _setup()
    term = -1.0 * _exact_likelihood(denoiser, 0.5)
    sampler = GuidedSampler(denoiser, schedule, term, options=SamplerOptions(step_size="posterior"))
    mean, _ = _run(sampler, context, problem)
    post_mean, _ = gaussian_posterior(MEAN, COV, A, OBS, 0.5)
    assert (mean - post_mean).abs().max() > 0.3


def test_dps_guidance_moves_samples_toward_the_posterior_mean():
    """DPS (non-squared residual norm, constant step) is approximate: it must
    close most of the gap between prior and posterior mean (we require 70 %)."""
    schedule, denoiser, context, problem = _setup()
    term = FunctionTerm(lambda ctx: (OBS - ctx.x0[:, 0, :] @ A.T).norm(dim=-1), name="dps", weight=0.5)
    mean, _ = _run(GuidedSampler(denoiser, schedule, term), context, problem)
    post_mean, _ = gaussian_posterior(MEAN, COV, A, OBS, 0.05)
    gap_prior = (MEAN.double() - post_mean).norm()
    assert (mean - post_mean).norm() < 0.3 * gap_prior, (mean, post_mean)


class _ProjectionRepaint:
    """RePaint for a linear observation: A z_{t-1} := √ᾱ_{t-1} c + √(1-ᾱ_{t-1}) A ε'."""

    name = "projection"

    def apply(self, z_prev: torch.Tensor, ctx: StepContext) -> torch.Tensor:
        ab = ctx.schedule.alpha_bars_prev[ctx.i]
        noise = torch.randn(z_prev.shape, generator=ctx.generator) @ A.T
        target = ab.sqrt() * OBS + (1 - ab).sqrt() * noise
        return project_affine(z_prev, A, target)


def test_hard_conditioning_enforces_the_observation_and_moves_the_rest():
    schedule, denoiser, context, problem = _setup()
    sampler = GuidedSampler(denoiser, schedule, conditioners=[_ProjectionRepaint()])
    out = sampler.sample(context, problem, N_SAMPLES, generator=torch.Generator().manual_seed(1))
    x = out.z0[:, 0, :]
    assert torch.allclose(x[:, 0], OBS.expand(N_SAMPLES), atol=1e-5)
    post_mean, _ = gaussian_posterior(MEAN, COV, A, OBS, 1e-4)
    gap_prior = (MEAN.double() - post_mean)[1:].norm()
    assert (x.mean(0).double() - post_mean)[1:].norm() < 0.5 * gap_prior


def test_temperature_keeps_the_prior_mean_and_scales_the_covariance_by_its_square():
    """Every noise draw scaled by τ scales the (linear) sampler's random part by τ: Σ -> τ²Σ."""
    schedule, denoiser, context, problem = _setup()
    cold = GuidedSampler(denoiser, schedule, options=SamplerOptions(temperature=0.5))
    mean, cov = _run(cold, context, problem)
    assert torch.allclose(mean, MEAN.double(), atol=0.08), mean
    assert torch.allclose(cov, 0.25 * COV.double(), atol=0.03), cov


def test_temperature_must_be_positive():
    with pytest.raises(ValueError, match="temperature"):
        SamplerOptions(temperature=0.0)


def test_ddim_maps_the_noise_onto_the_prior_without_adding_any():
    """DDIM (η = 0) with the exact ε transports N(0, I) onto the prior: its moments match, and two runs
    from the same z_T agree to the bit whatever the generator's later state (no noise is drawn)."""
    schedule, denoiser, context, problem = _setup(1000)
    sampler = GuidedSampler(denoiser, schedule.respaced(100), options=SamplerOptions(variance="ddim"))
    mean, cov = _run(sampler, context, problem)
    assert torch.allclose(mean, MEAN.double(), atol=0.08), mean
    assert torch.allclose(cov, COV.double(), atol=0.12), cov
    a = sampler.sample(context, problem, 50, generator=torch.Generator().manual_seed(3)).z0
    b = sampler.sample(context, problem, 50, generator=torch.Generator().manual_seed(3)).z0
    assert torch.equal(a, b)


def test_ddim_with_the_clamp_stays_within_it_on_a_far_prior():
    """A prior centred at 8 with the clamp at 5: every DDIM sample ends within the clamp."""
    schedule = NoiseSchedule.named("linear", 200)
    denoiser = GaussianDenoiser(torch.full((3,), 8.0), torch.eye(3) * 0.1, schedule)
    context = SceneContext(edges=torch.zeros(1, 1, 1, 6), mask=torch.ones(1, 1, dtype=torch.bool))
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool))
    sampler = GuidedSampler(denoiser, schedule.respaced(10), options=SamplerOptions(variance="ddim", x0_clip=5.0))
    z0 = sampler.sample(context, problem, 200, generator=torch.Generator().manual_seed(0)).z0
    assert float(z0.abs().max()) <= 5.0 + 1e-4
