"""Reverse diffusion with guidance and hard conditioning (paper Algorithm 1).

:class:`GuidedSampler` runs the ancestral DDPM step (Alg. 1 line 4) batched
over windows × samples, takes x̂0 from the same denoiser call (line 5), adds
the guidance step g = -∇_{z_t} Σ_terms w_term(t)·L_term(x̂0) through the
denoiser by autograd (lines 6–7) and applies hard-conditioning operators such
as RePaint after the step (lines 8–12). Operators see the level the step
produces, ᾱ_{t-1} (``schedule.alpha_bars_prev[i]``, 1 after the last step), not
ᾱ_t as the paper's line 10 misprints, and also run after the last step, where
they enforce the clean observation exactly. Losses are per (window, sample) row;
they are summed over rows only after each row's loss is formed, which leaves
each row's gradient unchanged because rows never interact.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import torch
from torch import Tensor

from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.host.errors import GftdWarning, SamplingError
from gftd_core.host.guard import plugin_call, plugin_session
from gftd_core.host.guidance import ConditionOperator, Problem, StepContext, StepRule, Term, as_terms
from gftd_core.host.joint import group_energy, joinable
from gftd_core.host.schedule import NoiseSchedule

StepSize = Literal["constant", "annealed", "posterior"]
Variance = Literal["beta", "posterior", "ddim"]
"""The reverse step's noise: ``beta`` (σ_t² = β_t, Alg. 1), ``posterior`` (β̃_t) or ``ddim`` (none: DDIM's
deterministic step, η = 0)."""
MIN_SNR = 1e-5
"""The sampler's own guidance floor: below the cosine schedule's clamped first step only."""
NonFinitePolicy = Literal["raise", "skip"]
STEP_LENGTHS = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 7.0)
"""The step lengths the line search tries (and ``line_search`` itself), in multiples of the guidance step."""
LINE_SEARCH = 10.0
"""Largest multiple of the guidance step the line search may take where an energy term is active
(``SamplerOptions.line_search``; None: no line search): the bare sampler's default; a
``DiffusionPredictor`` takes its policy's ``line_search`` (the presets hold this value). Chosen on val:
docs/choices.md."""
CORRECTIONS = 100
"""The least number of guidance corrections a run makes where an energy is active
(``SamplerOptions.corrections``; None: one per step): the bundled models' trained step count, so that
respaced runs repeat their corrections instead of making fewer: the bare sampler's default; a ``DiffusionPredictor``
takes its policy's ``corrections`` (the presets hold this value). docs/choices.md."""


