"""Built-in guidance terms (paper §IV "Guided Generation"): rec, goal, rep, gauss and its auto-σ.

Sampling tests use an exact Gaussian prior (:class:`GaussianDenoiser`, N(0, I)
in the standardised PCA latent) over a PCA fitted to synthetic curved walks,
so they test the terms and the decoder to metres, not a training run. Every
number asserted below was measured with these seeds and given a margin of
about 1.5x or more; see each test for the measured value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gftd_core.api import Sampler, SampleResult
from gftd_core.data.pca import TrajectoryPCA, local_trajectories
from gftd_core.data.scene import Scene
from gftd_core.data.windows import Window
from gftd_core.eval.metrics import collision_rates
from gftd_core.host.errors import ParameterError
from gftd_core.host.guidance import Problem, StepContext
from gftd_core.host.sampler import SamplerOptions
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.testing.analytic import GaussianDenoiser
from gftd_guidance.noise import GaussianLikelihood, estimate_noise_std
from gftd_guidance.terms import Goal, Reconstruction, Repeller

DT = 0.4
K_PCA = 6


def curved_walks(rng: np.random.Generator, n: int, frames: int = 20) -> np.ndarray:
    """``(n, frames, 2)`` walkers with random speed, heading, turn rate and acceleration (metres)."""
    speed, turn = rng.uniform(0.6, 1.6, n), rng.uniform(-0.25, 0.25, n)
    acc, head0 = rng.uniform(-0.1, 0.1, n), rng.uniform(-math.pi, math.pi, n)
    t = np.arange(frames) * DT
    head = head0[:, None] + turn[:, None] * t
    step = np.stack([np.cos(head), np.sin(head)], -1) * (speed[:, None] + acc[:, None] * t)[..., None] * DT
    return rng.uniform(-5, 5, (n, 1, 2)) + np.cumsum(step, 1) - step[:, :1]


@pytest.fixture(scope="module")
def gaussian_model() -> TrajectoryModel:
    """A PCA (k=6) of 400 curved walks with the exact N(0, I) latent prior, 50 cosine steps."""
    walks = curved_walks(np.random.default_rng(0), 400)
    windows = [Window("walks", 0, np.arange(4), walks[i : i + 4], np.arange(20)) for i in range(0, 400, 4)]
    pca = TrajectoryPCA.fit(local_trajectories(windows), K_PCA)
    schedule = NoiseSchedule.named("cosine", 50)
    return TrajectoryModel(GaussianDenoiser(torch.zeros(K_PCA), torch.eye(K_PCA), schedule), pca, schedule)


def _sample(model: TrajectoryModel, scene: Scene, guidance, samples: int = 16, **options) -> SampleResult:
    return Sampler(model, guidance, options=SamplerOptions(**options)).sample(scene, samples=samples, seed=0)


# -- goal ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gaussian_model_100(gaussian_model: TrajectoryModel) -> TrajectoryModel:
    """The same PCA and exact prior over 100 cosine steps (for sampling at 25, 50 and 100)."""
    schedule = NoiseSchedule.named("cosine", 100)
    return TrajectoryModel(
        GaussianDenoiser(torch.zeros(K_PCA), torch.eye(K_PCA), schedule), gaussian_model.pca, schedule
    )


def _goal_scene() -> tuple[Scene, np.ndarray]:
    """Three unseen curved walks with their true endpoints as goals (paper Table II)."""
    walks = curved_walks(np.random.default_rng(1), 3)
    goals = {i + 1: (float(w[-1, 0]), float(w[-1, 1])) for i, w in enumerate(walks)}
    return Scene("goal", 0, np.arange(1, 4), walks[:, :8], np.ones((3, 8), bool), goals=goals), walks


def _final_distance(result: SampleResult, walks: np.ndarray) -> float:
    return float(np.linalg.norm(result.futures[:, :, -1] - walks[None, :, -1], axis=-1).mean())


@pytest.mark.parametrize("steps", [25, 50, 100])
def test_goal_at_its_defaults_reaches_the_goals_at_any_step_count(gaussian_model_100, steps):
    """rec + goal at the defaults ends within the goal's 0.1 m tolerance at 25, 50 and 100 steps.

    Measured (50 steps): 0.87 m with rec alone, 0.04 m with the goal; the history error stays at
    0.05-0.06 m. Before the energy semantics (an unsquared norm stepped by a constant) the goal moved
    the endpoints 2.8x closer at a tuned weight, and not at all at the default one.
    """
    scene, walks = _goal_scene()
    rec_only = Sampler(gaussian_model_100, Reconstruction(), steps=steps).sample(scene, 16, seed=0)
    guided = Sampler(gaussian_model_100, Reconstruction() + Goal(), steps=steps).sample(scene, 16, seed=0)
    assert _final_distance(rec_only, walks) > 0.5
    assert _final_distance(guided, walks) < 0.1
    assert guided.history_error < 1.5 * rec_only.history_error + 0.02
    distance = np.linalg.norm(guided.futures[:, :, -1] - walks[None, :, -1], axis=-1)
    energy = (distance**2 / (2 * 0.1**2)).sum(-1)  # on the clean sample: ΠGDM's spread term is 0
    assert guided.losses["goal"] == pytest.approx(energy, rel=1e-4, abs=1e-5)


def test_the_goal_result_does_not_depend_on_the_step_count(gaussian_model_100):
    """The same weights at 50 and 100 steps end as close to the goals, to within 3 cm (measured 0.4 cm)."""
    scene, walks = _goal_scene()
    finals = [
        _final_distance(
            Sampler(gaussian_model_100, Reconstruction() + Goal(), steps=s).sample(scene, 16, seed=0), walks
        )
        for s in (50, 100)
    ]
    assert abs(finals[0] - finals[1]) < 0.03


@pytest.mark.parametrize("extra", [Repeller(), "speed"], ids=["rep", "speed"])
def test_adding_a_term_keeps_the_goal_reached(gaussian_model, extra):
    """rec + goal + rep (or + speed) at the defaults still ends within the goal's tolerance."""
    from gftd_core.host.loading import load_registries

    term = load_registries().guidance.create(extra) if isinstance(extra, str) else extra
    if isinstance(extra, str):
        pytest.importorskip("gftd_speedlimit")
    scene, walks = _goal_scene()
    guided = Sampler(gaussian_model, Reconstruction() + Goal() + term).sample(scene, 16, seed=0)
    assert _final_distance(guided, walks) < 0.1


