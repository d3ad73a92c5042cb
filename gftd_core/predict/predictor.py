"""Prediction as posterior sampling: a trained model + guidance -> K joint futures.

:class:`DiffusionPredictor` implements the evaluation ``Predictor`` protocol:
it samples full trajectories with the guided sampler (Alg. 1) conditioned on
each batch's observed history and returns the future part φ_fut(x0) in metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, get_args

import torch
from torch import Tensor

from gftd_core.data.batching import Batch
from gftd_core.data.frames import NOISE_FLOOR, estimate_noise_std, fitted_frame
from gftd_core.data.windows import OBS_LEN
from gftd_core.host.compiling import CompiledDenoiser
from gftd_core.host.errors import ParameterError, PluginError
from gftd_core.host.guidance import ConditionOperator, StepContext, Term
from gftd_core.host.sampler import GuidedSampler, SampleOutput, SamplerOptions
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.predict.policy import AgentFrame, SamplingPolicy, WindowPlan, WindowStats, plan
from gftd_core.predict.selection import Selector

FIT_DEGREE = {"fitted": 1, "curve": 2}
"""Degree of the polynomial each fitting agent frame draws through the observed frames."""

POLICY_OPTIONS = (
    "temperature",
    "jacobian_snr",
    "min_snr",
    "fast_jacobian",
    "step_size",
    "variance",
    "clip",
    "guide_last_step",
    "line_search",
    "corrections",
    "x0_clip",
    "x0_clip_alpha",
)
"""The :class:`SamplerOptions` fields a policy sets; an options object that sets one overrides the policy."""

_UNSET = SamplerOptions()
"""The options' own defaults: a field off its default counts as set (:func:`effective_policy`)."""


def effective_policy(policy: SamplingPolicy, options: SamplerOptions, **fields: Any) -> SamplingPolicy:
    """``policy`` with the settings ``options`` sets and the ``fields`` given (None: that rule off).

    An options field counts as set when it differs from :class:`SamplerOptions`' default (None for the
    temperature, the Jacobian settings and ``min_snr``; the bare sampler's own values for the step
    settings, e.g. ``line_search=10``): ``SamplerOptions(line_search=None)`` switches the line search
    off, while ``SamplerOptions()`` leaves every setting to the policy.
    """
    given = {k: getattr(options, k) for k in POLICY_OPTIONS if getattr(options, k) != getattr(_UNSET, k)}
    return policy.with_overrides({**given, **fields})


def policy_options(policy: SamplingPolicy, options: SamplerOptions) -> SamplerOptions:
    """``options`` with the policy's sampler settings (:data:`POLICY_OPTIONS`) filled in."""
    return replace(options, **{k: getattr(policy, k) for k in POLICY_OPTIONS})


def check_agent_frame(value: str) -> AgentFrame:
    """``value`` as an :data:`AgentFrame`, or a one-line :class:`ParameterError`."""
    if value not in get_args(AgentFrame):
        raise ParameterError(f"agent frame '{value}': expected one of {', '.join(get_args(AgentFrame))}")
    return value  # type: ignore[return-value]


def window_stats(batch: Batch, radius: float | None = None) -> tuple[WindowStats, Tensor]:
    """The rules' statistics of a batch, and the raw σ̂ ``(W,)`` (no floor) the terms read.

    ``radius``: the denoiser's interaction radius (None: every pair interacts).
    """
    raw = estimate_noise_std(batch.history, batch.history_mask, floor=0.0)
    seen = (batch.history_mask & batch.agent_mask[:, :, None]).sum((1, 2))
    agents = batch.agent_mask.sum(1)
    observed = seen / (agents * batch.history_mask.shape[-1]).clamp_min(1)
    pairs = batch.agent_mask[:, :, None] & batch.agent_mask[:, None, :]
    pairs &= ~torch.eye(pairs.shape[-1], dtype=torch.bool, device=pairs.device)
    if radius is not None:
        pairs &= torch.cdist(batch.origin, batch.origin) <= radius
    alone = ~pairs.flatten(1).any(dim=1)
    return WindowStats(raw.clamp_min(NOISE_FLOOR), agents, observed, alone), raw


