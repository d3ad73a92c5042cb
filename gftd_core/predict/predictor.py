"""Prediction as posterior sampling: a trained model + guidance -> K joint futures.

:class:`DiffusionPredictor` implements the evaluation ``Predictor`` protocol:
it samples full trajectories with the guided sampler (Alg. 1) conditioned on
each batch's observed history and returns the future part φ_fut(x0) in metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Literal, get_args

import torch
from torch import Tensor

from gftd_core.data.batching import Batch
from gftd_core.data.frames import CURVE_STD, NOISE_FLOOR, NOISY_STD, estimate_noise_std, fitted_frame
from gftd_core.data.windows import OBS_LEN
from gftd_core.host.errors import ParameterError, PluginError
from gftd_core.host.guidance import ConditionOperator, StepContext, Term
from gftd_core.host.sampler import GuidedSampler, SampleOutput, SamplerOptions
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.predict.selection import Selector

AgentFrame = Literal["auto", "observed", "fitted", "curve"]


FIT_DEGREE = {"fitted": 1, "curve": 2, "auto": 1}
"""Degree of the polynomial each fitting agent frame draws through the observed frames."""

DEFAULT_STEPS = 50
"""Sampling steps when none are given (respaced from the trained schedule; a model trained with
fewer uses all of its own). Chosen on val: with the bundled 100-step models, 50 steps are within
0.3 % of the full schedule's average minJADE, 35 steps 4.6 % and 25 steps 26 % worse
(``benchmarks/results/val_steps_*.json``)."""


DEFAULT_TEMPERATURE = 0.75
"""Sampling temperature when the options leave it unset (``SamplerOptions.temperature=None``).

