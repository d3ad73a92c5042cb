"""Schedules: derived quantities, storage precision, forward noising, respacing."""

from __future__ import annotations

import pytest
import torch

from gftd_core.host.errors import ParameterError
from gftd_core.host.schedule import NoiseSchedule, cosine_betas, linear_betas


@pytest.mark.parametrize("name", ["linear", "cosine"])
def test_derived_quantities_are_consistent(name):
    s = NoiseSchedule.named(name, 100)
    assert s.betas.dtype == torch.float32 and s.steps == 100
    assert torch.allclose(s.alpha_bars, torch.cumprod(1 - s.betas.double(), 0).float())
    assert s.alpha_bars_prev[0] == 1 and torch.equal(s.alpha_bars_prev[1:], s.alpha_bars[:-1])
    assert torch.all(torch.diff(s.alpha_bars) < 0)
    ab = s.alpha_bars.double()
    assert torch.allclose(s.snr.double(), ab / (1 - ab), rtol=1e-4)
    # posterior mean of q(x_{t-1} | x_t, x_0) is unbiased when x_t = sqrt(ab) x0 (noise-free)
    assert torch.allclose(
        s.posterior_mean_coef_x0 + s.posterior_mean_coef_xt * s.sqrt_alpha_bars, s.alpha_bars_prev.sqrt(), atol=1e-5
    )


def test_linear_and_cosine_endpoints():
    assert linear_betas(1000)[0].item() == pytest.approx(1e-4)
    assert linear_betas(1000)[-1].item() == pytest.approx(0.02)
    ab = torch.cumprod(1 - cosine_betas(1000), 0)
    assert ab[-1] < 1e-3 and ab[0] > 0.999


def test_q_sample_has_the_right_moments():
    s = NoiseSchedule.named("linear", 100)
    x0 = torch.full((20000, 1), 2.0)
    t = torch.full((20000,), 50, dtype=torch.long)
    xt = s.q_sample(x0, t, torch.randn(20000, 1, generator=torch.Generator().manual_seed(0)))
    assert xt.mean().item() == pytest.approx(2.0 * s.sqrt_alpha_bars[50].item(), abs=0.03)
    assert xt.var().item() == pytest.approx(1 - s.alpha_bars[50].item(), abs=0.03)


def test_respacing_keeps_alpha_bars_at_kept_steps():
    s = NoiseSchedule.named("cosine", 1000)
    r = s.respaced(50)
    assert r.steps == 50 and r.timesteps[0] == 0 and r.timesteps[-1] == 999
    assert torch.allclose(r.alpha_bars, s.alpha_bars[r.timesteps], rtol=1e-4)
    assert r.stride.sum() == 1000
    for bad in (0, 1001, 2.5, True):
        with pytest.raises(ParameterError, match=r"steps .*: expected a whole number from 1 to 1000"):
            s.respaced(bad)
    with pytest.raises(ParameterError, match=r"unknown schedule 'x'; available: linear, cosine"):
        NoiseSchedule.named("x", 10)
    with pytest.raises(ParameterError, match=r"steps 0: expected a whole number from 1$"):
        NoiseSchedule.named("cosine", 0)


def test_bad_betas_are_refused():
    with pytest.raises(ValueError):
        NoiseSchedule.from_betas(torch.tensor([0.1, 1.5]))
