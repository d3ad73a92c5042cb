"""Sampler mechanics: composition, windows, clipping, failures, determinism, traces."""

from __future__ import annotations

import pytest
import torch

from gftd_core.host.denoiser import SceneContext
from gftd_core.host.errors import SamplingError
from gftd_core.host.guidance import FunctionTerm, Problem, StepContext, Term, TermSum
from gftd_core.host.sampler import GuidedSampler, SamplerOptions
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.testing.analytic import GaussianDenoiser

W, N, D = 2, 3, 4


class Pull(Term):
    """Pull every coordinate of x̂0 toward a target value."""

    def __init__(self, target: float, name: str = "pull", **kw):
        super().__init__(**kw)
        self.target, self.name = target, name

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        return (ctx.x0 - self.target).flatten(1).norm(dim=1)


def _setup(steps: int = 50):
    schedule = NoiseSchedule.named("linear", steps)
    denoiser = GaussianDenoiser(torch.zeros(D), torch.eye(D), schedule)
    context = SceneContext(torch.zeros(W, N, N, 6), torch.ones(W, N, dtype=torch.bool))
    return schedule, denoiser, context, Problem(agent_mask=torch.ones(W, N, dtype=torch.bool))


def _sample(guidance=None, seed=0, steps=50, samples=5, **opts):
    schedule, denoiser, context, problem = _setup(steps)
    sampler = GuidedSampler(denoiser, schedule, guidance, options=SamplerOptions(**opts))
    return sampler.sample(context, problem, samples, generator=torch.Generator().manual_seed(seed))


def test_output_shape_and_row_layout():
    out = _sample(samples=5)
    assert out.z0.shape == (W * 5, N, D)
    assert out.per_window(out.z0).shape == (W, 5, N, D)


def test_same_seed_is_bit_identical_and_seeds_differ():
    a, b, c = _sample(Pull(3.0), seed=1), _sample(Pull(3.0), seed=1), _sample(Pull(3.0), seed=2)
    assert torch.equal(a.z0, b.z0)
    assert not torch.equal(a.z0, c.z0)


def test_guidance_pulls_toward_its_target():
    free, pulled = _sample(seed=0), _sample(Pull(3.0, weight=0.5), seed=0)
    assert (pulled.z0 - 3.0).abs().mean() < 0.5 * (free.z0 - 3.0).abs().mean()


def test_weighted_sums_compose_and_trace_each_leaf():
    total = Pull(3.0, name="a") + 0.5 * Pull(-3.0, name="b")
    assert isinstance(total, TermSum) and [t.weight for t in total.terms()] == [1.0, 0.5]
    out = _sample(total, record_traces=True)
    guided_steps = int((NoiseSchedule.named("linear", 50).snr[1:] >= SamplerOptions().snr_floor).sum())
    assert set(out.traces) == {"a", "b"} and out.traces["a"].shape == (guided_steps, W * 5)
    assert set(out.final_losses) == {"a", "b"}
    assert out.z0.mean() > 0  # the heavier pull wins


def test_a_plain_callable_is_a_term():
    out = _sample(lambda ctx: (ctx.x0 - 2.0).flatten(1).norm(dim=1), record_traces=True)
    assert "<lambda>" in out.traces
    assert out.z0.mean() > 1.0


def test_no_guidance_where_snr_is_below_the_floor():
    """x̂0 is noise at SNR ~ 0; guiding there would throw samples away (min_snr)."""
    every = _sample(Pull(3.0), record_traces=True, min_snr=0.0)
    floored = _sample(Pull(3.0), record_traces=True, min_snr=1.0)
    snr = NoiseSchedule.named("linear", 50).snr[1:]
    assert every.traces["pull"].shape[0] == 49
    assert floored.traces["pull"].shape[0] == int((snr >= 1.0).sum()) < 49


def test_inactive_window_means_no_guidance():
    late_only = Pull(3.0, start=0.0, stop=0.0)  # active only at progress 0: the skipped last step
    assert torch.equal(_sample(late_only).z0, _sample(None).z0)


def test_clipping_bounds_the_step_change():
    strong = Pull(100.0, weight=50.0)
    clipped, free = _sample(strong, clip=1e-3), _sample(strong)
    base = _sample(None)
    assert (clipped.z0 - base.z0).abs().max() < (free.z0 - base.z0).abs().max() * 0.1


def test_nonfinite_guidance_names_the_term():
    bad = FunctionTerm(lambda ctx: ctx.x0.flatten(1).sum(1) * float("nan"), name="broken")
    with pytest.raises(SamplingError, match="guidance 'broken'"):
        _sample(Pull(1.0) + bad)
    out = _sample(Pull(1.0) + bad, on_nonfinite="skip")
    assert torch.isfinite(out.z0).all() and out.skipped_rows > 0


def test_a_term_returning_the_wrong_shape_is_named():
    with pytest.raises(SamplingError, match="guidance 'summed'.*expected one loss per row"):
        _sample(FunctionTerm(lambda ctx: ctx.x0.sum(), name="summed"))