def test_a_weak_goal_still_helps_and_never_breaks_the_history(gaussian_model):
    """goal:weight=0.1 (a tempered energy) moves the endpoints closer without disturbing the history.

    Measured at the default policy (20 steps for this clean scene): 1.08 m -> 0.06 m, history error
    0.17 m under rec alone and 0.11 m with the goal (without the line search's grid, its parabola
    extrapolated rec's V-shaped norm and broke the history: 1.75 m, 0.47 m).
    """
    scene, walks = _goal_scene()
    rec_only = _sample(gaussian_model, scene, Reconstruction(weight=0.3))
    guided = _sample(gaussian_model, scene, Reconstruction(weight=0.3) + Goal(weight=0.1))
    assert _final_distance(guided, walks) < 0.7 * _final_distance(rec_only, walks)
    assert guided.history_error < 1.2 * rec_only.history_error + 0.02


def test_goal_needs_goals_and_ignores_agents_without_one():
    """No goals is a one-line ParameterError; without a clearance, agents without a goal get exactly zero gradient."""
    world = torch.zeros(1, 2, 20, 2, requires_grad=True)
    problem = Problem(agent_mask=torch.ones(1, 2, dtype=torch.bool), decoder=lambda z, p: z)
    with pytest.raises(ParameterError, match="needs goals"):
        Goal().loss(_context(world, problem))
    problem.goals = torch.tensor([[[3.0, 4.0], [9.0, 9.0]]])
    problem.goal_mask = torch.tensor([[True, False]])
    loss = Goal(weight=2.0, clearance=0).loss(_context(world, problem))
    (grad,) = torch.autograd.grad(loss.sum(), world)
    assert loss.item() == pytest.approx(2 * 5.0**2 / (2 * 0.1**2))  # no frame covariance: plain Gaussian
    assert torch.count_nonzero(grad[0, 1]) == 0 and torch.count_nonzero(grad[0, 0, :-1]) == 0


