"""A synthetic :class:`~gftd_core.host.guidance.StepContext` that needs no trained model.

The scene mirrors what :class:`~gftd_core.model.trajectory.TrajectoryModel` hands the
sampler: a linear "PCA" decoder from a ``D``-dimensional latent to each
agent's own frame, then that agent's rotation and translation to world metres,

    X = R(θ) (μ + x̂0 B) + o

with ``μ`` a straight walk at 1.3 m/s along the local x axis, ``B`` a random
``(D, 2T)`` basis of 0.4 m per latent unit, and ``o``, ``θ`` each agent's
current position and heading (``problem.extras["origin"]`` and ``["angle"]``).
The denoiser is the exact one of a standard-normal latent,
ε̂ = √(1-ᾱ_t) z_t, so x̂0 = √ᾱ_t z_t stays a differentiable function of the
noisy latent ``z_t`` and gradients through ``ctx.world`` reach ``ctx.z_t``.

Agents start within 2.5 m of the world origin and walk towards it, agents 0
and 1 side by side 0.4 m apart, so crowd, speed and obstacle terms near
``(0, 0)`` are active. Every even window pads its last agent; agent 1 misses
its first three history frames; odd agents have no goal. Masked entries hold
zeros, as in a real :class:`~gftd_core.data.batching.Batch`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import torch
from torch import Tensor

from gftd_core.data.transforms import to_world
from gftd_core.host.guidance import AffineMap, Problem, StepContext
from gftd_core.host.schedule import NoiseSchedule

HISTORY_STEPS = 8
FRAMES = 20
DT = 0.4
WALK_SPEED = 1.3
BASIS_SCALE = 0.4
TRAINED_STEPS = 1000
SAMPLING_STEPS = 10
DEFAULT_STEP = 2
"""Late in sampling (ᾱ ≈ 0.6), where x̂0 is already sharp and guidance matters most."""


@functools.cache
def synthetic_schedule() -> NoiseSchedule:
    """The linear DDPM schedule of 1000 trained steps respaced to 10 sampling steps."""
    return NoiseSchedule.named("linear", TRAINED_STEPS).respaced(SAMPLING_STEPS)


def toy_denoise(z_t: Tensor, schedule: NoiseSchedule, i: int) -> tuple[Tensor, Tensor]:
    """(ε̂, x̂0) of the exact denoiser of a standard-normal latent: ε̂ = √(1-ᾱ_t) z_t."""
    eps = schedule.sqrt_one_minus_alpha_bars[i] * z_t
    return eps, schedule.predict_x0(z_t, i, eps)


class LinearDecoder:
    """Latent ``(B, N, D)`` -> world ``(B, N, T, 2)``: X = R(θ) (μ + x̂0 B) + o (see module doc)."""

    def __init__(self, basis: Tensor) -> None:
        self.basis = basis
        steps = torch.arange(FRAMES, dtype=basis.dtype) - (HISTORY_STEPS - 1)
        self.mean = torch.stack([steps * WALK_SPEED * DT, torch.zeros_like(steps)], -1)

    def __call__(self, latent: Tensor, problem: Problem) -> Tensor:
        local = self.mean + (latent @ self.basis).unflatten(-1, (FRAMES, 2))
        return to_world(local, problem.extras["origin"], problem.extras["angle"])

    def frame_covariance(self) -> Tensor:
        """``(T, T)`` metres² one unit of every latent coordinate puts on and between frames."""
        per_axis = self.basis.view(-1, FRAMES, 2)
        return torch.einsum("kfc,kgc->fg", per_axis, per_axis) / 2

    def affine(self, frames: range | list[int]) -> AffineMap:
        """The linear map from one agent's latent to its local metres at ``frames`` (x = A z + b)."""
        cols = torch.tensor([2 * f + c for f in frames for c in (0, 1)])
        return AffineMap(self.basis[:, cols].T, self.mean[list(frames)].flatten())

    def history_variance(self) -> Tensor:
        """Metres² one unit of every latent coordinate puts on each history frame ``(H,)``."""
        return self.frame_covariance().diagonal()[:HISTORY_STEPS]