class DiffusionPredictor:
    """Guided sampling of K joint futures per window with a :class:`TrajectoryModel`, under a policy.

    ``policy`` (:class:`~gftd_core.predict.policy.SamplingPolicy`; None: the ``default`` preset) sets
    the steps, the temperature and its per-window rules, the agent frames and the Jacobian mode;
    ``fields`` override single policy settings (``steps=2``, ``agent_frame="observed"``, ...), and so
    do the settings ``options`` gives (:data:`POLICY_OPTIONS`). The agent frames: ``"observed"``
    (the current position and latest heading, as in training), ``"fitted"`` (a line through each
    agent's observed frames, robust to sensor noise), ``"curve"`` (a quadratic, for turning agents)
    or ``"auto"``, chosen per window by :func:`~gftd_core.predict.policy.plan`.
    A ``selector`` (:mod:`gftd_core.predict.selection`) has ``selector.candidates`` samples drawn per window and
    returns the K asked for as its summary of them (None: the K samples themselves, as in Alg. 1).
    ``compile``: the samplers call the denoiser through ``torch.compile``
    (:class:`~gftd_core.host.compiling.CompiledDenoiser`): the same samples to float rounding, faster calls
    after a warm-up that traces each new shape class.
    """

    def __init__(
        self,
        model: TrajectoryModel,
        guidance: Term | Callable[[StepContext], Tensor] | Sequence[Any] | None = None,
        conditioners: Sequence[ConditionOperator] = (),
        steps: int | None = None,
        options: SamplerOptions | None = None,
        *,
        policy: SamplingPolicy | None = None,
        selector: Selector | None = None,
        compile: bool = False,
        **fields: Any,
    ) -> None:
        self.model = model
        self.selector = selector
        options = options or SamplerOptions()
        if "agent_frame" in fields:
            check_agent_frame(fields["agent_frame"])
        self.policy = effective_policy(policy or SamplingPolicy.preset("default"), options, **fields)
        trained = model.schedule.steps
        if steps is not None:  # an explicit step count is every window's
            if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= trained:
                raise ParameterError(f"steps {steps!r}: this model samples 1 to {trained} steps (its schedule)")
            self.policy = self.policy.with_overrides({"steps": steps, "clean_steps": None})
        denoiser = CompiledDenoiser(model.denoiser) if compile else model.denoiser
        self._build = (denoiser, guidance, conditioners, policy_options(self.policy, options))
        self._samplers: dict[int, GuidedSampler] = {}
        self.sampler = self.sampler_for(min(self.policy.steps, trained))
        self.last: SampleOutput | None = None

    def sampler_for(self, steps: int) -> GuidedSampler:
        """The guided sampler of ``steps`` steps (the model's schedule respaced), built once."""
        if steps not in self._samplers:
            denoiser, guidance, conditioners, options = self._build
            schedule = self.model.schedule
            respaced = schedule if steps == schedule.steps else schedule.respaced(steps)
            sampler = GuidedSampler(denoiser, respaced, guidance, conditioners, options, trained_steps=schedule.steps)
            self._samplers[steps] = sampler
        return self._samplers[steps]

    @property
    def compiled(self) -> bool:
        """Whether the samplers call the denoiser through ``torch.compile`` (the ``compile`` argument)."""
        return isinstance(self._build[0], CompiledDenoiser)

    @property
    def radius(self) -> float | None:
        """The denoiser's interaction radius in metres (None: every pair of agents interacts)."""
        return getattr(self.model.denoiser, "interaction_radius", None)

    @property
    def device(self) -> torch.device:
        """Where the model samples (:meth:`TrajectoryModel.to`); batches are moved there, results stay there."""
        return self.model.device

    @property
    def agent_frame(self) -> AgentFrame:
        return self.policy.agent_frame

    def sample(
        self,
        batch: Batch,
        samples: int,
        generator: torch.Generator | None = None,
        goals: Tensor | None = None,
        goal_mask: Tensor | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> tuple[Tensor, SampleOutput]:
        """World trajectories ``(W, K, N, 20, 2)`` and the raw sampler output (all candidates drawn), on
        the model's device: ``batch`` and the goals are moved there first (:attr:`device`)."""
        drawn = samples if self.selector is None else self.selector.candidates
        if drawn < samples:  # before any sampling, not after
            raise ParameterError(f"selector: {samples} samples asked of {drawn} candidates (raise its candidates)")
        device = self.device
        batch = self.model.batch_on_device(batch)
        goals, goal_mask = (None if x is None else x.to(device) for x in (goals, goal_mask))
        stats, raw = window_stats(batch, self.radius)  # once: the rules and the terms read them
        choices = self._plan(stats)
        groups = self.step_groups(choices)
        if len(groups) > 1 and self.sampler.options.record_x0:
            raise ParameterError(
                "record_x0: this batch's windows sample with different step counts (clean_steps); "
                "record one window at a time, or --set clean_steps=null"
            )
        parts = []
        for steps, index in groups:
            part = (batch, choices, raw, goals, goal_mask)
            if index is not None:
                part = (batch.take(index), choices.take(index), *(_rows(x, index) for x in (raw, goals, goal_mask)))
            parts.append((index, self._sample_group(steps, *part, drawn, generator, progress)))
        world, out = parts[0][1] if len(parts) == 1 else _stitched(parts, batch.size)
        if self.selector is not None:
            with torch.no_grad():
                world = _selected(self.selector, world, batch.agent_mask, samples)
        return world, out

    def step_groups(self, choices: WindowPlan) -> list[tuple[int, Tensor | None]]:
        """The plan's windows grouped by step count, fewest steps first: ``(steps, window indices)``
        (indices None: one group of every window)."""
        full = self.sampler.schedule.steps
        if choices.steps is None:
            return [(full, None)]
        counts = choices.steps.clamp_max(full)
        values = [int(v) for v in counts.unique()]
        if len(values) == 1:
            return [(values[0], None)]
        return [(v, (counts == v).nonzero().flatten()) for v in values]

    @property
    def step_counts(self) -> list[int]:
        """The step counts windows may sample with: ``clean_steps`` where that rule cuts steps, and ``steps``; only
        ``steps`` with a condition operator (RePaint, ``goalpin``), which rewrites the sample after each step."""
        full, clean = self.sampler.schedule.steps, self.policy.clean_steps
        return [full] if clean is None or clean >= full or self.sampler.conditioners else [clean, full]

    def step_count(self, batch: Batch) -> int:
        """The reverse steps :meth:`sample` takes on ``batch``, every group's together (a progress bar's total)."""
        return sum(steps for steps, _ in self.step_groups(self.plan(batch)))

    def _sample_group(
        self,
        steps: int,
        batch: Batch,
        choices: WindowPlan,
        raw: Tensor,
        goals: Tensor | None,
        goal_mask: Tensor | None,
        drawn: int,
        generator: torch.Generator | None,
        progress: Callable[[int], None] | None,
    ) -> tuple[Tensor, SampleOutput]:
        """Alg. 1 on windows that share a step count: world trajectories ``(W, drawn, N, 20, 2)`` and the
        sampler's output."""
        batch = self.framed(batch, choices)
        problem = self.model.problem(batch, goals, goal_mask, noise_std=raw)
        rows = {"temperature": choices.temperature, "exact": choices.exact}
        sampler = self.sampler_for(steps)
        out = sampler.sample(self.model.context(batch), problem, drawn, generator, progress, **rows)
        with torch.no_grad():
            world = out.per_window(self.model.decode(out.z0, problem.expand(drawn)))
        return world, out

    def plan(self, batch: Batch) -> WindowPlan:
        """The policy's per-window choices for ``batch``."""
        return self._plan(window_stats(batch, self.radius)[0])

    def _plan(self, stats: WindowStats) -> WindowPlan:
        """:func:`~gftd_core.predict.policy.plan`, every window at ``steps`` where :attr:`step_counts` holds one
        count (a condition operator among them: the ``clean_steps`` rule is for guidance alone)."""
        choices = plan(self.policy, stats)
        return choices if len(self.step_counts) > 1 else replace(choices, steps=None)

    def framed(self, batch: Batch, choices: WindowPlan | None = None) -> Batch:
        """``batch`` in the agent frames the plan chose: fitted lines, fitted quadratics or the observed ones."""
        choices = self.plan(batch) if choices is None else choices
        origin, angle = batch.origin, batch.angle
        for mask, degree in ((choices.curve, FIT_DEGREE["curve"]), (choices.fitted, FIT_DEGREE["fitted"])):
            if bool(mask.any()):
                o, a = fitted_frame(batch.history, batch.history_mask, batch.origin, batch.angle, degree)
                origin, angle = torch.where(mask[:, None, None], o, origin), torch.where(mask[:, None], a, angle)
        if origin is batch.origin:
            return batch
        return batch.reframed(origin, angle)

    def predict(self, batch: Batch, samples: int, generator: torch.Generator | None = None) -> Tensor:
        """Futures ``(W, K, N, 12, 2)`` in metres (the evaluation protocol)."""
        world, self.last = self.sample(batch, samples, generator)
        return world[:, :, :, OBS_LEN:]


def _rows(x: Tensor | None, index: Tensor) -> Tensor | None:
    return None if x is None else x[index]


def _stitched(parts: list[tuple[Tensor, tuple[Tensor, SampleOutput]]], windows: int) -> tuple[Tensor, SampleOutput]:
    """The world trajectories and the output of a batch sampled as groups ``(window indices, (world, output))``."""
    first = parts[0][1][0]
    world = first.new_full((windows, *first.shape[1:]), math.nan)
    for index, (part, _) in parts:
        world[index] = part
    return world, SampleOutput.joined([(index, out) for index, (_, out) in parts], windows)


def _selected(selector: Selector, world: Tensor, agent_mask: Tensor, samples: int) -> Tensor:
    """``selector``'s ``samples`` of the drawn ``world``, refused with a one-line error if misshapen."""
    chosen = selector(world, agent_mask, samples)
    expected = (world.shape[0], samples, *world.shape[2:])
    if tuple(chosen.shape) != expected:
        name = type(selector).__name__
        raise PluginError(f"selector {name} returned shape {tuple(chosen.shape)}, expected {expected}")
    return chosen