# -- repeller --------------------------------------------------------------------------------------


def _line(current: tuple[float, float], velocity: tuple[float, float]) -> np.ndarray:
    """8 observed frames of constant-velocity walking ending at ``current``."""
    t = np.arange(-7, 1)[:, None] * DT
    return np.asarray(current, float)[None] + np.asarray(velocity, float)[None] * t


def test_repeller_lowers_the_collision_rate_in_a_crowd(gaussian_model):
    """Two pairs walking head-on 0.15 m apart plus two crossers: rep cuts collisions by more than 1.5x.

    Collisions as in :func:`gftd_core.eval.metrics.collision_rates` (radius 0.1 m,
    i.e. closer than 0.2 m). Measured: 0.87 without the repeller, 0.38 with
    ``rep:radius=0.5:weight=0.3``; the closest approach grows from 0.08 to 0.25 m.
    """
    history = np.stack(
        [
            _line((-1.6, 0.0), (1.0, 0.0)),
            _line((1.6, 0.15), (-1.0, 0.0)),
            _line((-1.6, 0.8), (1.0, 0.0)),
            _line((1.6, 0.95), (-1.0, 0.0)),
            _line((0.0, -1.8), (0.0, 1.0)),
            _line((-1.0, -1.0), (0.7, 0.7)),
        ]
    )
    scene = Scene("crowd", 0, np.arange(1, 7), history, np.ones((6, 8), bool))
    agents = torch.ones(1, 6, dtype=torch.bool)

    def rate_and_closest(result: SampleResult) -> tuple[float, float]:
        fut = result.futures
        rate = float(collision_rates(torch.from_numpy(fut)[None], agents).mean())
        dist = np.linalg.norm(fut[:, :, None] - fut[:, None], axis=-1) + 99 * np.eye(6)[None, :, :, None]
        return rate, float(dist.min((1, 2, 3)).mean())

    free_rate, free_closest = rate_and_closest(_sample(gaussian_model, scene, Reconstruction(weight=0.3), 32))
    guided = _sample(gaussian_model, scene, Reconstruction(weight=0.3) + Repeller(), 32)
    rate, closest = rate_and_closest(guided)
    assert free_rate > 0.5, "the scene must be crowded without the repeller"
    assert rate * 1.5 < free_rate
    assert closest > free_closest + 0.08


def test_repeller_value_radius_and_padding():
    """Two agents 0.25 m apart with r = 0.5 m: the pair adds (r - d)²/(2s²) at each of the 12 future frames.

    The observed history is not repelled; a padding agent on top of them and pairs beyond r add nothing.
    """
    world = torch.zeros(1, 3, 20, 2)
    world[0, 1, :, 0] = 0.25
    mask = torch.tensor([[True, True, False]])
    problem = Problem(agent_mask=mask, decoder=lambda z, p: z)
    assert Repeller(radius=0.5).loss(_context(world, problem)).item() == pytest.approx(12 * 0.25**2 / (2 * 0.1**2))
    assert Repeller(radius=0.2).loss(_context(world, problem)).item() == 0.0


def test_goal_clearance_repels_the_goal_agents_pairs_only():
    """A goal agent standing on its goal with a neighbour 0.25 m away and clearance 0.4 m pays the repeller's
    (c - d)²/(2s²) at each of the 12 future frames; two agents without goals 0.1 m apart pay nothing."""
    world = torch.zeros(1, 4, 20, 2)
    world[0, 1, :, 0] = 0.25
    world[0, 2:, :, 1] = 5.0
    world[0, 3, :, 0] = 0.1
    mask = torch.ones(1, 4, dtype=torch.bool)
    goals, goal_mask = torch.zeros(1, 4, 2), torch.tensor([[True, False, False, False]])
    problem = Problem(
        agent_mask=mask, decoder=lambda z, p: z, history=world[:, :, :8], goals=goals, goal_mask=goal_mask
    )
    assert Goal(clearance=0).loss(_context(world, problem)).item() == 0.0  # off: the goal alone
    loss = Goal().loss(_context(world, problem)).item()  # 0.4 m by default
    assert loss == pytest.approx(12 * 0.15**2 / (2 * 0.1**2))