def _placement(windows: int, agents: int, gen: torch.Generator) -> tuple[Tensor, Tensor]:
    """Origins within 2.5 m of (0, 0) and headings towards it; agent 1 walks beside agent 0."""
    origin = (torch.rand(windows, agents, 2, generator=gen) * 2 - 1) * 2.5
    origin[:, 1] = origin[:, 0] + 0.4 / math.sqrt(2)
    angle = torch.atan2(-origin[..., 1], -origin[..., 0]) + 0.3 * torch.randn(windows, agents, generator=gen)
    angle[:, 1] = angle[:, 0]
    return origin, angle


def _masks(windows: int, agents: int) -> tuple[Tensor, Tensor, Tensor]:
    """agent_mask (last agent of even windows padded), history_mask, goal_mask."""
    agent_mask = torch.ones(windows, agents, dtype=torch.bool)
    agent_mask[::2, -1] = False
    history_mask = agent_mask.unsqueeze(-1).repeat(1, 1, HISTORY_STEPS)
    history_mask[:, 1, :3] = False
    goal_mask = agent_mask & (torch.arange(agents) % 2 == 0)
    return agent_mask, history_mask, goal_mask


def synthetic_problem(windows: int, agents: int, latent_dim: int, gen: torch.Generator) -> Problem:
    """One window-level :class:`Problem` whose history and goals come from a clean latent."""
    agent_mask, history_mask, goal_mask = _masks(windows, agents)
    origin, angle = _placement(windows, agents, gen)
    decoder = LinearDecoder(torch.randn(latent_dim, 2 * FRAMES, generator=gen) * BASIS_SCALE)
    extras = {
        "origin": origin * agent_mask.unsqueeze(-1),
        "angle": angle * agent_mask,
        "history_var": decoder.history_variance().expand(windows, agents, -1).clone(),
    }
    problem = Problem(
        agent_mask,
        decoder,
        HISTORY_STEPS,
        DT,
        extras=extras,
        frame_cov=decoder.frame_covariance(),
        history_operator=decoder.affine(range(HISTORY_STEPS)),
        goal_operator=decoder.affine([FRAMES - 1]),
    )
    truth = decoder(torch.randn(windows, agents, latent_dim, generator=gen), problem)
    noise = 0.02 * torch.randn(windows, agents, HISTORY_STEPS, 2, generator=gen)
    observed = truth[:, :, :HISTORY_STEPS] + noise
    goals = truth[:, :, -1] + 0.3 * torch.randn(windows, agents, 2, generator=gen)
    return replace(
        problem,
        history=observed * history_mask.unsqueeze(-1),
        history_mask=history_mask,
        goals=goals * goal_mask.unsqueeze(-1),
        goal_mask=goal_mask,
    )


def context_at(problem: Problem, z_t: Tensor, step: int, windows: int, samples: int) -> StepContext:
    """The step context of latent ``z_t`` at schedule index ``step`` (x̂0 from :func:`toy_denoise`)."""
    schedule = synthetic_schedule()
    eps, x0 = toy_denoise(z_t, schedule, step)
    t = int(schedule.timesteps[step])
    progress = t / (TRAINED_STEPS - 1)
    return StepContext(step, t, progress, schedule, z_t, eps, x0, problem, windows, samples)


def make_step_context(
    windows: int = 2,
    samples: int = 3,
    agents: int = 4,
    latent_dim: int = 6,
    step: int = DEFAULT_STEP,
    seed: int = 0,
) -> StepContext:
    """A random reverse-step context over ``windows × samples`` rows (see module doc).

    ``step`` indexes the 10-step schedule (0 = the last reverse step, 9 = pure
    noise). ``ctx.z_t`` requires grad, so ``torch.autograd.grad(loss.sum(),
    ctx.z_t)`` is the guidance gradient the sampler would take.
    """
    if agents < 2:
        raise ValueError("make_step_context needs at least 2 agents (one is padding in even windows)")
    gen = torch.Generator().manual_seed(seed)
    problem = synthetic_problem(windows, agents, latent_dim, gen).expand(samples)
    z_t = torch.randn(windows * samples, agents, latent_dim, generator=gen).requires_grad_(True)
    return context_at(problem, z_t, step, windows, samples)