@dataclass
class SamplerOptions:
    """Knobs of :class:`GuidedSampler`.

    ``step_size``: ``"constant"`` is Alg. 1 with λ_t = 1 per trained step
    (multiplied by the stride of a respaced schedule, so that the total push
    over the trajectory does not depend on the step count); ``"annealed"``
    multiplies that by √(1-ᾱ_{t-1}), the noise level the step lands on, so
    steps shrink as the sample sharpens (fewer steps overshoot less); ``"posterior"``
    uses λ_t = β_t/√α_t, which turns a term equal to -log p(c|z_t) into the
    exact posterior score. Terms with ``likelihood = True`` (true negative
    log-likelihoods such as ``gauss``) always get β_t/√α_t. ``clip`` bounds the per-row norm of the guidance
    change of one step (None: no bound). ``variance``: ``"beta"`` (σ_t² = β_t,
    Alg. 1), ``"posterior"`` (β̃_t) or ``"ddim"`` (DDIM's deterministic step, no noise after z_T).
    ``guide_last_step``: also guide at t=0.
    ``min_snr``: no guidance at steps with SNR(t) = ᾱ/(1-ᾱ) below this: x̂0
    is pure noise there and its Jacobian is amplified by 1/√ᾱ (the clamped
    last step of the cosine schedule has SNR 2e-7 and would throw samples
    hundreds of units away); None is :data:`MIN_SNR` here and the val-chosen
    the policy's ``min_snr`` in a ``DiffusionPredictor``.
    ``temperature`` τ scales the initial noise and every ancestral noise draw
    (z_T ~ N(0, τ²I), σ_t → τσ_t), trading sample diversity for the accuracy of each sample;
    None is τ = 1 (Alg. 1) here and the val-chosen
    the policy's ``temperature`` in a ``DiffusionPredictor``.
    ``jacobian_snr``: at guided steps with SNR(t) at least this, the guidance gradient holds the
    denoiser's ε fixed, ∇_{z_t}L ≈ ∇_{x̂0}L/√ᾱ_t (Alg. 1 line 6 with ∂x̂0/∂z_t ≈ I/√ᾱ_t, exact as the
    noise vanishes), so the step costs one forward pass and no backward through the denoiser; None
    (or ∞) differentiates through the denoiser at every step (Alg. 1) here, and a
    ``DiffusionPredictor`` fills in the policy's ``jacobian_snr``.
    ``fast_jacobian``: where guidance differentiates through the denoiser, use the graph of
    :meth:`~gftd_core.host.denoiser.Denoiser.forward_fast_jacobian` (the same ε; a cheaper approximate
    ∂ε/∂z_t where the denoiser offers one); None is off (Alg. 1) here and the val-chosen
    the policy's ``fast_jacobian`` in a ``DiffusionPredictor``.
    ``line_search``: at steps where an energy term (``step_rule = "energy"``) is active, the step is
    rescaled by the minimiser along it of the guidance objective, measured through one more denoiser
    call and clipped to ``[0, line_search]`` (:meth:`GuidedSampler._step_length`); None: off.
    ``corrections``: with fewer steps than this, steps where an energy is active repeat their guidance
    correction so that the run makes at least this many (:meth:`GuidedSampler._extra_corrections`);
    None: one correction per step.
    ``x0_clip``: the ancestral step's mean is taken from x̂0 clamped to ``[-x0_clip, x0_clip]`` (the
    standardised latent; "clip_denoised" of Nichol & Dhariwal's respaced sampler): where nothing is
    clamped the step is unchanged to the bit, where x̂0 is amplified noise (few steps: the first step
    of a 10-step cosine schedule divides ε's error by √α ≈ 0.003) it cannot leave the data's range;
    None: no clamp (Alg. 1). ``x0_clip_alpha``: the clamp applies only at the steps whose α_t is below
    this, the steps whose ε-form mean divides the denoiser's error by more than 1/√``x0_clip_alpha``
    (None: at every step).
    ``record_x0``: how many samples of each window (the first ones) have their x̂0 recorded, decoded,
    at every step (:class:`DenoisingTrace`, ``SampleOutput.denoising``; 0: none). Recording reads the
    values the step computed anyway and draws no noise, so the samples are the same with it as without.
    """

    step_size: StepSize = "constant"
    clip: float | None = None
    variance: Variance = "beta"
    guide_last_step: bool = False
    min_snr: float | None = None
    on_nonfinite: NonFinitePolicy = "raise"
    record_traces: bool = False
    temperature: float | None = None
    jacobian_snr: float | None = None
    fast_jacobian: bool | None = None
    line_search: float | None = LINE_SEARCH
    corrections: int | None = CORRECTIONS
    record_x0: int = 0
    x0_clip: float | None = None
    x0_clip_alpha: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.record_x0, int) and not isinstance(self.record_x0, bool) and self.record_x0 >= 0):
            raise ValueError(f"record_x0 must be an integer >= 0, got {self.record_x0!r}")
        if self.temperature is not None and not (self.temperature > 0 and math.isfinite(self.temperature)):
            raise ValueError(f"temperature must be a positive number, got {self.temperature}")
        if self.line_search is not None and not (self.line_search > 0 and math.isfinite(self.line_search)):
            raise ValueError(f"line_search must be a positive number or None, got {self.line_search}")
        if self.corrections is not None and not (isinstance(self.corrections, int) and self.corrections >= 1):
            raise ValueError(f"corrections must be a positive integer or None, got {self.corrections}")
        if self.jacobian_snr is not None and not self.jacobian_snr > 0:
            raise ValueError(f"jacobian_snr must be a positive number or inf, got {self.jacobian_snr}")
        if self.x0_clip_alpha is not None and not 0 < self.x0_clip_alpha <= 1:
            raise ValueError(f"x0_clip_alpha must be in (0, 1] or None, got {self.x0_clip_alpha}")

    @property
    def snr_floor(self) -> float:
        """The guidance floor in use: ``min_snr``, or :data:`MIN_SNR` when None."""
        return MIN_SNR if self.min_snr is None else self.min_snr

    @property
    def tau(self) -> float:
        """The temperature in use: ``temperature``, or 1 (Alg. 1) when None."""
        return 1.0 if self.temperature is None else self.temperature


@dataclass
class DenoisingTrace:
    """x̂0 at every reverse step of the first R samples of each window, then the finished sample.

    ``worlds`` ``(S + 1, W, R, N, T, 2)`` on the CPU: frame ``j < S`` is the Tweedie estimate x̂0 of
    step ``j`` (the first from pure noise, Alg. 1 line 5, before that step's guidance moves z), decoded
    to metres through the problem's decoder (the latent ``(S + 1, W, R, N, D)`` itself for a problem
    without one); the last frame is the sample z_0 the run returns, decoded alike. ``timesteps`` and
    ``snr``: the trained t and SNR(t) of each of the S steps. ``losses[j]``: the unweighted loss
    ``(W, R)`` of each term that guided step ``j`` (empty: an unguided step, e.g. below ``min_snr``);
    ``conditioners``: the names of the operators applied after every step.
    """

    worlds: Tensor
    timesteps: list[int]
    snr: list[float]
    losses: list[dict[str, Tensor]]
    conditioners: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        """S, the reverse steps recorded (one frame fewer than ``worlds``)."""
        return len(self.timesteps)