def test_gaussian_energy_of_masked_entries_matches_the_full_system():
    """Solving only the entries with a counted residual gives the full masked system's energies and gradients."""
    from gftd_core.host.guidance import gaussian_energy

    gen = torch.Generator().manual_seed(0)
    frames = 20
    basis = torch.randn(frames, frames, generator=gen, dtype=torch.float64)
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool), frame_cov=basis @ basis.T / frames)
    ctx = _context(torch.zeros(1, 1, frames, 2, dtype=torch.float64), problem)
    rows = torch.eye(frames, dtype=torch.float64)[8:]
    residual = torch.randn(3, 4, 12, 1, generator=gen, dtype=torch.float64, requires_grad=True)
    mask = torch.rand(3, 4, 12, generator=gen) > 0.6
    mask[0] = False  # entries with nothing counted
    energy = gaussian_energy(residual, 0.1, ctx, rows, mask)
    system = 0.01 * torch.eye(12, dtype=torch.float64) + ctx.uncertainty * ctx.covariance(rows)
    expected = torch.zeros(3, 4, dtype=torch.float64)
    for b in range(3):
        for n in range(4):
            keep = mask[b, n]
            r = residual[b, n, keep]
            expected[b, n] = 0.5 * (r * torch.linalg.solve(system[keep][:, keep], r)).sum()
    torch.testing.assert_close(energy, expected)
    (grad,) = torch.autograd.grad(energy.sum(), residual)
    (want,) = torch.autograd.grad(expected.sum(), residual)
    torch.testing.assert_close(grad, want)
    assert bool((energy[0] == 0).all()) and bool((grad[0] == 0).all())


# -- rec and gauss: masks --------------------------------------------------------------------------


def _context(world: torch.Tensor, problem: Problem, i: int = 5) -> StepContext:
    """A step context whose x̂0 *is* the world trajectory (identity decoder)."""
    schedule = NoiseSchedule.named("cosine", 10)
    return StepContext(i, i, i / 9, schedule, world, torch.zeros_like(world), world, problem, 1, 1)


def _masked_problem(history: torch.Tensor, observed: torch.Tensor) -> Problem:
    return Problem(
        agent_mask=torch.tensor([[True, True]]),
        decoder=lambda z, p: z,
        history=history,
        history_mask=observed,
        extras={"history_var": torch.full((1, 2, 8), 0.5)},
    )


@pytest.mark.parametrize(
    "term",
    [Reconstruction(), GaussianLikelihood(noise_std=0.1), GaussianLikelihood()],
    ids=["rec", "gauss", "auto"],
)
def test_masked_frames_have_no_influence(term):
    """Gradient exactly zero at missing frames (and the future); their stored values are never read.

    Replacing the values at missing frames by 1e6 or NaN leaves loss and
    gradient bit-identical (Problem: "any value where missing").
    """
    gen = torch.Generator().manual_seed(0)
    truth = torch.randn(1, 2, 20, 2, generator=gen, dtype=torch.float64)
    observed = torch.ones(1, 2, 8, dtype=torch.bool)
    observed[0, 0, [1, 4]] = False
    observed[0, 1, [0, 2, 3]] = False
    results = []
    for filler in (0.0, 1e6, math.nan):
        history = torch.where(observed.unsqueeze(-1), truth[:, :, :8] + 0.05, torch.tensor(filler))
        world = (truth + 0.1 * torch.randn(truth.shape, generator=torch.Generator().manual_seed(1))).requires_grad_()
        loss = term.loss(_context(world, _masked_problem(history, observed)))
        (grad,) = torch.autograd.grad(loss.sum(), world)
        results.append((loss.detach(), grad))
    loss, grad = results[0]
    assert torch.isfinite(loss).all() and loss.item() > 0
    missing = ~observed[0]
    assert torch.count_nonzero(grad[0, :, :8][missing]) == 0
    assert torch.count_nonzero(grad[0, :, 8:]) == 0
    assert torch.count_nonzero(grad[0, :, :8][observed[0]]) > 0
    for other_loss, other_grad in results[1:]:
        assert torch.equal(other_loss, loss) and torch.equal(other_grad, grad)