def test_guidance_of_a_row_does_not_depend_on_batch_size():
    """Residuals per (window, sample) row, never over the batch, so batch size never changes strength."""

    def pull_first(ctx):
        return (ctx.x0 - 3.0).flatten(1).norm(dim=1)

    small, big = _sample(pull_first, samples=2, seed=3), _sample(pull_first, samples=8, seed=3)
    assert (small.z0 - 3.0).abs().mean() == pytest.approx((big.z0 - 3.0).abs().mean().item(), rel=0.25)


def test_respaced_constant_step_keeps_total_push():
    schedule, denoiser, context, problem = _setup(200)
    term = Pull(3.0, weight=0.05)
    full = GuidedSampler(denoiser, schedule, term).sample(context, problem, 50, torch.Generator().manual_seed(0))
    fast = GuidedSampler(denoiser, schedule.respaced(20), term, trained_steps=200).sample(
        context, problem, 50, torch.Generator().manual_seed(0)
    )
    assert fast.z0.mean().item() == pytest.approx(full.z0.mean().item(), rel=0.3)


class GradRecorder(GaussianDenoiser):
    """A Gaussian denoiser that records, per call, whether autograd was recording its forward pass."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.calls: list[tuple[int, bool]] = []

    def forward(self, z_t, t, cond):
        self.calls.append((int(t[0]), torch.is_grad_enabled()))
        return super().forward(z_t, t, cond)


class FastRecorder(GradRecorder):
    """A :class:`GradRecorder` whose fast-Jacobian forward records its calls apart."""

    def forward_fast_jacobian(self, z_t, t, cond):
        self.fast.append(int(t[0]))
        return self(z_t, t, cond)


def test_fast_jacobian_takes_the_denoisers_cheaper_graph_wherever_a_graph_is_needed():
    schedule, _, context, problem = _setup()
    for fast in (None, True):
        denoiser = FastRecorder(torch.zeros(D), torch.eye(D), schedule)
        denoiser.fast = []
        options = SamplerOptions(jacobian_snr=1.0, fast_jacobian=fast)
        GuidedSampler(denoiser, schedule, Pull(3.0), options=options).sample(context, problem, 2)
        through = [t for t, grad in denoiser.calls if grad]
        assert denoiser.fast == (through if fast else []) and through


def test_guidance_skips_the_denoiser_graph_from_the_jacobian_snr_on():
    schedule, _, context, problem = _setup()
    denoiser = GradRecorder(torch.zeros(D), torch.eye(D), schedule)
    options = SamplerOptions(jacobian_snr=1.0)
    GuidedSampler(denoiser, schedule, Pull(3.0), options=options).sample(context, problem, 2)
    through = {t for t, grad in denoiser.calls if grad}
    guided = {t for t in range(1, 50) if float(schedule.snr[t]) >= options.snr_floor}
    assert through == {t for t in guided if float(schedule.snr[t]) < 1.0} and through


def test_a_jacobian_free_step_is_the_x0_gradient_over_sqrt_alpha_bar():
    """∇_{z_t}L with ε held fixed: x̂0 = (z_t - √(1-ᾱ)ε)/√ᾱ gives ∇_{x̂0}L/√ᾱ."""
    schedule, denoiser, context, problem = _setup()
    sampler = GuidedSampler(denoiser, schedule, Pull(3.0), options=SamplerOptions(jacobian_snr=1e-9))
    z = torch.randn(W, N, D, generator=torch.Generator().manual_seed(0))
    i = 30
    ctx = sampler._context(i, z, None, problem.expand(1), (W, 1), None)
    delta, _, _ = sampler._guidance(ctx, None)
    x0 = ctx.x0.detach()
    grad_x0 = (x0 - 3.0) / (x0 - 3.0).flatten(1).norm(dim=1).view(-1, 1, 1)
    expected = -float(schedule.stride[i]) * grad_x0 / schedule.alpha_bars[i].sqrt()
    assert torch.allclose(delta, expected.float(), atol=1e-6)


def test_an_infinite_jacobian_snr_is_algorithm_1_and_a_finite_one_still_guides():
    exact, never = _sample(Pull(3.0), seed=4), _sample(Pull(3.0), seed=4, jacobian_snr=float("inf"))
    assert torch.equal(exact.z0, never.z0)
    approx, free = _sample(Pull(3.0), seed=4, jacobian_snr=1.0), _sample(seed=4)
    assert not torch.equal(approx.z0, exact.z0)
    assert (approx.z0 - 3.0).abs().mean() < 0.5 * (free.z0 - 3.0).abs().mean()


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_the_jacobian_snr_must_be_positive(value):
    with pytest.raises(ValueError, match="jacobian_snr"):
        SamplerOptions(jacobian_snr=value)


def test_a_temperature_per_window_scales_that_window_as_its_own_run_would():
    schedule, denoiser, context, problem = _setup()
    sampler = GuidedSampler(denoiser, schedule, Pull(3.0))

    def run(**kw):
        return sampler.sample(context, problem, 4, torch.Generator().manual_seed(2), **kw).z0

    mixed, cold = (
        run(temperature=torch.tensor([0.5, 1.0])),
        GuidedSampler(denoiser, schedule, Pull(3.0), options=SamplerOptions(temperature=0.5))
        .sample(context, problem, 4, torch.Generator().manual_seed(2))
        .z0,
    )
    assert torch.allclose(mixed[:4], cold[:4], atol=1e-6) and torch.allclose(mixed[4:], run()[4:], atol=1e-6)
    with pytest.raises(SamplingError, match="temperature"):
        run(temperature=torch.tensor([0.5, 0.0]))


def test_exact_windows_come_out_as_in_an_exact_run_and_the_others_as_in_an_approximate_one():
    schedule, _, context, problem = _setup()
    denoiser = GradRecorder(torch.zeros(D), 2.0 * torch.eye(D), schedule)  # a Jacobian unlike I/√ᾱ

    def run(snr, **kw):
        sampler = GuidedSampler(denoiser, schedule, Pull(3.0), options=SamplerOptions(jacobian_snr=snr))
        return sampler.sample(context, problem, 3, torch.Generator().manual_seed(5), **kw).z0

    exact, approx = run(float("inf")), run(1.0)
    mixed = run(1.0, exact=torch.tensor([True, False]))
    assert not torch.allclose(exact[:3], approx[:3], atol=1e-4)
    assert torch.allclose(mixed[:3], exact[:3], atol=1e-6) and torch.allclose(mixed[3:], approx[3:], atol=1e-6)
    assert torch.equal(run(1.0, exact=torch.tensor([False, False])), approx)


class HalfJacobian(GaussianDenoiser):
    """A Gaussian denoiser whose fast Jacobian is half its exact one (the same values)."""

    def forward_fast_jacobian(self, z_t, t, cond):
        eps = self(z_t, t, cond)
        return eps.detach() + 0.5 * (eps - eps.detach())


def test_exact_windows_take_the_exact_jacobian_beside_fast_ones():
    schedule, _, context, problem = _setup()
    denoiser = HalfJacobian(torch.zeros(D), 2.0 * torch.eye(D), schedule)

    def run(fast, snr=float("inf"), **kw):
        options = SamplerOptions(jacobian_snr=snr, fast_jacobian=fast)
        sampler = GuidedSampler(denoiser, schedule, Pull(3.0), options=options)
        return sampler.sample(context, problem, 3, torch.Generator().manual_seed(5), **kw).z0

    exact, fast = run(False), run(True)
    assert not torch.allclose(exact[3:], fast[3:], atol=1e-4)
    for snr, other in ((float("inf"), fast), (1.0, run(True, 1.0))):
        mixed = run(True, snr, exact=torch.tensor([True, False]))
        assert torch.allclose(mixed[:3], exact[:3], atol=1e-6) and torch.allclose(mixed[3:], other[3:], atol=1e-6)
    assert torch.equal(run(True, exact=torch.tensor([True, True])), exact)


class _ProtocolTerm:
    """A guidance term as docs/plugins.md describes the seam: name, loss(ctx) and active(progress), no base class."""

    name = "protocol"

    def loss(self, ctx):
        return ((ctx.x0 - 3.0) ** 2).sum((1, 2))

    def active(self, progress: float) -> bool:
        return True


def test_an_object_with_name_loss_and_active_is_a_term():
    guided, free = _sample(_ProtocolTerm(), seed=4), _sample(seed=4)
    assert (guided.z0 - 3.0).abs().mean() < 0.5 * (free.z0 - 3.0).abs().mean()


def test_something_that_is_not_a_term_is_a_one_line_error():
    from gftd_core.host.errors import ParameterError
    from gftd_core.host.guidance import as_terms

    with pytest.raises(ParameterError, match="not a guidance term"):
        as_terms(42)


class _Energy:
    """A pull of x̂0 towards 3 stepped as an energy (``step_rule = "energy"``)."""

    name = "energy"
    step_rule = "energy"

    def loss(self, ctx):
        return 0.5 * ((ctx.x0 - 3.0) ** 2).sum((1, 2)) / 0.1**2

    def active(self, progress: float) -> bool:
        return True


def test_corrections_leave_runs_of_enough_steps_alone_and_help_short_ones():
    """At 100 steps (= corrections) the repeat rule changes nothing; at 10 steps it brings x̂0 closer."""
    same = _sample(_Energy(), seed=4, steps=100), _sample(_Energy(), seed=4, steps=100, corrections=None)
    assert torch.equal(same[0].z0, same[1].z0)
    short, repeated = _sample(_Energy(), seed=4, steps=10, corrections=None), _sample(_Energy(), seed=4, steps=10)
    assert (repeated.z0 - 3.0).abs().mean() < (short.z0 - 3.0).abs().mean()


@pytest.mark.parametrize("value", [0, -3, 2.5])
def test_corrections_must_be_a_positive_integer(value):
    with pytest.raises(ValueError, match="corrections"):
        SamplerOptions(corrections=value)
