"""Property tests (hypothesis): transforms invert, metrics ignore rigid motions, the GAT is
permutation-equivariant, and reconstruction-type guidance never reads a masked frame."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gftd_core.data.edges import edge_features
from gftd_core.data.transforms import rotate, to_local, to_world
from gftd_core.eval.metrics import joint_errors, marginal_errors
from gftd_core.host.denoiser import SceneContext
from gftd_core.model.gat import GATDenoiser
from gftd_core.testing.synthetic import HISTORY_STEPS, context_at, make_step_context
from gftd_guidance.noise import GaussianLikelihood
from gftd_guidance.terms import Reconstruction

SETTINGS = settings(max_examples=25, deadline=None)
COORD = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
ANGLE = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False, allow_infinity=False)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x))


# -- world <-> agent frame ------------------------------------------------------------------------


@SETTINGS
@given(
    world=arrays(np.float64, (3, 20, 2), elements=COORD),
    origin=arrays(np.float64, (3, 2), elements=COORD),
    angle=arrays(np.float64, (3,), elements=ANGLE),
)
def test_to_world_and_to_local_invert_each_other(world, origin, angle):
    w, o, a = _t(world), _t(origin), _t(angle)
    assert torch.allclose(to_world(to_local(w, o, a), o, a), w, rtol=0, atol=1e-9)
    assert torch.allclose(to_local(to_world(w, o, a), o, a), w, rtol=0, atol=1e-9)


@SETTINGS
@given(
    world=arrays(np.float64, (2, 20, 2), elements=COORD),
    origin=arrays(np.float64, (2, 2), elements=COORD),
    angle=arrays(np.float64, (2,), elements=ANGLE),
    phi=ANGLE,
    shift=arrays(np.float64, (2,), elements=COORD),
)
def test_the_agent_frame_ignores_a_rigid_motion_of_the_world(world, origin, angle, phi, shift):
    """Moving the scene and turning every heading with it leaves every agent-frame trajectory as it was."""
    w, o, a, c = _t(world), _t(origin), _t(angle), _t(shift)
    turn = torch.tensor(phi, dtype=torch.float64)
    moved = to_local(rotate(w, turn) + c, rotate(o, turn) + c, a + turn)
    assert torch.allclose(moved, to_local(w, o, a), rtol=0, atol=1e-8)


# -- metrics -----------------------------------------------------------------------------------------


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    shape=st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 5)),
    phi=ANGLE,
    shift=arrays(np.float64, (2,), elements=COORD),
    order=st.randoms(use_true_random=False),
)
def test_metrics_ignore_a_rigid_motion_of_the_scene_and_the_sample_order(seed, shape, phi, shift, order):
    w, k, n = shape
    gen = torch.Generator().manual_seed(seed)
    gt = torch.randn(w, n, 12, 2, generator=gen, dtype=torch.float64) * 5
    pred = gt.unsqueeze(1) + torch.randn(w, k, n, 12, 2, generator=gen, dtype=torch.float64)
    mask = torch.rand(w, n, generator=gen) < 0.7
    mask[:, 0] = True
    turn, c = torch.tensor(phi, dtype=torch.float64), _t(shift)
    perm = list(range(k))
    order.shuffle(perm)
    for metric in (joint_errors, marginal_errors):
        base = metric(pred, gt, mask)
        moved = metric(rotate(pred, turn) + c, rotate(gt, turn) + c, mask)
        shuffled = metric(pred[:, perm], gt, mask)
        for b, m, s in zip(base, moved, shuffled, strict=True):
            assert torch.allclose(b, m, rtol=1e-9, atol=1e-9)
            assert torch.equal(b, s)


# -- the denoiser ------------------------------------------------------------------------------------


def _gat_inputs(n: int, pad: int, seed: int, samples: int = 2):
    gen = torch.Generator().manual_seed(seed)
    windows = 2
    origin = torch.randn(windows, n, 2, generator=gen, dtype=torch.float64) * 3
    angle = torch.rand(windows, n, generator=gen, dtype=torch.float64) * 2 * math.pi
    mask = torch.ones(windows, n, dtype=torch.bool)
    if pad:
        mask[0, -pad:] = False
    z = torch.randn(windows * samples, n, 3, generator=gen, dtype=torch.float64)
    t = torch.randint(0, 10, (windows * samples,), generator=gen)
    return origin, angle, mask, z, t


def _denoise(model: GATDenoiser, origin, angle, mask, z, t, samples: int = 2) -> torch.Tensor:
    cond = model.prepare(SceneContext(edge_features(origin, angle, mask), mask), samples)
    return model(z, t, cond)


@SETTINGS
@given(n=st.integers(2, 6), data=st.data(), seed=st.integers(0, 2**31 - 1))
def test_the_gat_denoiser_is_permutation_equivariant(n, data, seed):
    """Relabelling the agents relabels the predicted noise; padding agents never reach real ones."""
    perm = data.draw(st.permutations(range(n)))
    pad = data.draw(st.integers(0, n - 1))
    torch.manual_seed(seed)
    model = GATDenoiser(latent_dim=3, hidden=8, layers=2, heads=2, time_embed_dim=4, max_timesteps=10)
    model = model.double().eval()
    origin, angle, mask, z, t = _gat_inputs(n, pad, seed)
    with torch.no_grad():
        out = _denoise(model, origin, angle, mask, z, t)
        permuted = _denoise(model, origin[:, perm], angle[:, perm], mask[:, perm], z[:, perm], t)
        garbage = z.clone()
        garbage[:2, ~mask[0]] = 1e6  # window 0's padding agents, both samples
        padded = _denoise(model, origin, angle, mask, garbage, t)
    real = mask.repeat_interleave(2, dim=0)
    assert torch.allclose(permuted[real[:, perm]], out[:, perm][real[:, perm]], rtol=0, atol=1e-10)
    assert torch.equal(padded[real], out[real])


# -- guidance on masked frames --------------------------------------------------------------------

TERMS = {
    "rec": Reconstruction(weight=1.0),
    "rec_per_agent": Reconstruction(per_agent=True),
    "gauss": GaussianLikelihood(noise_std=0.1),
    "gauss_estimated": GaussianLikelihood(),
}


def _with_history(ctx, history: torch.Tensor, mask: torch.Tensor):
    """A fresh step context (x̂0 recomputed from ``z_t``, no cached world) with this history and mask."""
    problem = replace(ctx.problem, history=history, history_mask=mask)
    return context_at(problem, ctx.z_t, ctx.i, ctx.windows, ctx.samples)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), drop=st.floats(0.1, 0.9), term=st.sampled_from(sorted(TERMS)))
def test_guidance_gradient_is_exactly_zero_on_masked_frames(seed, drop, term):
    """∂L/∂x̂0 is 0.0 at every masked history frame, padding agent and future frame, and what a
    masked frame holds (here NaN, or 1e6 for the σ estimate) changes neither the loss nor ∇_{z_t}L."""
    ctx = make_step_context(seed=seed % 1000)
    gen = torch.Generator().manual_seed(seed)
    hist_mask = ctx.problem.history_mask & (torch.rand(ctx.problem.history_mask.shape, generator=gen) > drop)
    hist_mask[..., -1] = True
    observed = hist_mask & ctx.problem.agent_mask.unsqueeze(-1)
    fill = 1e6 if term == "gauss_estimated" else math.nan
    garbage = torch.where(observed.unsqueeze(-1), ctx.problem.history, torch.full_like(ctx.problem.history, fill))
    loss_fn = TERMS[term].loss

    clean = _with_history(ctx, ctx.problem.history, hist_mask)
    world = clean.world.detach().requires_grad_(True)
    clean.__dict__["world"] = world  # differentiate with respect to the decoded x̂0 itself
    (g_world,) = torch.autograd.grad(loss_fn(clean).sum(), world)
    assert (g_world[:, :, :HISTORY_STEPS][~observed] == 0).all()
    assert (g_world[:, :, HISTORY_STEPS:] == 0).all()
    assert g_world[:, :, :HISTORY_STEPS][observed].abs().sum() > 0, "the check must see real gradients"

    losses, grads = [], []
    for history in (ctx.problem.history, garbage):
        probe = _with_history(ctx, history, hist_mask)
        loss = loss_fn(probe)
        (g,) = torch.autograd.grad(loss.sum(), probe.z_t)
        losses.append(loss.detach())
        grads.append(g)
    assert torch.isfinite(grads[1]).all()
    assert torch.equal(losses[0], losses[1]) and torch.equal(grads[0], grads[1])
