"""Sampling policies: every inference setting in one model, chosen per window by one function.

A :class:`SamplingPolicy` holds the steps, the guidance spec, the temperature and its per-window
rules, the agent frame and its thresholds, the guidance floor, the Jacobian mode and the selector.
Policies are data: the presets ``default`` (chosen on val), ``paper`` (Algorithm 1 as published)
and ``fast`` ship as TOML files in ``gftd_core/policies/``, and a checkpoint may carry the policy it
was tuned with (``sampling.toml`` beside ``model.json``). The evidence for each value of the
presets is in docs/choices.md.

:func:`plan` is the one place where a window's statistics (:class:`WindowStats`: its estimated
history noise, agent count and observed fraction) become that window's choices
(:class:`WindowPlan`: temperature, agent frame, exact Jacobian, step count). An override changes its key and
nothing else (:meth:`SamplingPolicy.with_overrides`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import tomllib
import torch
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from torch import Tensor

from gftd_core.host.errors import ParameterError
from gftd_core.host.registry import format_validation_error
from gftd_core.host.sampler import StepSize, Variance

AgentFrame = Literal["auto", "observed", "fitted", "curve"]
PRESETS = ("default", "paper", "fast")
POLICY_FILE = "sampling.toml"
"""The policy a checkpoint folder carries beside its ``model.json``."""


class SamplingPolicy(BaseModel):
    """Every inference setting of a predictor (docs/choices.md for the presets' values).

    ``steps``: sampling steps (at most the model's); ``guidance`` and ``select``: specs as on the
    command line; ``temperature``: τ of every window, unless ``noisy_temperature`` (windows whose
    estimated history noise exceeds ``noisy_std``) or ``solo_temperature`` (single-agent windows)
    apply (None: that rule off); ``agent_frame`` with its thresholds ``noisy_std`` and ``curve_std``
    (None: no curve band); ``min_snr``: no guidance below this SNR; ``jacobian_snr`` and
    ``fast_jacobian``: how the guidance gradient goes through the denoiser; ``exact_observed``:
    windows that observed less than this fraction of their history frames take the exact Jacobian
    (None: none). The guidance step itself: ``step_size``, ``variance``, ``clip`` and
    ``guide_last_step`` as :class:`~gftd_core.host.sampler.SamplerOptions` defines them, and, where an
    energy term (``goal``, ``keepout``, ...) is active, the line search's largest step multiple
    ``line_search`` and the least number of guidance corrections ``corrections`` (None: no line
    search; one correction a step), and ``x0_clip``, the clamp of x̂0 in the ancestral step that keeps
    few-step runs in the data's range, at the steps whose α_t is below ``x0_clip_alpha`` (unset: every
    step). ``clean_steps``: fewer steps for the windows that need no more (a history whose σ̂ is at most
    ``noisy_std`` and of which at least ``sparse_observed`` was observed), the others at ``steps``, as are all
    windows of a run with a condition operator (RePaint, ``goalpin``: the predictor's rule). A
    predictor copies these into its sampler's options
    (:func:`~gftd_core.predict.predictor.policy_options`), so no inference setting has a value of its own
    outside the policy.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    steps: int = Field(ge=1, description="sampling steps, at most the model's")
    guidance: str = Field(description="guidance spec, as --guidance")
    select: str | None = Field(None, description="selector spec, as --select (unset: the samples themselves)")
    temperature: float = Field(gt=0, allow_inf_nan=False, description="τ of every window but those below")
    noisy_temperature: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="τ of windows whose history σ̂ exceeds noisy_std (unset: off)"
    )
    solo_temperature: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="τ of single-agent windows (unset: off)"
    )
    agent_frame: AgentFrame = Field(description="agent frames: auto, observed, fitted (line) or curve (quadratic)")
    noisy_std: float = Field(gt=0, description="σ̂ (m) above which a window is noisy: line frame, noisy_temperature")
    curve_std: float | None = Field(
        None, gt=0, description="σ̂ (m) from which, up to noisy_std, auto takes the curve frame"
    )
    min_snr: float = Field(ge=0, description="no guidance at steps with SNR below this")
    jacobian_snr: float = Field(
        gt=0, description="SNR from which the guidance holds the denoiser's output fixed (inf: never)"
    )
    fast_jacobian: bool = Field(description="guidance through the denoiser's node-path Jacobian, not its exact one")
    exact_observed: float | None = Field(
        None,
        ge=0,
        le=1,
        description="windows that observed less than this share of their history take the exact Jacobian",
    )
    step_size: StepSize = Field(
        description="guidance step λ_t of constant-rule terms: constant (Alg. 1), annealed or posterior"
    )
    variance: Variance = Field(
        description="reverse-step noise: beta (σ² = β_t, Alg. 1), posterior (β̃_t) or ddim (none: DDIM, η = 0)"
    )
    clip: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="bound on each row's guidance change in one step (unset: none)"
    )
    guide_last_step: bool = Field(description="constant-rule terms also guide the last step (t = 0)")
    line_search: float | None = Field(
        None,
        gt=0,
        allow_inf_nan=False,
        description="largest multiple of the guidance step the line search takes where an energy term is active "
        "(unset: no line search)",
    )
    corrections: int | None = Field(
        None, ge=1, description="least guidance corrections a run makes where an energy is active (unset: one a step)"
    )
    x0_clip: float | None = Field(
        None,
        gt=0,
        allow_inf_nan=False,
        description="clamp of x̂0 (standardised latent) in the ancestral step, for runs of few steps (unset: none)",
    )
    x0_clip_alpha: float | None = Field(
        None,
        gt=0,
        le=1,
        description="x0_clip applies only at steps whose α_t is below this (unset: at every step)",
    )
    clean_steps: int | None = Field(
        None,
        ge=1,
        description="steps of clean windows: σ̂ at most noisy_std, at least sparse_observed of the history seen; "
        "with a condition operator (repaint, goalpin) every window takes steps (unset: every window at steps)",
    )
    sparse_observed: float | None = Field(
        None,
        ge=0,
        le=1,
        description="windows that observed less than this share of their history are sparse: they keep steps",
    )

    @classmethod
    def preset(cls, name: str) -> SamplingPolicy:
        """A shipped preset by name (:data:`PRESETS`), read once per process (policies are frozen)."""
        if name not in PRESETS:
            raise ParameterError(f"policy '{name}': expected a file or one of {', '.join(PRESETS)}")
        return _shipped(name)

    @classmethod
    def load(cls, path: Path) -> SamplingPolicy:
        """A policy from a TOML file."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ParameterError(f"policy file {path}: {exc.strerror}") from None
        return cls._parse(text, f"policy file {path}")

    @classmethod
    def _parse(cls, text: str, where: str) -> SamplingPolicy:
        try:
            return cls.model_validate(tomllib.loads(text))
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{where}: not valid TOML ({exc})") from None
        except ValidationError as exc:
            raise ParameterError(f"{where}: {format_validation_error(exc)}") from None

    def with_overrides(self, items: list[str] | dict[str, Any]) -> SamplingPolicy:
        """The policy with each ``key=value`` (values read as YAML scalars; ``null`` switches a rule
        off) replacing that key and nothing else."""
        changes = dict(items) if isinstance(items, dict) else dict(_override(item) for item in items)
        unknown = sorted(set(changes) - set(type(self).model_fields))
        if unknown:
            known = ", ".join(type(self).model_fields)
            raise ParameterError(f"--set {unknown[0]}: not a policy setting; known: {known}")
        try:
            return type(self).model_validate({**self.model_dump(), **changes})
        except ValidationError as exc:
            raise ParameterError(f"--set: {format_validation_error(exc)}") from None

    def to_toml(self) -> str:
        """The policy as TOML (unset optional settings left out)."""
        lines = []
        for key, value in self.model_dump(exclude_none=True).items():
            shown = "inf" if value == math.inf else str(value).lower() if isinstance(value, bool) else repr(value)
            lines.append(f"{key} = {shown}" if not isinstance(value, str) else f'{key} = "{value}"')
        return "\n".join(lines) + "\n"


@functools.cache
def _shipped(name: str) -> SamplingPolicy:
    """The parsed preset file ``gftd_core/policies/<name>.toml``."""
    text = (resources.files("gftd_core") / "policies" / f"{name}.toml").read_text()
    return SamplingPolicy._parse(text, f"policy '{name}'")


def markdown_table(policy: SamplingPolicy) -> str:
    """The policy as a Markdown table of setting, value and meaning (README's table of the defaults)."""
    rows = ["| setting | value | meaning |", "|---|---|---|"]
    for key, info in type(policy).model_fields.items():
        value = getattr(policy, key)
        shown = "unset" if value is None else f"`{value}`"
        rows.append(f"| `{key}` | {shown} | {info.description} |")
    return "\n".join(rows) + "\n"


def _override(item: str) -> tuple[str, Any]:
    key, eq, value = item.partition("=")
    if not eq or not key.strip():
        raise ParameterError(f"--set '{item}': expected key=value")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    if isinstance(parsed, str) and parsed.strip().lower() in ("inf", "+inf", ".inf"):
        parsed = math.inf
    return key.strip(), parsed


def resolve_policy(policy: str | Path | SamplingPolicy | None, checkpoint_dir: Path | None = None) -> SamplingPolicy:
    """A policy object from a preset name, a TOML file or None (the checkpoint's ``sampling.toml``
    if it has one, else ``default``)."""
    if isinstance(policy, SamplingPolicy):
        return policy
    if policy is None:
        carried = checkpoint_dir / POLICY_FILE if checkpoint_dir is not None else None
        if carried is not None and carried.is_file():
            return SamplingPolicy.load(carried)
        return SamplingPolicy.preset("default")
    if str(policy) in PRESETS:
        return SamplingPolicy.preset(str(policy))
    return SamplingPolicy.load(Path(policy))


@dataclass(frozen=True)
class WindowStats:
    """What the per-window rules read, computed once per batch: ``noise_std`` ``(W,)`` the history's
    σ̂ (metres, at least the rules' floor), ``agents`` ``(W,)``, ``observed`` ``(W,)`` the share of the
    real agents' history frames that were observed, and ``alone`` ``(W,)`` bool: no two agents within
    the model's interaction radius (a single agent, with the dense graph), the windows the solo rule
    reads, so an agent too far away to interact does not change a walker's temperature."""

    noise_std: Tensor
    agents: Tensor
    observed: Tensor
    alone: Tensor


@dataclass(frozen=True)
class WindowPlan:
    """Per-window choices: ``temperature`` ``(W,)`` (None: the policy's for every window), the frame
    masks ``fitted`` and ``curve`` ``(W,)`` (neither: the observed frame), ``exact`` ``(W,)`` (None:
    no window takes the exact Jacobian) and ``steps`` ``(W,)`` each window's step count (None: the
    policy's ``steps`` for every window)."""

    temperature: Tensor | None
    fitted: Tensor
    curve: Tensor
    exact: Tensor | None
    steps: Tensor | None = None

    def take(self, index: Tensor) -> WindowPlan:
        """The plan of the windows ``index`` (in that order)."""
        parts = (getattr(self, f.name) for f in fields(self))
        return WindowPlan(*(None if x is None else x[index] for x in parts))


def plan(policy: SamplingPolicy, stats: WindowStats) -> WindowPlan:
    """The policy's choices for each window (the class docstrings name the rules)."""
    noisy = stats.noise_std > policy.noisy_std
    tau = torch.full(stats.agents.shape, policy.temperature, device=stats.agents.device)
    if policy.solo_temperature is not None:
        tau = torch.where(stats.alone, policy.solo_temperature, tau)
    if policy.noisy_temperature is not None:
        tau = torch.where(noisy, policy.noisy_temperature, tau)
    temperature = None if bool((tau == policy.temperature).all()) else tau
    frame = policy.agent_frame
    none = torch.zeros_like(noisy)
    if frame == "auto":
        curvy = (stats.noise_std > policy.curve_std) & ~noisy if policy.curve_std is not None else none
        fitted, curve = noisy, curvy
    else:
        fitted, curve = (~none if frame == "fitted" else none), (~none if frame == "curve" else none)
    exact = None if policy.exact_observed is None else stats.observed < policy.exact_observed
    return WindowPlan(temperature, fitted, curve, exact, _window_steps(policy, stats, noisy))


def _window_steps(policy: SamplingPolicy, stats: WindowStats, noisy: Tensor) -> Tensor | None:
    """``(W,)`` step counts: ``clean_steps`` for clean windows, ``steps`` for noisy and sparse ones (None:
    every window at ``steps``)."""
    if policy.clean_steps is None or policy.clean_steps >= policy.steps:
        return None
    clean = ~noisy
    if policy.sparse_observed is not None:
        clean &= stats.observed >= policy.sparse_observed
    full = torch.full(stats.agents.shape, policy.steps, dtype=torch.long, device=stats.agents.device)
    return torch.where(clean, policy.clean_steps, full)
