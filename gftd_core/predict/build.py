"""The one way to build a :class:`~gftd_core.predict.predictor.DiffusionPredictor`.

``gftd sample``, ``gftd eval``, :class:`gftd_core.api.Sampler` and the benchmarks all call
:func:`build_predictor`: a checkpoint (a bundled name, a folder or a loaded model), the guidance
as a spec string (``rec,goal:tolerance=0.2``, resolved through the registries) or as term objects,
and the sampler and predictor settings.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from gftd_core.host.errors import GftdWarning
from gftd_core.host.guidance import ConditionOperator, Term
from gftd_core.host.loading import Registries, load_registries
from gftd_core.host.runtime import resolve_device
from gftd_core.host.sampler import GuidedSampler, SamplerOptions
from gftd_core.host.spec import Spec, build_guidance, build_selector
from gftd_core.model.checkpoint import load_model, resolve
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.predict.policy import SamplingPolicy, resolve_policy
from gftd_core.predict.predictor import DiffusionPredictor
from gftd_core.predict.selection import Selector

Guidance = str | Spec | Term | Callable | Sequence[Any] | None
"""A spec (a ``--guidance`` string or its parsed entries), a term, a callable, a list of terms, or None."""


def build_predictor(
    checkpoint: str | Path | TrajectoryModel,
    guidance: Guidance = "rec",
    *,
    conditioners: Sequence[ConditionOperator] = (),
    steps: int | None = None,
    options: SamplerOptions | None = None,
    select: str | Selector | None = None,
    registries: Registries | None = None,
    policy: str | Path | SamplingPolicy | None = None,
    device: str | torch.device | None = None,
    compile: bool = False,
    **settings: Any,
) -> DiffusionPredictor:
    """A predictor for ``checkpoint`` under ``guidance`` and a sampling policy.

    A spec's condition operators (``repaint``) join ``conditioners``; ``select`` is a selector or its
    spec (``kmeans:candidates=60``); ``policy`` a preset name, a TOML file or a policy (None: the
    checkpoint's ``sampling.toml``, else ``default``); ``settings`` override single policy settings
    (``agent_frame="observed"``, ...); ``device`` where the model samples (``cpu``, ``cuda``, ``mps``,
    ``auto``; None: a checkpoint on the CPU, a loaded model where it is); ``compile`` calls the denoiser
    through ``torch.compile`` (:class:`~gftd_core.host.compiling.CompiledDenoiser`). Registries are loaded
    only where a name needs them.
    """
    needs_names = is_spec(guidance) or isinstance(select, str)
    regs = registries or (load_registries() if needs_names or not isinstance(checkpoint, TrajectoryModel) else None)
    model = checkpoint if isinstance(checkpoint, TrajectoryModel) else load_model(checkpoint, regs, device)[0]
    if isinstance(checkpoint, TrajectoryModel) and device is not None:
        model = model.to(resolve_device(device))
    folder = None if isinstance(checkpoint, TrajectoryModel) else resolve(checkpoint)
    chosen = resolve_policy(policy, folder)
    terms: Any = guidance
    if is_spec(guidance):
        terms, ops = build_guidance(guidance, regs)
        conditioners = [*ops, *conditioners]
    selector = build_selector(select, regs) if isinstance(select, str) else select
    predictor = DiffusionPredictor(
        model, terms, conditioners, steps, options, policy=chosen, selector=selector, compile=compile, **settings
    )
    few = [line for steps in predictor.step_counts for line in few_step_notes(predictor.sampler_for(steps))]
    for line in [*idle_terms(predictor.sampler), *few]:
        warnings.warn(line, GftdWarning, stacklevel=2)
    return predictor


FEW_STEPS = 25
"""Below this many steps a run without ``x0_clip`` is warned about (docs/choices.md, "Few steps")."""


def few_step_notes(sampler: GuidedSampler) -> list[str]:
    """A line when a model's schedule is respaced to few steps and x̂0 is not clamped: the first ancestral
    step of a respaced cosine schedule divides ε's error by √α_t (about 350 at 10 of 100 steps), which
    throws samples far away. A model sampled on its own schedule, however short, is not warned about."""
    steps = sampler.schedule.steps
    if steps >= min(FEW_STEPS, sampler.trained_steps) or sampler.options.x0_clip is not None:
        return []
    return [
        f"{steps} sampling steps without x0_clip: samples can land far outside plausible speeds; "
        "--set x0_clip=5 (as the fast policy does) or take at least 25 steps"
    ]


def idle_terms(sampler: GuidedSampler) -> list[str]:
    """A line for each guidance term that guides none of ``sampler``'s steps: weight 0, or an active
    window (``start``/``stop``) that no step falls in. (Steps below the SNR floor ``min_snr`` and the
    last step, which only energies guide, are not counted against a term: very few steps, ``--steps 2``,
    can leave a term with no guided step and no warning.)"""
    lines = []
    steps = range(sampler.schedule.steps)
    for name, term in zip(sampler.names, sampler.terms, strict=True):
        in_window = [i for i in steps if term.active(sampler.progress(i))]
        if getattr(term, "weight", 1.0) == 0:
            lines.append(f"guidance '{name}' has weight 0: it guides no step")
        elif not in_window:
            window = f" (start={term.start:g}, stop={term.stop:g})" if type(term).active is Term.active else ""
            lines.append(
                f"guidance '{name}' guides none of the {len(steps)} sampling steps: none falls in its active "
                f"window{window}; widen the window or take more --steps"
            )
    return lines


def is_spec(guidance: Guidance) -> bool:
    """Whether ``guidance`` names its terms (a string, or parsed ``(name, params)`` entries)."""
    if isinstance(guidance, str):
        return True
    return isinstance(guidance, list) and bool(guidance) and all(isinstance(e, tuple) for e in guidance)