Chosen on val. Average minJADE / minJFDE over the five splits (60 windows each,
``benchmarks/results/val_temperature*.json``): 0.427 / 0.861 at 1 (Alg. 1), 0.409 / 0.832 at 0.75,
0.435 / 0.91 at 0.5; keeping 1 for windows of up to 6 agents scored 0.416 / 0.841
(``val_temperature_rule``). By agent count (``temperature_by_n.md``) 0.75 is about even with 1 up
to 6 agents and wins from 7 on (15+ agents: 0.541 → 0.492 on ETH's val windows): a best-of-K joint
metric cannot pick a different sample per agent, so in crowds the accuracy of each sample counts
more than the diversity of the set."""


DEFAULT_MIN_SNR = 0.01
"""No guidance below this SNR(t) when the options leave ``min_snr`` unset: the three noisiest steps
of the default 50 (SNR 0.009, 0.004, 0.001) go unguided. Chosen on val (60 windows a split, the
same random streams): average minJADE / minJFDE 0.4128 / 0.8436 against 0.4122 / 0.8428 at the
sampler's 1e-5 (``benchmarks/results/val_min_snr_0.01.json``, ``val_noisy_temperature.json``)."""

NOISY_TEMPERATURE = 1.0
"""Temperature of the windows whose estimated history noise exceeds
:data:`~gftd_core.data.frames.NOISY_STD` when the options leave the temperature unset: noisy
histories need the diversity (σ = 0.15 val, 40 windows a split: minJADE / minJFDE 0.557 / 0.984 at
1 against 0.568 / 1.006 at 0.75, ``benchmarks/results/val_noise0.15_temperature*.json``)."""

SOLO_TEMPERATURE = 1.0
"""Temperature of single-agent windows when the options leave the temperature unset. Chosen on
scenes held out of training (``benchmarks/holdout.py``: the ETH split's model retrained without one
of its recordings, scored on that recording), because a split's val part is a later slice of its
training recordings and cannot show how a setting transfers to a new scene, which every test scene
is. There, single-agent windows scored better at 1 than at 0.75 (HOTEL held out 0.137 against 0.149,
ZARA 0.231 against 0.263 minJADE, 100 windows; 0.9: 0.135 / 0.251, 1.1: 0.145 / 0.255;
``holdout_*_temperature_fine``) while windows of two agents or more kept 0.75 (against 1, 0.6 and
0.5). On val the two are even for single agents (``temperature_by_n.md``) and the rule moves the
average minJADE by +0.2 % (``val200_solo``)."""

DEFAULT_JACOBIAN_SNR = math.inf
"""SNR(t) from which guidance holds the denoiser's ε fixed (``SamplerOptions.jacobian_snr``) when the
options leave it unset: never, with the fast Jacobian below. Chosen on val (200 windows a split, the
same random streams; ``benchmarks/results/val200_*.json``): average minJADE / minJFDE 0.3830 / 0.7712
with the fast Jacobian at every step against 0.3867 / 0.7789 with ε held fixed from SNR 4 (which
saved 7 % of the time); the 100-step exact sampler scores 0.3807 / 0.7710 there. With the exact
Jacobian, holding ε fixed from SNR 4 cost 0.5 % (``val_jacobian_*``, 60 windows a split)."""


DEFAULT_FAST_JACOBIAN = True
"""Guidance differentiates through the denoiser's cheaper graph
(:meth:`~gftd_core.host.denoiser.Denoiser.forward_fast_jacobian`; for the GAT, the node path only) when the
options leave ``fast_jacobian`` unset. Chosen on val, the same random streams, against the exact
Jacobian at every step: average minJADE 0.4099 against 0.4122 (60 windows a split,
``val_fast_jacobian_inf`` / ``val_full_jacobian_inf``), RePaint 0.3985 against 0.3968, σ = 0.15
0.5603 against 0.5576 (40 windows); with history frames missing it lost 0.3–1.2 %, so windows with a
missing frame keep the exact Jacobian (:data:`MIN_OBSERVED`)."""


MIN_OBSERVED = 1.0
"""Windows whose agents observed less than this fraction of their history frames (1: any frame missing)
take the exact guidance gradient at every step: the exact Jacobian, whatever ``jacobian_snr`` and
``fast_jacobian`` (``exact_observed`` in a predictor). Chosen on val (40 windows a split, the same random
streams): minJADE with the exact Jacobian against the fast one 0.4070 / 0.4117 at 25 % of the frames
missing, 0.4073 / 0.4086 at 50 % and 0.4254 / 0.4284 at 75 % (``val_speed_options_missing_jinf``,
``val_fast_jacobian_missing``, ``val_*_jacobian_inf_corrupt``); ε held fixed from SNR 4 cost 2.2 % at
75 % (0.4348, ``val_speed_options_missing0.75``). Complete histories (every clean ETH/UCY window) are
unaffected."""


def with_defaults(options: SamplerOptions) -> SamplerOptions:
    """``options`` with the val-chosen defaults above filled in where they are unset (None)."""
    defaults = {
        "temperature": DEFAULT_TEMPERATURE,
        "jacobian_snr": DEFAULT_JACOBIAN_SNR,
        "min_snr": DEFAULT_MIN_SNR,
        "fast_jacobian": DEFAULT_FAST_JACOBIAN,
    }
    return replace(options, **{k: v for k, v in defaults.items() if getattr(options, k) is None})


def check_agent_frame(value: str) -> AgentFrame:
    """``value`` as an :data:`AgentFrame`, or a one-line :class:`ParameterError`."""
    if value not in get_args(AgentFrame):
        raise ParameterError(f"agent frame '{value}': expected one of {', '.join(get_args(AgentFrame))}")
    return value  # type: ignore[return-value]


class DiffusionPredictor:
    """Guided sampling of K joint futures per window with a :class:`TrajectoryModel`.

    ``agent_frame`` sets the agent frames the model samples in: ``"observed"`` (the current position
    and latest heading, as in training), ``"fitted"`` (a line through each agent's observed frames,
    robust to sensor noise), ``"curve"`` (a quadratic instead, for turning agents) or ``"auto"``:
    fitted for windows whose estimated history noise exceeds ``noisy_std`` (default
    :data:`~gftd_core.data.frames.NOISY_STD`), curve for those above ``curve_std`` (default
    :data:`~gftd_core.data.frames.CURVE_STD`; None: no curve band), observed otherwise
    (:mod:`gftd_core.data.frames`; the thresholds were chosen on val). Noisy windows also sample at
    ``noisy_temperature``, and windows of a single agent at ``solo_temperature``, when the options
    leave the temperature unset (None: that rule off).
    Windows that observed less than ``exact_observed`` of their history frames take the exact
    guidance gradient at every step; the others follow the options' ``jacobian_snr`` and
    ``fast_jacobian`` (None: all of them).
    A ``selector`` (:mod:`gftd_core.predict.selection`) has ``selector.candidates`` samples drawn per window and
    returns the K asked for as its summary of them (None: the K samples themselves, as in Alg. 1).
    """

    def __init__(
        self,
        model: TrajectoryModel,
        guidance: Term | Callable[[StepContext], Tensor] | Sequence[Any] | None = None,
        conditioners: Sequence[ConditionOperator] = (),
        steps: int | None = None,
        options: SamplerOptions | None = None,
        agent_frame: AgentFrame = "auto",
        noisy_temperature: float | None = NOISY_TEMPERATURE,
        solo_temperature: float | None = SOLO_TEMPERATURE,
        exact_observed: float | None = MIN_OBSERVED,
        curve_std: float | None = CURVE_STD,
        noisy_std: float = NOISY_STD,
        selector: Selector | None = None,
    ) -> None:
        self.model = model
        self.selector = selector
        self.agent_frame = check_agent_frame(agent_frame)
        schedule = model.schedule
        steps = min(DEFAULT_STEPS, schedule.steps) if steps is None else steps
        if steps != schedule.steps:
            schedule = schedule.respaced(steps)
        options = options or SamplerOptions()
        self.noisy_temperature = noisy_temperature if options.temperature is None else None
        self.solo_temperature = solo_temperature if options.temperature is None else None
        self.exact_observed = exact_observed
        self.curve_std = curve_std
        self.noisy_std = noisy_std
        self.sampler = GuidedSampler(
            model.denoiser, schedule, guidance, conditioners, with_defaults(options), trained_steps=model.schedule.steps
        )
        self.last: SampleOutput | None = None

    def sample(
        self,
        batch: Batch,
        samples: int,
        generator: torch.Generator | None = None,
        goals: Tensor | None = None,
        goal_mask: Tensor | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> tuple[Tensor, SampleOutput]:
        """World trajectories ``(W, K, N, 20, 2)`` and the raw sampler output (all candidates drawn)."""
        drawn = samples if self.selector is None else self.selector.candidates
        if drawn < samples:  # before any sampling, not after
            raise ParameterError(f"selector: {samples} samples asked of {drawn} candidates (raise its candidates)")
        raw = estimate_noise_std(batch.history, batch.history_mask, floor=0.0)  # σ̂ once: the rules and terms
        sigma = raw.clamp_min(NOISE_FLOOR)
        batch = self.framed(batch, sigma)
        problem = self.model.problem(batch, goals, goal_mask, noise_std=raw)
        rows = {"temperature": self.window_temperature(batch, sigma), "exact": self.exact_windows(batch)}
        out = self.sampler.sample(self.model.context(batch), problem, drawn, generator, progress, **rows)
        with torch.no_grad():
            world = out.per_window(self.model.decode(out.z0, problem.expand(drawn)))
            if self.selector is not None:
                world = _selected(self.selector, world, batch.agent_mask, samples)
        return world, out

    def exact_windows(self, batch: Batch) -> Tensor | None:
        """``(W,)`` bool: windows whose agents observed less than ``exact_observed`` of their history frames."""
        if self.exact_observed is None:
            return None
        seen = (batch.history_mask & batch.agent_mask[:, :, None]).sum((1, 2))
        frames = batch.agent_mask.sum(1) * batch.history_mask.shape[-1]
        return seen < self.exact_observed * frames.clamp_min(1)

    def noisy_windows(self, batch: Batch, sigma: Tensor | None = None) -> Tensor:
        """``(W,)`` bool: windows whose estimated history noise exceeds ``noisy_std`` (both rules' test).

        ``sigma``: the windows' :func:`~gftd_core.data.frames.estimate_noise_std` when already computed.
        """
        sigma = estimate_noise_std(batch.history, batch.history_mask) if sigma is None else sigma
        return sigma > self.noisy_std

    def window_temperature(self, batch: Batch, sigma: Tensor | None = None) -> Tensor | None:
        """``(W,)`` temperatures: ``noisy_temperature`` where the history looks noisy, else
        ``solo_temperature`` for a single agent, else the options'.

        None (the options' temperature for every window) when both rules are off or leave every window
        alone. ``sigma``: as in :meth:`noisy_windows`.
        """
        tau = torch.full(batch.agent_mask.shape[:1], self.sampler.options.tau)
        if self.solo_temperature is not None:
            tau = torch.where(batch.agent_mask.sum(1) == 1, self.solo_temperature, tau)
        if self.noisy_temperature is not None:
            tau = torch.where(self.noisy_windows(batch, sigma), self.noisy_temperature, tau)
        return None if bool((tau == self.sampler.options.tau).all()) else tau

    def framed(self, batch: Batch, sigma: Tensor | None = None) -> Batch:
        """``batch`` in the agent frames chosen by ``agent_frame`` (see the class docstring).

        ``sigma``: as in :meth:`noisy_windows`.
        """
        if self.agent_frame == "observed":
            return batch
        degree = FIT_DEGREE[self.agent_frame]
        origin, angle = fitted_frame(batch.history, batch.history_mask, batch.origin, batch.angle, degree)
        if self.agent_frame == "auto":
            sigma = estimate_noise_std(batch.history, batch.history_mask) if sigma is None else sigma
            noisy = self.noisy_windows(batch, sigma)
            quiet_origin, quiet_angle = self._quiet_frame(batch, sigma, noisy)
            origin = torch.where(noisy[:, None, None], origin, quiet_origin)
            angle = torch.where(noisy[:, None], angle, quiet_angle)
        return batch.reframed(origin, angle)

    def _quiet_frame(self, batch: Batch, sigma: Tensor, noisy: Tensor) -> tuple[Tensor, Tensor]:
        """Under ``"auto"``, the frames of the windows not ``noisy``: observed, or the curve frame
        where the estimated noise ``sigma`` exceeds ``curve_std``."""
        if self.curve_std is None:
            return batch.origin, batch.angle
        curvy = (sigma > self.curve_std) & ~noisy
        origin, angle = fitted_frame(batch.history, batch.history_mask, batch.origin, batch.angle, FIT_DEGREE["curve"])
        return torch.where(curvy[:, None, None], origin, batch.origin), torch.where(curvy[:, None], angle, batch.angle)

    def predict(self, batch: Batch, samples: int, generator: torch.Generator | None = None) -> Tensor:
        """Futures ``(W, K, N, 12, 2)`` in metres (the evaluation protocol)."""
        world, self.last = self.sample(batch, samples, generator)
        return world[:, :, :, OBS_LEN:]


def _selected(selector: Selector, world: Tensor, agent_mask: Tensor, samples: int) -> Tensor:
    """``selector``'s ``samples`` of the drawn ``world``, refused with a one-line error if misshapen."""
    chosen = selector(world, agent_mask, samples)
    expected = (world.shape[0], samples, *world.shape[2:])
    if tuple(chosen.shape) != expected:
        name = type(selector).__name__
        raise PluginError(f"selector {name} returned shape {tuple(chosen.shape)}, expected {expected}")
    return chosen