def test_rec_is_the_euclidean_norm_of_the_observed_residual():
    """L_rec = ‖c - φ_his(X̂0)‖₂ over every observed coordinate of the row (paper Eq. L_rec)."""
    world = torch.zeros(1, 2, 20, 2)
    history = torch.zeros(1, 2, 8, 2)
    history[0, 0, 7] = torch.tensor([3.0, 0.0])
    history[0, 1, 6] = torch.tensor([0.0, 4.0])
    history[0, 1, 0] = torch.tensor([100.0, 0.0])  # missing: ignored
    observed = torch.ones(1, 2, 8, dtype=torch.bool)
    observed[0, 1, 0] = False
    loss = Reconstruction(weight=3.0).loss(_context(world, _masked_problem(history, observed)))
    assert loss.item() == pytest.approx(3.0 * 5.0)


# -- gauss: auto-σ ---------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.05, 0.15])
def test_estimate_noise_std_tracks_the_true_sigma(sigma):
    """On 20 windows x 4 curved walks with N(0, σ²) noise, the median window estimate is within 30 %.

    Curved walks are nearly quadratic over 8 frames; the estimator removes
    0.02 m of natural motion in quadrature, so it reads slightly low here
    (measured 0.044 for 0.05 and 0.144 for 0.15; noise-free: the 0.01 floor).
    """
    walks = curved_walks(np.random.default_rng(2), 80, frames=8).reshape(20, 4, 8, 2)
    clean = torch.from_numpy(walks)
    noisy = clean + sigma * torch.randn(clean.shape, generator=torch.Generator().manual_seed(3), dtype=clean.dtype)
    estimate = estimate_noise_std(noisy, torch.ones(20, 4, 8, dtype=torch.bool))
    assert estimate.shape == (20,)
    assert float(estimate.median()) == pytest.approx(sigma, rel=0.3)
    clean_estimate = estimate_noise_std(clean, torch.ones(20, 4, 8, dtype=torch.bool))
    assert float(clean_estimate.max()) < 0.5 * 0.05


def test_estimate_noise_std_honours_the_mask_and_the_floor():
    """Missing frames (any value) change nothing; windows without an agent of 4+ frames get the floor."""
    walks = torch.from_numpy(curved_walks(np.random.default_rng(4), 4, frames=8)).reshape(1, 4, 8, 2)
    noisy = walks + 0.1 * torch.randn(walks.shape, generator=torch.Generator().manual_seed(5), dtype=walks.dtype)
    mask = torch.ones(1, 4, 8, dtype=torch.bool)
    mask[0, :, [0, 3]] = False
    garbage = torch.where(mask.unsqueeze(-1), noisy, torch.tensor(math.nan, dtype=noisy.dtype))
    assert torch.equal(estimate_noise_std(noisy, mask), estimate_noise_std(garbage, mask))
    sparse = torch.zeros(1, 4, 8, dtype=torch.bool)
    sparse[0, :, 5:] = True  # 3 frames each: no degrees of freedom left
    assert estimate_noise_std(noisy, sparse, floor=0.03).item() == pytest.approx(0.03)


def test_gauss_uses_the_given_sigma_or_the_estimate():
    """``noise_std`` wins (never below ``floor``); unset, σ is the per-window estimate."""
    history = torch.from_numpy(curved_walks(np.random.default_rng(6), 2, frames=8))[None].float()
    history = history + 0.1 * torch.randn(history.shape, generator=torch.Generator().manual_seed(7))
    problem = _masked_problem(history, torch.ones(1, 2, 8, dtype=torch.bool))
    ctx = _context(torch.zeros(1, 2, 20, 2), problem)
    assert GaussianLikelihood(noise_std=0.3).sigma(ctx).tolist() == pytest.approx([0.3])
    assert GaussianLikelihood(noise_std=0.001, floor=0.02).sigma(ctx).tolist() == pytest.approx([0.02])
    estimated = GaussianLikelihood().sigma(ctx)
    assert torch.equal(estimated, estimate_noise_std(history, problem.history_mask, 0.02))
    assert 0.05 < estimated.item() < 0.15
