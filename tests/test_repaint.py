"""``repaint``: hard conditioning of the observed history by projection (paper Alg. 1 lines 8–12).

A noiseless history that lies in the PCA subspace (made by decoding a latent
through the per-agent rotation and translation) must be reproduced to
1e-4 m after the last step, where ᾱ = 1 and the projection is exact. Missing
frames impose nothing: their stored values are never read and, when the
observed rows leave the latent underdetermined, they vary between samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gftd_core.data.batching import Batch
from gftd_core.data.pca import TrajectoryPCA
from gftd_core.data.windows import Window
from gftd_core.host.errors import ParameterError
from gftd_core.host.guidance import Problem
from gftd_core.host.loading import load_registries
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.predict.predictor import DiffusionPredictor
from gftd_core.testing.analytic import GaussianDenoiser
from gftd_guidance.repaint import Repaint

K, N, SAMPLES = 6, 3, 4


@pytest.fixture(scope="module")
def model() -> TrajectoryModel:
    """A random orthonormal PCA basis (k=6 of 40) with metre-scale stds and the exact N(0, I) prior."""
    gen = torch.Generator().manual_seed(0)
    basis, _ = torch.linalg.qr(torch.randn(40, K, generator=gen, dtype=torch.float64))
    pca = TrajectoryPCA(torch.zeros(40), basis.T, torch.tensor([3.0, 2.0, 1.0, 0.5, 0.3, 0.2]))
    schedule = NoiseSchedule.named("cosine", 20)
    return TrajectoryModel(GaussianDenoiser(torch.zeros(K), torch.eye(K), schedule), pca, schedule)


def _truth(model: TrajectoryModel) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """World trajectories ``(1, N, 20, 2)`` decoded from a latent, with their origin and angle."""
    gen = torch.Generator().manual_seed(1)
    origin = 4 * torch.randn(1, N, 2, generator=gen)
    angle = math.pi * (2 * torch.rand(1, N, generator=gen) - 1)
    latent = torch.randn(1, N, K, generator=gen)
    problem = Problem(agent_mask=torch.ones(1, N, dtype=torch.bool), extras={"origin": origin, "angle": angle})
    return model.decode(latent, problem).float(), origin, angle


def _batch(world: torch.Tensor, history: torch.Tensor, observed: torch.Tensor, origin, angle) -> Batch:
    agents = torch.ones(1, N, dtype=torch.bool)
    window = Window("decoded", 0, np.arange(N), world[0].numpy(), np.arange(20))
    return Batch(world, history, observed, agents, origin, angle, [window])


def _sample(model: TrajectoryModel, batch: Batch, conditioners, seed: int = 0) -> torch.Tensor:
    # the observed frame: the decoded random latents are wiggly enough for "auto" to fit a line
    predictor = DiffusionPredictor(model, conditioners=conditioners, agent_frame="observed")
    world, _ = predictor.sample(batch, SAMPLES, torch.Generator().manual_seed(seed))
    return world[0]  # (K, N, 20, 2)


def test_repaint_reproduces_a_noiseless_history_exactly(model):
    """All 8 frames observed: history error < 1e-4 m; with 16 rows ≥ k the whole trajectory is pinned."""
    world, origin, angle = _truth(model)
    history = world[:, :, :8]
    batch = _batch(world, history, torch.ones(1, N, 8, dtype=torch.bool), origin, angle)
    free = _sample(model, batch, [])
    painted = _sample(model, batch, [Repaint(ridge=0)])
    assert (free[:, :, :8] - history).norm(dim=-1).mean() > 0.5, "unconditioned samples must not fit"
    assert (painted[:, :, :8] - history).norm(dim=-1).max() < 1e-4
    assert (painted[:, :, 8:] - world[:, :, 8:]).norm(dim=-1).max() < 1e-3


def test_repaint_leaves_missing_frames_unconstrained(model):
    """Frames 4 and 7 observed (4 rows < k): those are exact, the missing ones are free.

    Missing frames are filled with +5 m offsets or NaN: the samples are
    bit-identical either way, are not pulled to the filler, and spread across
    samples (the observed rows leave 2 latent directions open).
    """
    world, origin, angle = _truth(model)
    observed = torch.zeros(1, N, 8, dtype=torch.bool)
    observed[:, :, [4, 7]] = True
    runs = []
    for filler in (5.0, math.nan):
        history = torch.where(observed.unsqueeze(-1), world[:, :, :8], world[:, :, :8] + filler)
        runs.append(_sample(model, _batch(world, history, observed, origin, angle), [Repaint(ridge=0)]))
    assert torch.equal(runs[0], runs[1])
    sample = runs[0][:, :, :8]
    keep = observed[0]
    assert (sample[:, keep] - world[:, :, :8][:, keep]).norm(dim=-1).max() < 1e-4
    missing = sample[:, ~keep]
    assert (missing - (world[:, :, :8][:, ~keep] + 5.0)).norm(dim=-1).min() > 1.0
    assert missing.std(dim=0).mean() > 0.05


def test_one_repaint_serves_many_scenes(model):
    """A conditioner reused by one sampler for different scenes projects onto each scene's own history."""
    world, origin, angle = _truth(model)
    op = Repaint(ridge=0)
    for shift in (0.0, 3.0, 0.0):
        moved = world + shift
        batch = _batch(moved, moved[:, :, :8], torch.ones(1, N, 8, dtype=torch.bool), origin + shift, angle)
        assert (_sample(model, batch, [op])[:, :, :8] - moved[:, :, :8]).norm(dim=-1).max() < 1e-4


