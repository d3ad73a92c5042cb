"""The GAT denoiser (paper §IV *Denoise Module*): contract, symmetries, padding, exactness of the folds."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from pydantic import ValidationError
from torch import Tensor

from gftd_core.data.edges import edge_features
from gftd_core.host.denoiser import SceneContext
from gftd_core.model import edge_kernels
from gftd_core.model.gat import GATDenoiser, GATParams, Mish
from gftd_core.testing.gat_reference import dense_batched, dense_reference

D, F_EDGE = 3, 6


def tiny(heads: int = 1, seed: int = 0, edge_hidden: int | None = None) -> GATDenoiser:
    torch.manual_seed(seed)
    model = GATDenoiser(
        latent_dim=D, hidden=16, layers=2, heads=heads, time_embed_dim=8, max_timesteps=50, edge_hidden=edge_hidden
    )
    return model.double()


def scene(windows: int, n: int, seed: int = 1) -> SceneContext:
    g = torch.Generator().manual_seed(seed)
    return SceneContext(
        torch.randn(windows, n, n, F_EDGE, generator=g, dtype=torch.float64),
        torch.ones(windows, n, dtype=torch.bool),
    )


def inputs(rows: int, n: int, seed: int = 2) -> tuple[Tensor, Tensor]:
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(rows, n, D, generator=g, dtype=torch.float64)
    return z, torch.randint(0, 50, (rows,), generator=g)


def test_default_config_builds_from_params_and_keeps_shape() -> None:
    model = GATDenoiser(**GATParams().model_dump())
    ctx = SceneContext(torch.randn(2, 4, 4, 6), torch.ones(2, 4, dtype=torch.bool))
    z = torch.randn(6, 4, 8)
    out = model(z, torch.randint(0, 1000, (6,)), model.prepare(ctx, samples=3))
    assert out.shape == z.shape and out.dtype == z.dtype and torch.isfinite(out).all()


BLOCKS = [
    (1, edge_kernels.EDGE_BLOCK, None),
    (2, edge_kernels.EDGE_BLOCK, None),
    (1, 1, None),
    (2, 800, None),
    (1, 2800, None),
    (1, edge_kernels.EDGE_BLOCK, 6),
    (2, 300, 6),
]


@pytest.mark.parametrize(("heads", "block", "edge_hidden"), BLOCKS)
def test_matches_dense_reference_values_and_gradients(
    heads: int, block: int, edge_hidden: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Folds and both backward graphs are exact: outputs, ∇z and every parameter gradient.

    A condition prepared with autograd on (training) differentiates φ by autograd; one prepared without
    (sampling) gives ∇z through the stored slope, which must equal the same reference. Blocks of the
    edge hidden layer (N·N·H = 400 elements a row here): 1 and 800 split the samples of a window (3),
    2800 takes two windows at a time. ``edge_hidden`` 6: a φ narrower than the nodes (150 elements a row;
    300 takes two samples at a time), with one head and with two.
    """
    monkeypatch.setattr(edge_kernels, "EDGE_BLOCK", block)
    model = tiny(heads, edge_hidden=edge_hidden)
    samples = 3
    ctx, (z, t) = scene(2, 5), inputs(2 * samples, 5)
    ctx.mask[0, [1, 3]] = False
    weight = torch.randn(2 * samples, 5, D, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    params = list(model.parameters())

    def reference(zg: Tensor, b: int) -> Tensor:
        keep = ctx.mask[b // samples]
        return dense_reference(model, zg[b, keep], t[b], ctx.edges[b // samples][keep][:, keep])

    def grads(loss: Tensor, zg: Tensor) -> tuple[Tensor, list[Tensor]]:
        g_z, *g_params = torch.autograd.grad(loss, [zg, *params])
        return g_z, g_params

    z_fast, z_ref = z.clone().requires_grad_(True), z.clone().requires_grad_(True)
    out = model(z_fast, t, model.prepare(ctx, samples))
    real = ctx.mask.repeat_interleave(samples, dim=0)
    refs = [reference(z_ref, b) for b in range(2 * samples)]
    for b, ref in enumerate(refs):
        torch.testing.assert_close(out[b, real[b]], ref, rtol=0, atol=1e-10)
    fast_z, fast_p = grads((out * weight)[real].sum(), z_fast)
    ref_z, ref_p = grads(sum((ref * weight[b, real[b]]).sum() for b, ref in enumerate(refs)), z_ref)
    torch.testing.assert_close(fast_z, ref_z, rtol=0, atol=1e-10)
    for fast_g, ref_g in zip(fast_p, ref_p, strict=True):
        torch.testing.assert_close(fast_g, ref_g, rtol=1e-8, atol=1e-10)
    with torch.no_grad():
        sampling = model.prepare(ctx, samples)
    z_guided = z.clone().requires_grad_(True)
    guided = model(z_guided, t, sampling)
    torch.testing.assert_close(guided, out, rtol=0, atol=1e-12)
    (guided_z,) = torch.autograd.grad((guided * weight)[real].sum(), z_guided)
    torch.testing.assert_close(guided_z, ref_z, rtol=0, atol=1e-10)


@pytest.mark.parametrize("heads", [1, 2])
def test_batched_dense_reference_matches_the_row_reference(heads: int) -> None:
    """The padded batch reference (train_speed's dense baseline) equals the per-row one on real agents."""
    model = tiny(heads)
    ctx, (z, t) = scene(3, 5), inputs(3, 5)
    ctx.mask[0, [1, 3]] = False
    ctx.mask[2, 4] = False
    out = dense_batched(model, z, t, ctx.edges, ctx.mask)
    for b in range(3):
        keep = ctx.mask[b]
        ref = dense_reference(model, z[b, keep], t[b], ctx.edges[b][keep][:, keep])
        torch.testing.assert_close(out[b, keep], ref, rtol=0, atol=1e-10)


def test_mish_matches_aten() -> None:
    x = torch.cat([30 * torch.randn(4000), torch.linspace(-100, 100, 2001)]).requires_grad_(True)
    ours, ref = Mish()(x), F.mish(x)
    torch.testing.assert_close(ours, ref, rtol=1e-6, atol=1e-6)
    weight = torch.randn_like(x)
    (g_ours,), (g_ref,) = torch.autograd.grad(ours, x, weight), torch.autograd.grad(ref, x, weight)
    torch.testing.assert_close(g_ours, g_ref, rtol=1e-5, atol=1e-5)
    assert torch.autograd.gradcheck(Mish(), (torch.randn(40, dtype=torch.float64, requires_grad=True),))


@pytest.mark.parametrize("heads", [1, 2])
def test_permuting_agents_permutes_outputs(heads: int) -> None:
    model = tiny(heads)
    ctx, (z, t) = scene(2, 6), inputs(6, 6)
    ctx.mask[1, 4] = False
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    permuted = SceneContext(ctx.edges[:, perm][:, :, perm], ctx.mask[:, perm])
    out = model(z, t, model.prepare(ctx, 3))
    out_p = model(z[:, perm], t, model.prepare(permuted, 3))
    torch.testing.assert_close(out_p, out[:, perm], rtol=0, atol=1e-5)


def test_padding_agents_never_reach_real_agents() -> None:
    model = tiny(heads=2)
    ctx, (z, t) = scene(1, 3), inputs(2, 3)
    real = torch.tensor([0, 2, 3])
    g = torch.Generator().manual_seed(7)
    edges = 1e6 * torch.randn(1, 5, 5, F_EDGE, generator=g, dtype=torch.float64)
    edges[0, 1, 0] = float("nan")
    edges[0, real[:, None], real] = ctx.edges[0]
    big_z = 1e6 * torch.randn(2, 5, D, generator=g, dtype=torch.float64)
    big_z[:, 4] = float("inf")
    big_z[:, real] = z
    mask = torch.zeros(1, 5, dtype=torch.bool)
    mask[0, real] = True
    out = model(z, t, model.prepare(ctx, 2))
    out_padded = model(big_z, t, model.prepare(SceneContext(edges, mask), 2))
    torch.testing.assert_close(out_padded[:, real], out, rtol=0, atol=1e-5)
    assert torch.isfinite(out_padded).all()


def test_fully_padded_window_gives_finite_output() -> None:
    model = tiny()
    ctx = scene(2, 4)
    ctx.mask[1] = False
    z, t = inputs(4, 4)
    assert torch.isfinite(model(z, t, model.prepare(ctx, 2))).all()


def test_rows_do_not_interact() -> None:
    model = tiny(heads=2)
    ctx, (z, t) = scene(2, 4), inputs(6, 4)
    cond = model.prepare(ctx, 3)
    out = model(z, t, cond)
    z2, t2 = z.clone(), t.clone()
    z2[4] += 10.0
    t2[4] = 49 - t2[4]
    out2 = model(z2, t2, cond)
    others = torch.arange(6) != 4
    torch.testing.assert_close(out2[others], out[others], rtol=0, atol=1e-12)
    assert not torch.allclose(out2[4], out[4])


def test_prepared_condition_is_reusable_across_steps() -> None:
    """Sampler pattern: one prepare (grad enabled), then a fresh autograd.grad per step."""
    model = tiny()
    ctx, (z, _) = scene(1, 4), inputs(3, 4)
    cond = model.prepare(ctx, 3)
    for step in (49, 20, 0):
        t = torch.full((3,), step)
        zg = z.clone().requires_grad_(True)
        out = model(zg, t, cond)
        (grad,) = torch.autograd.grad(out.square().sum(), zg)
        zf = z.clone().requires_grad_(True)
        fresh = model(zf, t, model.prepare(ctx, 3))
        (grad_fresh,) = torch.autograd.grad(fresh.square().sum(), zf)
        assert torch.equal(out, fresh) and torch.equal(grad, grad_fresh)


def test_gradient_reaches_z_t_across_agents_but_not_padding() -> None:
    model = tiny()
    ctx = scene(1, 4)
    ctx.mask[0, 3] = False
    z, t = inputs(2, 4)
    z.requires_grad_(True)
    out = model(z, t, model.prepare(ctx, 2))
    (grad,) = torch.autograd.grad(out[0, 0].sum(), z)
    assert torch.isfinite(grad).all()
    assert grad[0, 1].abs().sum() > 0 and grad[0, 2].abs().sum() > 0
    assert grad[0, 3].abs().sum() == 0 and grad[1].abs().sum() == 0


def test_params_reject_unknown_fields_and_bad_sizes() -> None:
    with pytest.raises(ValidationError):
        GATParams(hiddne=64)
    with pytest.raises(ValidationError):
        GATParams(hidden=10, heads=3)
    with pytest.raises(ValidationError):
        GATParams(time_embed_dim=7)
    with pytest.raises(ValidationError):
        GATParams(latent_dim=0)
    with pytest.raises(ValidationError):
        GATParams(edge_hidden=0)


def test_inputs_are_checked() -> None:
    model = tiny()
    ctx, (z, t) = scene(1, 4), inputs(2, 4)
    cond = model.prepare(ctx, 2)
    with pytest.raises(ValueError, match="z_t"):
        model(z[:1], t[:1], cond)
    with pytest.raises(ValueError, match="timesteps"):
        model(z, torch.tensor([0, 50]), cond)
    with pytest.raises(ValueError, match="edges"):
        model.prepare(SceneContext(ctx.edges[..., :4], ctx.mask), 2)


def test_overfits_two_fixed_samples() -> None:
    model = tiny().float()
    ctx = SceneContext(scene(1, 3).edges.float(), torch.ones(1, 3, dtype=torch.bool))
    g = torch.Generator().manual_seed(3)
    z, eps = torch.randn(2, 3, D, generator=g), torch.randn(2, 3, D, generator=g)
    t = torch.tensor([5, 40])
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def loss() -> Tensor:
        return (model(z, t, model.prepare(ctx, 2)) - eps).square().mean()

    start = loss().item()
    for _ in range(200):
        opt.zero_grad()
        value = loss()
        value.backward()
        opt.step()
    assert loss().item() < start / 10


def test_fast_jacobian_gives_the_same_values_and_drops_only_the_edge_path() -> None:
    """``forward_fast_jacobian``: equal ε; its gradient is exact once the edge path carries no z_t."""
    model, ctx = tiny(), scene(2, 4)
    z, t = inputs(6, 4)
    cond = model.prepare(ctx, 3)

    def grad(forward) -> tuple[Tensor, Tensor]:
        zz = z.clone().requires_grad_(True)
        out = forward(zz, t, cond)
        return out, torch.autograd.grad(out.square().sum(), zz)[0]

    (exact_out, exact), (fast_out, fast) = grad(model), grad(model.forward_fast_jacobian)
    assert torch.equal(exact_out, fast_out)
    assert not torch.allclose(exact, fast, atol=1e-6) and fast[:, 1:].abs().sum() > 0  # agents still coupled
    with torch.no_grad():  # edges no longer reach the nodes: both Jacobians are the node path's
        for layer in model.layers:
            layer.att_edge.zero_()
            layer.edge_msg.weight.zero_()
    cond = model.prepare(ctx, 3)
    assert torch.allclose(grad(model)[1], grad(model.forward_fast_jacobian)[1], atol=1e-12)


def test_agents_beyond_the_radius_change_nothing_and_those_within_do() -> None:
    torch.manual_seed(0)
    model = GATDenoiser(latent_dim=4, hidden=16, layers=2, time_embed_dim=8, radius=5.0).eval()
    origin = torch.tensor([[[0.0, 0.0], [1.0, 0.5], [2.0, -1.0]]])
    angle = torch.tensor([[0.3, -0.2, 1.0]])
    z, t = torch.randn(2, 3, 4), torch.tensor([10, 400])
    alone = model(
        z, t, model.prepare(SceneContext(edge_features(origin, angle), torch.ones(1, 3, dtype=torch.bool)), 2)
    )
    for far, changes in ((40.0, False), (3.0, True)):
        more = torch.cat([origin, torch.tensor([[[far, 0.0]]])], dim=1)
        ctx = SceneContext(
            edge_features(more, torch.cat([angle, torch.zeros(1, 1)], 1)), torch.ones(1, 4, dtype=torch.bool)
        )
        out = model(torch.cat([z, torch.randn(2, 1, 4)], 1), t, model.prepare(ctx, 2))[:, :3]
        assert (not torch.equal(out, alone)) == changes
