"""Contracts for guidance terms and condition operators (paper §III-D, Alg. 1).

A :class:`Problem` holds what sampling is conditioned on; a :class:`StepContext`
is the one typed object handed to every term and operator at every step.
:class:`Term` is the base of guidance terms and supports weighted sums::

    total = Reconstruction() + 0.1 * Repeller(radius=0.5)
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, Protocol

import torch
from pydantic import BaseModel, ConfigDict, Field, field_validator
from torch import Tensor

from gftd_core.host.errors import ParameterError
from gftd_core.host.schedule import NoiseSchedule

if TYPE_CHECKING:
    from gftd_core.host.joint import AgentResiduals

Decoder = Callable[[Tensor, "Problem"], Tensor]
"""Latent ``(B, N, D)`` -> world metres ``(B, N, T, 2)``, differentiable."""


class AffineMap(NamedTuple):
    """x = A z + b: one agent's latent ``z`` ``(k,)`` to metres ``x`` of some frames, in its agent frame.

    ``matrix`` A ``(2F, k)`` and ``offset`` b ``(2F,)``, rows frame-major ``[x_f0, y_f0, x_f1, ...]``: the
    linear part of the decoder, which hard conditioners (RePaint, goal pinning) project onto.
    """

    matrix: Tensor
    offset: Tensor


StepRule = Literal["constant", "posterior", "energy"]
"""How a term's gradient is stepped: ``constant`` (the options' ``step_size``, Alg. 1), ``posterior``
(β_t/√α_t: a likelihood's exact posterior score, ``gauss``) or ``energy`` (ΠGDM's update, see
:meth:`~gftd_core.host.sampler.GuidedSampler._energy_step`; every built-in constraint energy).
docs/guidance.md."""


@dataclass
class Problem:
    """What sampling is conditioned on, batch-first over windows (``W``).

    ``history``: ``(W, N, H, 2)`` observed positions in metres (any value where
    missing); ``history_mask``: ``(W, N, H)`` bool, ``True`` where observed;
    ``agent_mask``: ``(W, N)`` bool; ``goals``: ``(W, N, 2)`` with ``goal_mask``
    ``(W, N)``; ``extras``: plugin data with a leading ``W`` dimension (the
    per-agent transforms, for example). ``decoder`` maps latents to metres;
    decoded trajectories hold ``history_steps`` observed frames (the last is
    the current frame) then the future, ``dt`` seconds apart. ``frame_cov``
    ``(T, T)``: the metres² that a unit of every latent coordinate puts on
    (and between) the frames of any agent's trajectory, C = A Aᵀ for the
    decoder's linear part A (x and y averaged); energies read it through
    :meth:`StepContext.covariance` (None: a decoder without one, covariance 0).
    ``noise_std`` ``(W,)``: the history's noise σ̂ per window
    (:func:`~gftd_core.data.frames.estimate_noise_std` without a floor), computed once by the
    predictor for every term and rule that reads it (None: not estimated). ``history_operator`` and
    ``goal_operator``: the decoder's linear maps onto the observed frames and onto the final frame
    (:class:`AffineMap`; None: a decoder without them).
    """

    agent_mask: Tensor
    decoder: Decoder | None = None
    history_steps: int = 8
    dt: float = 0.4
    history: Tensor | None = None
    history_mask: Tensor | None = None
    goals: Tensor | None = None
    goal_mask: Tensor | None = None
    extras: dict[str, Tensor] = field(default_factory=dict)
    frame_cov: Tensor | None = None
    noise_std: Tensor | None = None
    history_operator: AffineMap | None = None
    goal_operator: AffineMap | None = None

    def expand(self, samples: int) -> Problem:
        """Repeat every per-window tensor ``samples`` times (window-major rows)."""

        def rep(x: Any) -> Any:
            return x.repeat_interleave(samples, dim=0) if isinstance(x, Tensor) else x

        skip = ("extras", "decoder", "frame_cov", "history_operator", "goal_operator")
        changes = {f.name: rep(getattr(self, f.name)) for f in fields(self) if f.name not in skip}
        return replace(self, **changes, extras={k: rep(v) for k, v in self.extras.items()})

    def decode(self, latent: Tensor) -> Tensor:
        if self.decoder is None:
            raise ValueError("this problem has no decoder from latents to metres")
        return self.decoder(latent, self)


@dataclass
class StepContext:
    """Everything a term or operator sees at one reverse step ``i`` (trained ``t``).

    ``progress`` is ``t / (T - 1)``: 1 at pure noise, 0 at the last step.
    ``clean``: ``x0`` is a finished sample, not an estimate (the final losses), so
    :attr:`uncertainty` is 0.
    ``x0`` is the Tweedie estimate in the latent (Alg. 1 line 5); ``world``
    decodes it to metres through the problem's decoder, graph intact.
    """

    i: int
    t: int
    progress: float
    schedule: NoiseSchedule
    z_t: Tensor
    eps: Tensor
    x0: Tensor
    problem: Problem
    windows: int
    samples: int
    generator: torch.Generator | None = None
    clean: bool = False

    @cached_property
    def world(self) -> Tensor:
        return self.problem.decode(self.x0)

    @cached_property
    def world_jacobian(self) -> Tensor:
        """``(B, N, T, 2, k)``: ∂world/∂x̂0 of each agent's positions by its own latent, at x̂0, without gradient.

        The decoder's linearisation (exact for the PCA decoder, agent transforms included), one forward-mode
        derivative per latent coordinate. What :func:`~gftd_core.host.joint.joint_energy` carries the
        latent's uncertainty to an agent's residuals with.
        """
        x0 = self.x0.detach()
        basis = torch.eye(x0.shape[-1], dtype=x0.dtype, device=x0.device)[:, None, None].expand(-1, *x0.shape)

        def column(unit: Tensor) -> Tensor:
            return torch.func.jvp(lambda z: self.problem.decode(z), (x0,), (unit,))[1]

        return torch.func.vmap(column, out_dims=-1)(basis)

    def moved(self, x0: Tensor) -> StepContext:
        """This step at another x̂0 (a line search's trial point), linearised where this one is: the decoder's
        :attr:`world_jacobian` at this x̂0 is shared, not recomputed (the same, for a linear decoder)."""
        trial = replace(self, x0=x0)
        if "world_jacobian" in self.__dict__:
            trial.__dict__["world_jacobian"] = self.__dict__["world_jacobian"]
        return trial

    @property
    def uncertainty(self) -> float:
        """1 - ᾱ_t: Cov(x0 | z_t) ≈ (1 - ᾱ_t) I of the standardised latent (ΠGDM); 0 when ``clean``."""
        return 0.0 if self.clean else float(1 - self.schedule.alpha_bars[self.i])

    def covariance(self, rows: Tensor) -> Tensor:
        """Metres² per unit latent variance of, and between, the frame combinations ``rows`` ``(F, T)``.

        Row f weighs the frames of one quantity (a one-hot row: a position; ``[-1, 1]`` over two
        frames divided by dt: a velocity): ``R C Rᵀ`` ``(F, F)`` for the problem's ``frame_cov`` C,
        zeros without one.
        """
        cov = self.problem.frame_cov
        if cov is None:
            return rows.new_zeros(rows.shape[0], rows.shape[0])
        return rows @ cov.to(rows) @ rows.T


def _check_energy_args(residual: object, rows: object, mask: object) -> None:
    """One-line :class:`ParameterError` for :func:`gaussian_energy` arguments of the wrong kind or shape."""
    if not isinstance(residual, Tensor) or residual.ndim < 2:
        raise ParameterError("gaussian_energy: residual must be a tensor (..., F, D)")
    if not isinstance(rows, Tensor) or rows.ndim != 2 or rows.shape[0] != residual.shape[-2]:
        got = tuple(rows.shape) if isinstance(rows, Tensor) else type(rows).__name__
        frames = residual.shape[-2]
        raise ParameterError(f"gaussian_energy: rows must be ({frames}, T), one per residual frame; got {got}")
    if mask is not None and (not isinstance(mask, Tensor) or mask.shape[-1:] != residual.shape[-2:-1]):
        raise ParameterError(f"gaussian_energy: mask must be a bool tensor (..., {residual.shape[-2]})")


def gaussian_energy(
    residual: Tensor, tolerance: float | Tensor, ctx: StepContext, rows: Tensor, mask: Tensor | None = None
) -> Tensor:
    """½ Σ_d ρ_dᵀ (s² I + (1 - ᾱ_t) R C Rᵀ)⁻¹ ρ_d: -log N(ρ; 0, s² I) of residuals in physical units.

    ``residual`` ``(..., F, D)``: one residual per frame combination of ``rows`` ``(F, T)``
    (:meth:`StepContext.covariance`) and coordinate (D = 2 for a position, 1 for a distance);
    ``tolerance`` s (metres, m/s, ...; a number or broadcastable to ``(...)``) is the spread the user
    accepts around the constraint; ``mask`` ``(..., F)`` marks the residuals that count (default:
    all), the others are left out of the system, not only zeroed. (1 - ᾱ_t) R C Rᵀ is ΠGDM's
    Cov(x0 | z_t) ≈ (1 - ᾱ_t) I of the standardised latent carried to the residuals with their
    correlations, so that the sampler's energy step (``step_rule = "energy"``) moves the residuals of
    a linear constraint by the factor (1-ᾱ_t)G (s² I + (1-ᾱ_t)G)⁻¹, G = R C Rᵀ, whose eigenvalues
    are all below 1, whatever s and however many correlated residuals (docs/guidance.md).
    Returns the energies, shape ``(...)``. Only the entries of ``(...)`` with a residual in ``mask`` are
    solved for (a repeller's pairs are mostly apart); the others are zero.
    """
    _check_energy_args(residual, rows, mask)
    lead, f = residual.shape[:-2], rows.shape[0]
    s2 = torch.as_tensor(tolerance, dtype=residual.dtype, device=residual.device).square()[..., None, None]
    eye = torch.eye(f, dtype=residual.dtype, device=residual.device)
    system = (s2 * eye + ctx.uncertainty * ctx.covariance(rows)).expand(*lead, f, f)
    if mask is None:
        return 0.5 * (residual * torch.linalg.solve(system, residual)).sum((-2, -1))
    mask = mask.expand(residual.shape[:-1])
    residual = residual * mask.unsqueeze(-1).to(residual.dtype)
    energy = residual.sum((-2, -1)) * 0  # zero where nothing counts, still on the autograd graph
    active = mask.any(-1)
    if not bool(active.any()):
        return energy
    counted = mask[active]  # (A, F): only these entries' systems are built and solved
    pair = counted.unsqueeze(-1) & counted.unsqueeze(-2)
    system = torch.where(pair, system[active], (s2 * eye).expand(*lead, f, f)[active])
    chosen = residual[active]
    return energy.masked_scatter(active, 0.5 * (chosen * torch.linalg.solve(system, chosen)).sum((-2, -1)))


class TermParams(BaseModel):
    """Parameters every guidance term shares: weight and active window.

    ``start``/``stop`` are fractions of the schedule (``progress``, 1 = pure
    noise): the term is active while ``stop <= progress <= start``.
    """

    model_config = ConfigDict(extra="forbid")
    weight: float = Field(1.0, ge=0, allow_inf_nan=False, description="multiplier of the loss")
    start: float = Field(1.0, ge=0, le=1, description="active from this progress (1 = first step)")
    stop: float = Field(0.0, ge=0, le=1, description="active down to this progress (0 = last step)")

    @field_validator("weight", "start", "stop", mode="before")
    @classmethod
    def _number_not_bool(cls, value: Any) -> Any:
        """``weight=true`` is a mistake, not 1."""
        if isinstance(value, bool):
            raise ValueError("expected a number, not true/false")
        return value


class GuidanceTerm(Protocol):
    """What the sampler needs of a guidance term."""

    name: str

    def loss(self, ctx: StepContext) -> Tensor:
        """One loss per (window, sample) row: shape ``(B,)``."""
        ...

    def active(self, progress: float) -> bool: ...


class ConditionOperator(Protocol):
    """A hard-conditioning step applied to ``z_{t-1}`` after the guided step."""

    name: str

    def apply(self, z_prev: Tensor, ctx: StepContext) -> Tensor: ...


class Term:
    """Base class of guidance terms: weight, active window, composition.

    Subclasses implement :meth:`raw_loss`; :meth:`loss` multiplies it by the
    weight. The term is active while ``stop <= progress <= start``.
    ``step_rule`` says how the sampler steps its gradient
    (:data:`StepRule`, read through :meth:`rule`): ``"energy"`` for an energy in
    physical units (:func:`gaussian_energy`; every built-in constraint), whose
    weight is then a tempering exponent (1: the energy as written) that keeps
    its meaning at any step count and beside any other energy
    (docs/guidance.md); ``"posterior"`` (or ``likelihood = True``) for a
    likelihood of the observation taken with the exact posterior factor
    β_t/√α_t (``gauss``); None, the constant step λ_t = stride of Alg. 1
    (``rec``, plain callables).
    """

    name: str = "term"
    likelihood: bool = False
    step_rule: StepRule | None = None

    def __init__(self, weight: float = 1.0, start: float = 1.0, stop: float = 0.0) -> None:
        for label, value in (("weight", weight), ("start", start), ("stop", stop)):
            if isinstance(value, bool) or not _is_real(value):
                raise ParameterError(f"guidance '{self.name}': {label} must be a number, got {value!r:.40}")
        self.weight = float(weight)
        self.start = float(start)
        self.stop = float(stop)

    def raw_loss(self, ctx: StepContext) -> Tensor:
        raise NotImplementedError

    def agent_residuals(self, ctx: StepContext) -> AgentResiduals | None:
        """The residuals this energy puts on each agent's own trajectory, or None (the default).

        An energy that gives them is solved in one system with the other such energies active at
        the same step (:func:`gftd_core.host.joint.joint_energy`, docs/guidance.md): their sum is
        replaced by the joint likelihood of all their residuals, plus each one's :meth:`pair_energy`.
        Alone, the term's :meth:`raw_loss` is used; on a finished sample (no prior uncertainty) it
        must equal the joint energy of its own residuals plus its pair energy.
        """
        return None

    def pair_energy(self, ctx: StepContext) -> Tensor | None:
        """``(B,)`` the part of the energy over pairs of agents, kept out of the joint system (None: none)."""
        return None

    def loss(self, ctx: StepContext) -> Tensor:
        return self.weight * self.raw_loss(ctx)

    def active(self, progress: float) -> bool:
        return self.stop <= progress <= self.start

    def rule(self) -> StepRule:
        """How the sampler steps this term: ``step_rule``, else ``posterior`` for a likelihood, else ``constant``."""
        if self.step_rule is not None:
            return self.step_rule
        return "posterior" if self.likelihood else "constant"

    def terms(self) -> list[Term]:
        """The leaf terms this object stands for (itself, for a leaf)."""
        return [self]

    def __mul__(self, factor: float) -> Term:
        if isinstance(factor, bool) or not _is_real(factor):
            raise ParameterError(
                f"guidance '{self.name}' * {factor!r}: a term is scaled by a number, not {type(factor).__name__}"
            )
        scaled = _copy_term(self)
        for leaf in scaled.terms():
            leaf.weight *= float(factor)
        return scaled

    __rmul__ = __mul__

    def __add__(self, other: Term) -> TermSum:
        if not isinstance(other, Term):
            raise ParameterError(
                f"guidance '{self.name}' + {other!r}: terms add to terms, not {type(other).__name__} "
                "(scale a term by a number: 0.1 * Repeller())"
            )
        return TermSum([*self.terms(), *other.terms()])

    def __radd__(self, other: object) -> Term:
        """``0 + term`` (what ``sum(terms)`` starts with) is the term; any other left operand is an error."""
        if isinstance(other, int) and not isinstance(other, bool) and other == 0:
            return _copy_term(self)
        raise ParameterError(f"{other!r} + guidance '{self.name}': terms add to terms, not {type(other).__name__}")


def _is_real(value: object) -> bool:
    """A number ``float()`` takes as such (NumPy and torch scalars too), not a string."""
    import numbers

    if isinstance(value, numbers.Real):
        return True
    return hasattr(value, "__float__") and getattr(value, "ndim", 0) == 0 and not isinstance(value, (str, bytes))


def _copy_term(term: Term) -> Term:
    return copy.copy(term) if not isinstance(term, TermSum) else TermSum([copy.copy(t) for t in term.terms()])


class TermSum(Term):
    """A weighted sum of terms; the sampler traces each leaf separately."""

    name = "sum"

    def __init__(self, parts: list[Term]) -> None:
        super().__init__()
        self.parts = parts

    def terms(self) -> list[Term]:
        return list(self.parts)

    def loss(self, ctx: StepContext) -> Tensor:
        return sum(t.loss(ctx) for t in self.parts if t.active(ctx.progress))


class FunctionTerm(Term):
    """A plain callable ``fn(ctx) -> Tensor[B]`` used as a one-off guidance term."""

    def __init__(self, fn: Callable[[StepContext], Tensor], name: str | None = None, **kw: float) -> None:
        self.name = name or getattr(fn, "__name__", "function")
        super().__init__(**kw)
        self.fn = fn

    def raw_loss(self, ctx: StepContext) -> Tensor:
        return self.fn(ctx)


class ProtocolTerm(Term):
    """A :class:`GuidanceTerm` protocol object (``name``, ``loss``, ``active``) as a :class:`Term` of weight 1.

    The object's optional ``step_rule`` and ``likelihood`` are read once, here; its ``loss`` is the
    term's loss as it stands (any weight of its own included).
    """

    def __init__(self, wrapped: GuidanceTerm) -> None:
        super().__init__()
        self.wrapped = wrapped
        self.name = wrapped.name
        self.step_rule = getattr(wrapped, "step_rule", None)
        self.likelihood = bool(getattr(wrapped, "likelihood", False))

    def raw_loss(self, ctx: StepContext) -> Tensor:
        return self.wrapped.loss(ctx)

    def active(self, progress: float) -> bool:
        return bool(self.wrapped.active(progress))


def as_terms(guidance: Term | Callable[[StepContext], Tensor] | list | None) -> list[Term]:
    """Normalise terms, protocol objects, sums, callables or lists of them to a flat list of leaves."""
    if guidance is None:
        return []
    if isinstance(guidance, (list, tuple)):
        return [leaf for g in guidance for leaf in as_terms(g)]
    if isinstance(guidance, Term):
        return guidance.terms()
    if all(callable(getattr(guidance, attr, None)) for attr in ("loss", "active")) and hasattr(guidance, "name"):
        return [ProtocolTerm(guidance)]  # any object with name, loss and active
    if callable(guidance):
        return [FunctionTerm(guidance)]
    raise ParameterError(
        f"not a guidance term: {guidance!r} (expected a Term, an object with name, loss(ctx) and "
        "active(progress), or a callable ctx -> loss)"
    )