def test_repaint_window_and_partial_mix(model):
    """Stopping halfway, or ``mix`` < 1, leaves a residual: the exactness comes from the final projection."""
    world, origin, angle = _truth(model)
    batch = _batch(world, world[:, :, :8], torch.ones(1, N, 8, dtype=torch.bool), origin, angle)
    for op in (Repaint(ridge=0, stop=0.5), Repaint(ridge=0, mix=0.5)):
        error = (_sample(model, batch, [op])[:, :, :8] - world[:, :, :8]).norm(dim=-1).max()
        assert error > 1e-3, f"mix={op.mix} stop={op.stop}"


def test_repaint_needs_a_history_operator_and_validates_parameters():
    """Without the PCA history operator repaint refuses in one line; bad ``mix`` is a ParameterError."""
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool))
    with pytest.raises(ParameterError, match="history operator"):
        Repaint()._setup(problem)
    conditioners = load_registries().conditioner
    assert isinstance(conditioners.create("repaint", mix=0.5), Repaint)
    with pytest.raises(ParameterError, match="mix"):
        conditioners.create("repaint", mix=1.5)


def test_ridge_trades_exactness_for_conditioning():
    """ridge δ > 0 damps ill-conditioned latent directions: the history is still fitted, to within δ."""
    rng = torch.Generator().manual_seed(0)
    op = torch.randn(16, 10, generator=rng) * torch.logspace(0, -4, 10)  # badly conditioned columns
    exact, ridged = Repaint(ridge=0)._inverse(op), Repaint(ridge=0.05)._inverse(op)
    assert torch.linalg.matrix_norm(ridged, 2) < 1 / 0.05 < torch.linalg.matrix_norm(exact, 2)
    target = op @ torch.randn(10, generator=rng)
    assert (op @ (ridged @ target) - target).norm() < 0.05 * 4


def test_goalpin_puts_each_goal_agent_on_its_goal_and_leaves_the_others_free(model):
    """``goalpin`` with δ = 0: the final position equals the goal (1e-4 m) for agents with one."""
    from gftd_guidance.goalpin import GoalPin

    world, origin, angle = _truth(model)
    batch = _batch(world, world[:, :, :8], torch.ones(1, N, 8, dtype=torch.bool), origin, angle)
    goals = torch.tensor([[[3.0, -2.0], [0.0, 0.0], [-5.0, 4.0]]])
    goal_mask = torch.tensor([[True, False, True]])
    predictor = DiffusionPredictor(model, conditioners=[GoalPin(ridge=0)], agent_frame="observed")
    pinned, _ = predictor.sample(batch, SAMPLES, torch.Generator().manual_seed(0), goals, goal_mask)
    end = pinned[0, :, :, -1]  # (K, N, 2)
    assert (end[:, goal_mask[0]] - goals[0, goal_mask[0]]).norm(dim=-1).max() < 1e-4
    assert (end[:, 1] - goals[0, 1]).norm(dim=-1).min() > 0.1, "an agent without a goal must stay free"


def test_goalpin_without_goals_is_a_one_line_error(model):
    from gftd_guidance.goalpin import GoalPin

    world, origin, angle = _truth(model)
    batch = _batch(world, world[:, :, :8], torch.ones(1, N, 8, dtype=torch.bool), origin, angle)
    with pytest.raises(ParameterError, match="goalpin needs goals"):
        DiffusionPredictor(model, conditioners=[GoalPin()], agent_frame="observed").sample(batch, SAMPLES)