class _X0Recorder:
    """Collects a :class:`DenoisingTrace` during :meth:`GuidedSampler.sample`.

    It only reads tensors the step already holds (x̂0, the losses) and decodes detached copies under
    ``no_grad``: no random draw, no change to z, so recording leaves every sampled value unchanged.
    """

    def __init__(self, keep: int, windows: int, samples: int, problem: Problem) -> None:
        self.keep, self.windows, self.samples, self.problem = min(keep, samples), windows, samples, problem
        self.worlds: list[Tensor] = []
        self.timesteps: list[int] = []
        self.snr: list[float] = []
        self.losses: list[dict[str, Tensor]] = []

    def _rows(self, x: Tensor) -> Tensor:
        """``(B, ...)`` window-major rows -> ``(W, R, ...)`` of the first R samples, on the CPU."""
        return x.detach().reshape(self.windows, self.samples, *x.shape[1:])[:, : self.keep].cpu()

    @torch.no_grad()
    def _decoded(self, latent: Tensor) -> Tensor:
        return self._rows(latent if self.problem.decoder is None else self.problem.decode(latent.detach()))

    def step(self, ctx: StepContext, losses: dict[str, Tensor]) -> None:
        """Record step ``ctx.i``: its x̂0, t, SNR and the losses of the terms that guided it."""
        self.worlds.append(self._decoded(ctx.x0))
        self.timesteps.append(int(ctx.t))
        self.snr.append(float(ctx.schedule.snr[ctx.i]))
        self.losses.append({name: self._rows(value) for name, value in losses.items()})

    def finish(self, z0: Tensor, conditioners: Sequence[Any]) -> DenoisingTrace:
        """The trace, with the finished sample ``z0`` as its last frame."""
        names = [str(getattr(c, "name", None) or type(c).__name__) for c in conditioners]
        worlds = torch.stack([*self.worlds, self._decoded(z0)])
        return DenoisingTrace(worlds, self.timesteps, self.snr, self.losses, names)


@dataclass
class SampleOutput:
    """Final latents ``(B, N, D)`` (window-major rows) and per-term losses.

    ``traces[name]`` is ``(guided steps, B)``: each term's unweighted loss on
    x̂0 at every guided step; ``final_losses[name]`` ``(B,)`` on the result.
    ``denoising``: x̂0 over the reverse process (with ``SamplerOptions.record_x0``; else None).
    """

    z0: Tensor
    windows: int
    samples: int
    traces: dict[str, Tensor] = field(default_factory=dict)
    final_losses: dict[str, Tensor] = field(default_factory=dict)
    skipped_rows: int = 0
    denoising: DenoisingTrace | None = None

    def per_window(self, x: Tensor) -> Tensor:
        """Reshape a row-major ``(B, ...)`` tensor to ``(W, K, ...)``."""
        return x.reshape(self.windows, self.samples, *x.shape[1:])

    @classmethod
    def joined(cls, parts: list[tuple[Tensor, SampleOutput]], windows: int) -> SampleOutput:
        """One batch's output from those of its groups of windows, ``(window indices, output)`` each (the
        predictor samples windows of different step counts apart): rows back in window order; a term's
        trace as long as the longest group's, aligned at the last step, NaN before a shorter group's first
        guided step; no denoising trace."""
        samples = parts[0][1].samples

        def rows(pick: Callable[[SampleOutput], Tensor]) -> Tensor:
            first = pick(parts[0][1])
            out = first.new_empty((windows, samples, *first.shape[1:]))
            for index, part in parts:
                out[index] = part.per_window(pick(part))
            return out.flatten(0, 1)

        final = {k: rows(lambda o, k=k: o.final_losses[k]) for k in parts[0][1].final_losses}  # every group's terms
        traced = dict.fromkeys(k for _, o in parts for k in o.traces)
        traces = {k: _joined_trace(parts, k, windows, samples) for k in traced}
        skipped = sum(o.skipped_rows for _, o in parts)
        return cls(rows(lambda o: o.z0), windows, samples, traces, final, skipped, None)


def _joined_trace(parts: list[tuple[Tensor, SampleOutput]], name: str, windows: int, samples: int) -> Tensor:
    """``(longest group's guided steps, W * K)``: term ``name``'s trace of every group, aligned at the last step."""
    mine = [(index, o.traces[name]) for index, o in parts if name in o.traces]
    length = max(trace.shape[0] for _, trace in mine)
    out = mine[0][1].new_full((length, windows, samples), math.nan)
    for index, trace in mine:
        out[length - trace.shape[0] :, index] = trace.reshape(trace.shape[0], -1, samples)
    return out.flatten(1)


def _attenuation_gain(response: Tensor, promised: Tensor, limit: float) -> Tensor:
    """``(B, N, 1)``: 1 / (the share of each agent's ``promised`` x̂0 change that its ``response`` delivered),
    clipped to [1, ``limit``]."""
    norm2 = (promised * promised).sum(-1, keepdim=True)
    share = (response * promised).sum(-1, keepdim=True) / norm2.clamp_min(1e-20)
    share = torch.where(norm2 > 1e-20, share, torch.ones_like(share))
    return 1 / share.clamp(1 / limit, 1.0)


