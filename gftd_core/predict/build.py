"""The one way to build a :class:`~gftd_core.predict.predictor.DiffusionPredictor`.

``gftd sample``, ``gftd eval``, :class:`gftd_core.api.Sampler` and the benchmarks all call
:func:`build_predictor`: a checkpoint (a bundled name, a folder or a loaded model), the guidance
as a spec string (``rec,goal:tolerance=0.2``, resolved through the registries) or as term objects,
and the sampler and predictor settings.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from gftd_core.host.guidance import ConditionOperator, Term
from gftd_core.host.loading import Registries, load_registries
from gftd_core.host.runtime import resolve_device
from gftd_core.host.sampler import SamplerOptions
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
    **settings: Any,
) -> DiffusionPredictor:
    """A predictor for ``checkpoint`` under ``guidance`` and a sampling policy.

    A spec's condition operators (``repaint``) join ``conditioners``; ``select`` is a selector or its
    spec (``kmeans:candidates=60``); ``policy`` a preset name, a TOML file or a policy (None: the
    checkpoint's ``sampling.toml``, else ``default``); ``settings`` override single policy settings
    (``agent_frame="observed"``, ...); ``device`` where the model samples (``cpu``, ``cuda``, ``mps``,
    ``auto``; None: a checkpoint on the CPU, a loaded model where it is). Registries are loaded only
    where a name needs them.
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
    return DiffusionPredictor(model, terms, conditioners, steps, options, policy=chosen, selector=selector, **settings)


def is_spec(guidance: Guidance) -> bool:
    """Whether ``guidance`` names its terms (a string, or parsed ``(name, params)`` entries)."""
    if isinstance(guidance, str):
        return True
    return isinstance(guidance, list) and bool(guidance) and all(isinstance(e, tuple) for e in guidance)