def _unweighted(term: Term, loss: Tensor) -> Tensor:
    """A term's loss without its weight (what traces record)."""
    return loss / term.weight if term.weight else loss


class AgentNoise:
    """The sampler's Gaussian noise, one stream per agent (Alg. 1 lines 1 and 4).

    Each agent draws from its own generator, seeded from one draw of the caller's ``generator``, so
    an agent's noise does not depend on how many agents the scene holds: appending an agent leaves
    the others' draws unchanged (``tests/test_invariance.py``).
    """

    def __init__(self, agents: int, generator: torch.Generator | None, device: torch.device) -> None:
        # The streams live where the caller's generator does (a CPU one from generator_for: the same
        # noise for a model on any device); the draws are moved to ``device``.
        self.where = generator.device if generator is not None else torch.device(device)
        base = int(torch.randint(0, 2**62, (1,), generator=generator, device=self.where))
        self.streams = [torch.Generator(device=self.where).manual_seed(base + i) for i in range(agents)]
        self.device = device

    def draw(self, rows: int, dim: int) -> Tensor:
        """``(rows, agents, dim)`` standard normal values, on ``device``."""
        if not self.streams:
            return torch.zeros(rows, 0, dim, device=self.device)
        draws = [torch.randn(rows, dim, generator=g, device=self.where) for g in self.streams]
        return torch.stack(draws, dim=1).to(self.device)


def _op_name(op: Any) -> str:
    return str(getattr(op, "name", type(op).__name__))


def unique_names(terms: Sequence[Any]) -> list[str]:
    """Term names for traces and losses; repeats get ``#2``, ``#3``, ..."""
    seen: dict[str, int] = {}
    names = []
    for term in terms:
        seen[term.name] = seen.get(term.name, 0) + 1
        names.append(term.name if seen[term.name] == 1 else f"{term.name}#{seen[term.name]}")
    return names


@dataclass
class _Run:
    """What every step of one :meth:`GuidedSampler.sample` call reads: the denoiser's prepared context,
    the expanded problem, ``(windows, samples)``, the noise and its temperature, and what is recorded."""

    cond: Any
    problem: Problem
    layout: tuple[int, int]
    generator: torch.Generator | None
    exact_rows: Tensor | None
    noise: AgentNoise
    tau: Tensor | float
    traces: dict[str, list[Tensor]]
    recorder: _X0Recorder | None
    progress: Callable[[int], None] | None


class GuidedSampler:
    """Algorithm 1 over any :class:`Denoiser`, schedule, terms and operators."""

    def __init__(
        self,
        denoiser: Denoiser,
        schedule: NoiseSchedule,
        guidance: Term | Callable[[StepContext], Tensor] | Sequence[Any] | None = None,
        conditioners: Sequence[ConditionOperator] = (),
        options: SamplerOptions | None = None,
        trained_steps: int | None = None,
    ) -> None:
        self.denoiser = denoiser
        self.schedule = schedule
        self.terms = as_terms(guidance)
        self.names = unique_names(self.terms)
        self.conditioners = list(conditioners)
        self.options = options or SamplerOptions()
        self.trained_steps = trained_steps or int(schedule.timesteps[-1]) + 1
        self.has_energy = any(t.rule() == "energy" for t in self.terms)
        self._warned: set[str] = set()  # terms already warned about having no gradient path
        self._grad_paths: dict[str, bool] = {}

    def sample(
        self,
        context: SceneContext,
        problem: Problem,
        samples: int,
        generator: torch.Generator | None = None,
        progress: Callable[[int], None] | None = None,
        temperature: Tensor | None = None,
        exact: Tensor | None = None,
    ) -> SampleOutput:
        """Draw ``samples`` joint samples for each window of ``context``.

        ``temperature`` ``(W,)``: a temperature per window in place of ``options.tau``
        (the same noise draws, scaled row by row). ``exact`` ``(W,)`` bool: windows whose guidance
        takes the exact Jacobian of the denoiser at every step whatever ``options.jacobian_snr`` and
        ``options.fast_jacobian`` (their rows come out as in a run with ``jacobian_snr=inf`` and the
        fast Jacobian off; the batch then pays for the graph).
        """
        windows = context.windows
        expanded = problem.expand(samples)
        with torch.no_grad():  # sampling never differentiates the window's own work
            cond = self.denoiser.prepare(context, samples)
        n, d = context.mask.shape[1], self.denoiser.latent_dim
        tau = self._row_temperature(temperature, windows, samples)
        exact_rows = None if exact is None or not bool(exact.any()) else exact.repeat_interleave(samples)
        noise = AgentNoise(n, generator, context.mask.device)
        z = noise.draw(windows * samples, d) * tau
        traces: dict[str, list[Tensor]] = {name: [] for name in self.names}
        recorder = _X0Recorder(self.options.record_x0, windows, samples, expanded) if self.options.record_x0 else None
        run = _Run(cond, expanded, (windows, samples), generator, exact_rows, noise, tau, traces, recorder, progress)
        with plugin_session():  # one SIGALRM handler for every term and operator call of the run
            skipped = 0
            for i in reversed(range(self.schedule.steps)):
                z, bad = self._reverse_step(i, z, run)
                skipped += bad
            self._warn_gradient_free()
            final = self._final_losses(z, expanded, windows, samples)
        stacked = {k: torch.stack(v) for k, v in traces.items() if v}
        denoising = None if recorder is None else recorder.finish(z, self.conditioners)
        return SampleOutput(z, windows, samples, stacked, final, skipped, denoising)

    def _reverse_step(self, i: int, z: Tensor, run: _Run) -> tuple[Tensor, int]:
        """z_t -> z_{t-1} (Alg. 1 lines 3–8): the extra corrections, the ancestral step, the guidance step and
        the condition operators; returns z_{t-1} and the rows whose guidance was skipped as non-finite."""
        for _ in range(self._extra_corrections(i)):
            ctx = self._context(i, z, run.cond, run.problem, run.layout, run.generator, run.exact_rows)
            z = self._corrected(ctx, run.cond)
        ctx = self._context(i, z, run.cond, run.problem, run.layout, run.generator, run.exact_rows)
        z_prev = self._ancestral_step(ctx, run.noise, run.tau)
        losses: dict[str, Tensor] = {}
        bad = 0
        if self._guided(i):
            delta, losses, bad = self._guidance(ctx, run.cond)
            z_prev = z_prev + delta
            if self.options.record_traces:
                for name, value in losses.items():
                    run.traces[name].append(value)
        if run.recorder is not None:
            run.recorder.step(ctx, losses)
        for op in self.conditioners:
            with plugin_call(f"guidance '{_op_name(op)}' at step t={ctx.t}"):
                z_prev = op.apply(z_prev, ctx)
        if run.progress is not None:
            run.progress(1)
        return z_prev.detach(), bad

    def _context(
        self,
        i: int,
        z: Tensor,
        cond: Any,
        problem: Problem,
        layout: tuple[int, int],
        generator: torch.Generator | None,
        exact_rows: Tensor | None = None,
    ) -> StepContext:
        """One denoiser call (two where exact and fast rows mix) shared by the step and every term (Alg. 1 lines 4–5).

        The graph runs through the denoiser only where the guidance gradient needs its Jacobian
        (guided steps below ``options.jacobian_snr``, and every guided step of ``exact_rows``), the
        cheaper graph of ``forward_fast_jacobian`` with ``options.fast_jacobian``; x̂0 is differentiable
        in z_t at every guided step. ``layout`` is ``(windows, samples)``.
        """
        need_grad, free = self._guided(i), self._jacobian_free(i)
        z = z.detach().requires_grad_(need_grad)
        t = int(self.schedule.timesteps[i])
        steps = torch.full((z.shape[0],), t, dtype=torch.long, device=z.device)
        graph = need_grad and (not free or exact_rows is not None)
        with torch.set_grad_enabled(graph):
            eps = self._epsilon(z, steps, cond, free, exact_rows) if graph else self.denoiser(z, steps, cond)
        with torch.set_grad_enabled(need_grad):
            x0 = self.schedule.predict_x0(z, i, eps)
        return StepContext(i, t, self.progress(i), self.schedule, z, eps, x0, problem, *layout, generator)

    def _epsilon(self, z: Tensor, t: Tensor, cond: Any, free: bool, exact_rows: Tensor | None) -> Tensor:
        """ε with the graph a guided step differentiates (Alg. 1 line 6).

        ``exact_rows`` take the exact Jacobian; the other rows hold ε fixed when the step is
        Jacobian-free, else take the fast Jacobian (``options.fast_jacobian``) or the exact one.
        A batch that mixes exact and fast rows runs the denoiser twice (the values are equal).
        """
        fast = bool(self.options.fast_jacobian)
        if exact_rows is None:
            return self.denoiser.forward_fast_jacobian(z, t, cond) if fast else self.denoiser(z, t, cond)
        eps = self.denoiser(z, t, cond)
        if bool(exact_rows.all()) or not (free or fast):
            return eps
        other = eps.detach() if free else self.denoiser.forward_fast_jacobian(z, t, cond)
        return torch.where(exact_rows.view(-1, 1, 1), eps, other)

    def _guided(self, i: int) -> bool:
        """Whether step ``i`` takes a guidance step (terms, SNR high enough, not the last step unless
        ``guide_last_step`` or an energy term asks for it)."""
        last_ok = i > 0 or self.options.guide_last_step or self.has_energy
        return bool(self.terms) and last_ok and float(self.schedule.snr[i]) >= self.options.snr_floor

    def _steps_at(self, term: Any, i: int) -> bool:
        """Whether ``term`` guides step ``i``: every step, but the last only for energies (ΠGDM's last
        update lands the sample, with no denoiser call after it) or with ``guide_last_step``."""
        return i > 0 or self.options.guide_last_step or term.rule() == "energy"

    def _extra_corrections(self, i: int) -> int:
        """How many times step ``i`` repeats its guidance correction before its own step.

        ``options.corrections`` C is the least number of corrections a run makes where an energy is
        active: a schedule of S < C steps repeats each such step's ceil(C / S) - 1 more times (0 from
        S = C on), so that a goal is corrected as often at 25 steps as at 50 (docs/guidance.md).
        """
        c = self.options.corrections
        if c is None or self.schedule.steps >= c or not self._guided(i):
            return 0
        progress = self.progress(i)
        if not any(t.rule() == "energy" and t.active(progress) for t in self.terms):
            return 0
        return math.ceil(c / self.schedule.steps) - 1

    def progress(self, i: int) -> float:
        """``t / (T_train - 1)`` of step ``i``: 1 at pure noise, 0 at the last step."""
        return int(self.schedule.timesteps[i]) / max(self.trained_steps - 1, 1)

    def _level_shift(self, i: int) -> float:
        """√(ᾱ_t/ᾱ_{t-1}): the factor that turns a change of z_{t-1} into the change of z_t moving x̂0 alike."""
        return float((self.schedule.alpha_bars[i] / self.schedule.alpha_bars_prev[i]).sqrt())

    def _corrected(self, ctx: StepContext, cond: Any) -> Tensor:
        """z_t moved by one guidance correction at its own level: the step δ meant for z_{t-1}, scaled by
        √(ᾱ_t/ᾱ_{t-1}) so that it moves x̂0 as δ would have moved it."""
        delta, _, _ = self._guidance(ctx, cond)
        return (ctx.z_t + delta * self._level_shift(ctx.i)).detach()

    def _jacobian_free(self, i: int) -> bool:
        """Whether step ``i``'s guidance gradient holds ε fixed (SNR(t) ≥ ``options.jacobian_snr``)."""
        threshold = self.options.jacobian_snr
        return threshold is not None and float(self.schedule.snr[i]) >= threshold

    def _row_temperature(self, temperature: Tensor | None, windows: int, samples: int) -> Tensor | float:
        """``options.tau``, or ``(W,)`` per-window temperatures as a ``(W·K, 1, 1)`` row factor."""
        if temperature is None:
            return self.options.tau
        valid = bool((temperature > 0).all() and torch.isfinite(temperature).all())
        if temperature.shape != (windows,) or not valid:
            raise SamplingError(f"temperature: expected {windows} positive finite values per window")
        return temperature.float().repeat_interleave(samples).view(-1, 1, 1)

    def _ancestral_step(self, ctx: StepContext, noise: AgentNoise, tau: Tensor | float) -> Tensor:
        """x_{t-1} = (x_t - β_t/√(1-ᾱ_t) ε)/√α_t + τσ_t ε' (Alg. 1 lines 3–4, temperature τ)."""
        if self.options.variance == "ddim":
            return self._ddim_step(ctx)
        s, i = self.schedule, ctx.i
        z, eps = ctx.z_t.detach(), ctx.eps.detach()
        mean = (z - s.betas[i] / s.sqrt_one_minus_alpha_bars[i] * eps) / s.alphas[i].sqrt()
        bound = self._x0_bound(i)
        if bound is not None:  # the x̂0 form of the same mean, μ = c₀ x̂0 + c_t x_t, moved by the clamp
            x0 = ctx.x0.detach()
            c0 = s.alpha_bars_prev[i].sqrt() * s.betas[i] / (1 - s.alpha_bars[i])
            mean = mean + c0 * (x0.clamp(-bound, bound) - x0)
        if i == 0:
            return mean
        var = s.betas[i] if self.options.variance == "beta" else s.posterior_variance[i]
        return mean + tau * var.sqrt() * noise.draw(z.shape[0], z.shape[2])

    def _ddim_step(self, ctx: StepContext) -> Tensor:
        """z_{t-1} = √ᾱ_{t-1} x̂0 + √(1-ᾱ_{t-1}) ε̂ (DDIM, Song et al. 2021, Eq. 12 with η = 0): no noise is
        added, so the samples differ only through z_T. With ``x0_clip`` x̂0 is clamped and ε̂ re-derived
        from it, ε̂ = (z_t - √ᾱ_t x̂0)/√(1-ᾱ_t), so that the step stays on the line through z_t and x̂0."""
        s, i = self.schedule, ctx.i
        z, x0, eps = ctx.z_t.detach(), ctx.x0.detach(), ctx.eps.detach()
        bound = self._x0_bound(i)
        if bound is not None:
            x0 = x0.clamp(-bound, bound)
            eps = (z - s.sqrt_alpha_bars[i] * x0) / s.sqrt_one_minus_alpha_bars[i]
        return s.alpha_bars_prev[i].sqrt() * x0 + (1 - s.alpha_bars_prev[i]).sqrt() * eps

    def _x0_bound(self, i: int) -> float | None:
        """The clamp of x̂0 at step ``i``: ``x0_clip`` where it applies there (every step, or those with
        α_t below ``x0_clip_alpha``), else None."""
        o = self.options
        if o.x0_clip is None or (o.x0_clip_alpha is not None and not float(self.schedule.alphas[i]) < o.x0_clip_alpha):
            return None
        return o.x0_clip

    def _posterior_step(self, i: int) -> float:
        """β_t/√α_t: the factor that makes ∇log p(c|z_t) the exact posterior score."""
        return float(self.schedule.betas[i] / self.schedule.alphas[i].sqrt())

    def _energy_step(self, i: int) -> float:
        """√(ᾱ_{t-1} ᾱ_t)(1-ᾱ_t): ΠGDM's update (Song et al. 2023, Alg. 1) for an energy E.

        The ΠGDM Kalman step of x̂0, Δx̂0 = -(1-ᾱ_t)∇_{x̂0}E with Cov(x0 | z_t) ≈ (1-ᾱ_t) I, carried
        to z_{t-1} as DDIM carries x̂0 (Δz_{t-1} = √ᾱ_{t-1} Δx̂0, with ∇_{x̂0} ≈ √ᾱ_t ∇_{z_t}).
        """
        s = self.schedule
        return float((s.alpha_bars_prev[i] * s.alpha_bars[i]).sqrt() * (1 - s.alpha_bars[i]))

    def _rule_step(self, i: int, rule: StepRule) -> float:
        """λ_t of a term by its step rule: the options' step size, the posterior factor or the energy step."""
        if rule == "energy":
            return self._energy_step(i)
        if rule == "posterior":
            return self._posterior_step(i)
        return self._step_size(i)

    def _step_size(self, i: int) -> float:
        if self.options.step_size == "posterior":
            return self._posterior_step(i)
        if self.options.step_size == "annealed":
            return float(self.schedule.stride[i] * (1 - self.schedule.alpha_bars_prev[i]).sqrt())
        return float(self.schedule.stride[i])

    def _guidance(self, ctx: StepContext, cond: Any) -> tuple[Tensor, dict[str, Tensor], int]:
        """λ_t·g with g = -∇_{z_t} Σ w·L (Alg. 1 lines 6–7), line-searched where an energy is active
        (:meth:`_step_length`), clipped per row. ``cond``: the denoiser's prepared context."""
        active = [
            (n, t)
            for n, t in zip(self.names, self.terms, strict=True)
            if t.active(ctx.progress) and self._steps_at(t, ctx.i)
        ]
        losses = {n: self._loss(n, t, ctx) for n, t in active}
        self._note_gradient_paths(losses, ctx)
        for name, value in losses.items():
            if value.shape != (ctx.z_t.shape[0],):
                raise SamplingError(
                    f"guidance '{name}' returned shape {tuple(value.shape)}; expected one loss per row "
                    f"({ctx.z_t.shape[0]},)"
                )
        if not losses:
            return torch.zeros_like(ctx.z_t), {}, 0
        step = self._step_size(ctx.i)
        weighted = [(n, t, self._rule_step(ctx.i, t.rule()) / step) for n, t in active]
        total = self._objective(ctx, weighted, losses)
        (grad,) = torch.autograd.grad(total.sum(), ctx.z_t, allow_unused=True)
        grad = torch.zeros_like(ctx.z_t) if grad is None else grad
        delta = -step * grad
        bad = self._check_finite(delta, losses, ctx, dict(active))
        if self.options.line_search is not None and any(t.rule() == "energy" for _, t in active):
            delta = delta * self._step_length(ctx, cond, delta, weighted)
        if self.options.clip is not None:
            norm = delta.flatten(1).norm(dim=1).clamp_min(1e-12)
            delta = delta * (self.options.clip / norm).clamp(max=1.0).view(-1, 1, 1)
        detached = {n: _unweighted(t, losses[n]).detach() for n, t in active}
        return delta.detach(), detached, bad

    def _objective(
        self, ctx: StepContext, weighted: list[tuple[str, Any, float]], losses: dict[str, Tensor] | None = None
    ) -> Tensor:
        """``(B,)`` Σ_k f_k L_k, the sum whose gradient is the guidance step (``losses``: the L_k already
        evaluated at ``ctx``). Where two or more active energies give agent residuals, their L_k are
        replaced by one energy of all their residuals (:func:`~gftd_core.host.joint.group_energy`)."""
        joined = [(n, t, f) for n, t, f in weighted if joinable(t)]
        joined = joined if len(joined) > 1 else []
        names = [n for n, _, _ in joined]
        parts = [
            (losses[n] if losses is not None else self._loss(n, t, ctx)) * f for n, t, f in weighted if n not in names
        ]
        if joined:
            with plugin_call(f"guidance '{'+'.join(names)}' at step t={ctx.t}"):
                parts.append(group_energy([t for _, t, _ in joined], ctx) * joined[0][2])
        return sum(parts[1:], parts[0])

    def _step_length(
        self, ctx: StepContext, cond: Any, delta: Tensor, weighted: list[tuple[str, Any, float]]
    ) -> Tensor:
        """Per-row and per-agent factors ``(B, N, 1)`` of the guidance step ``delta``, at most ``options.line_search``.

        The denoiser's own response to the step is measured with one more call: x̂0 at z_t + δ√(ᾱ_t/ᾱ_{t-1})
        (the change of z_t that moves x̂0 as δ moves z_{t-1}) gives the change Δx̂0 that x̂0 actually takes,
        against δ/√ᾱ_{t-1} that ΠGDM's linearisation promised. Each agent's step is first divided by its
        own attenuation (the share of the promised change it got, at least 1/``line_search``): the learned
        prior resists moving a standing agent more than a walker. Along the corrected response, the
        guidance objective E(α) = Σ_k f_k L_k(x̂0 + αΔx̂0) (the sum whose gradient gave δ) is evaluated at
        :data:`STEP_LENGTHS` and each row takes its minimiser. docs/guidance.md.
        """
        s, i = self.schedule, ctx.i
        with torch.no_grad():
            moved = ctx.z_t.detach() + delta * self._level_shift(i)
            t = torch.full((moved.shape[0],), ctx.t, dtype=torch.long, device=moved.device)
            response = s.predict_x0(moved, i, self.denoiser(moved, t, cond)) - ctx.x0.detach()
            gain = _attenuation_gain(response, delta / float(s.alpha_bars_prev[i].sqrt()), self.options.line_search)
            direction, x0 = response * gain, ctx.x0.detach()
            lengths = [a for a in STEP_LENGTHS if a < self.options.line_search] + [self.options.line_search]
            values = torch.stack([self._objective(ctx.moved(x0 + a * direction), weighted) for a in lengths])
            best = torch.tensor(lengths, dtype=delta.dtype, device=delta.device)[
                torch.nan_to_num(values, nan=math.inf).argmin(0)
            ]
        return (best.view(-1, 1, 1) * gain).clamp(max=self.options.line_search)

    def _check_finite(
        self, delta: Tensor, losses: dict[str, Tensor], ctx: StepContext, terms: dict[str, Any] | None = None
    ) -> int:
        """Name the term behind a non-finite guidance step; raise or zero its rows."""
        rows_ok = torch.isfinite(delta).flatten(1).all(dim=1)
        if bool(rows_ok.all()):
            return 0
        culprit = self._culprit(losses, ctx, terms or {})
        if self.options.on_nonfinite == "raise":
            raise SamplingError(
                f"guidance '{culprit}' gave a non-finite gradient at step t={ctx.t} "
                f"in {int((~rows_ok).sum())} rows; check its inputs, or set on_nonfinite='skip'"
            )
        delta[~rows_ok] = 0.0
        return int((~rows_ok).sum())

    @staticmethod
    def _culprit(losses: dict[str, Tensor], ctx: StepContext, terms: dict[str, Any]) -> str:
        for name, value in losses.items():
            if not bool(torch.isfinite(value).all()):
                return name
        # The guidance backward pass freed the graph: re-evaluate each term on a detached x̂0
        # (a fresh context per term, so that no term reuses another's decoded world).
        for name, term in terms.items():
            x0 = ctx.x0.detach().requires_grad_(True)
            try:
                with torch.enable_grad():
                    (g,) = torch.autograd.grad(term.loss(replace(ctx, x0=x0)).sum(), x0, allow_unused=True)
            except RuntimeError:  # the term also reads the spent graph (ctx.eps, say)
                continue
            if g is not None and not bool(torch.isfinite(g).all()):
                return name
        return "+".join(losses)

    @torch.no_grad()
    def _final_losses(self, z0: Tensor, problem: Problem, windows: int, samples: int) -> dict[str, Tensor]:
        """Each term's unweighted loss on the final sample (x̂0 = z_0)."""
        if not self.terms:
            return {}
        ctx = StepContext(0, 0, 0.0, self.schedule, z0, torch.zeros_like(z0), z0, problem, windows, samples, clean=True)
        return {n: self._loss(n, t, ctx, raw=True) for n, t in zip(self.names, self.terms, strict=True)}

    @staticmethod
    def _loss(name: str, term: Any, ctx: StepContext, raw: bool = False) -> Tensor:
        """``term``'s weighted (or ``raw``) loss, called as plugin code (:func:`plugin_call`)."""
        with plugin_call(f"guidance '{name}' at step t={ctx.t}"):
            return term.raw_loss(ctx) if raw else term.loss(ctx)

    def _note_gradient_paths(self, losses: dict[str, Tensor], ctx: StepContext) -> None:
        """Record, per term, whether any guided step's loss had a gradient path to z_t."""
        if torch.is_grad_enabled() and ctx.z_t.requires_grad:
            for name, value in losses.items():
                self._grad_paths[name] = self._grad_paths.get(name, False) or value.requires_grad

    def _warn_gradient_free(self) -> None:
        """Warn once per term that guided steps but never had a gradient path to the sample."""
        for name, had_path in self._grad_paths.items():
            if not had_path and name not in self._warned:
                self._warned.add(name)
                warnings.warn(
                    f"guidance '{name}' has no gradient path to the sample (its loss does not depend on "
                    "ctx.x0, or detaches it): it guides nothing",
                    GftdWarning,
                    stacklevel=3,
                )
