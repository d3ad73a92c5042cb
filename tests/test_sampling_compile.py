"""Sampling through ``torch.compile`` (``Sampler(compile=True)``): the eager values, gradients and samples,
one graph per shape class with no break, parameters left as they were, and a fallback that warns once."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import torch
from torch._dynamo.utils import counters

from gftd_core.api import Sampler
from gftd_core.host import compiling
from gftd_core.host.compiling import CompiledDenoiser, frozen
from gftd_core.host.denoiser import SceneContext
from gftd_core.host.errors import ParameterError

pytestmark = pytest.mark.usefixtures("fresh_dynamo")

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))


def _inputs(denoiser, samples: int = 3) -> tuple[torch.Tensor, torch.Tensor, object]:
    """Two windows of 4 agents, the second with one padding agent; ``samples`` rows each, mixed timesteps."""
    gen = torch.Generator().manual_seed(0)
    mask = torch.tensor([[True, True, True, True], [True, True, True, False]])
    edges = torch.randn(2, 4, 4, 6, generator=gen)
    with torch.no_grad():
        cond = denoiser.prepare(SceneContext(edges, mask), samples)
    z = torch.randn(2 * samples, 4, denoiser.latent_dim, generator=gen)
    t = torch.randint(0, 10, (2 * samples,), generator=gen)
    return z, t, cond


@pytest.mark.parametrize("fast", [True, False], ids=["fast_jacobian", "exact_jacobian"])
def test_the_compiled_denoiser_gives_the_eager_values_and_gradient(tiny_checkpoint, monkeypatch, fast):
    """AOT autograd (dynamo's ``aot_eager`` backend: the traced forward and backward inductor compiles,
    without its C++ build) gives ε and ∇_{z_t} of a weighted sum of ε as the eager denoiser does."""
    monkeypatch.setattr(compiling, "BACKEND", "aot_eager")
    denoiser = Sampler(str(tiny_checkpoint)).model.denoiser
    compiled = CompiledDenoiser(denoiser)
    z, t, cond = _inputs(denoiser)
    weights = torch.randn(z.shape, generator=torch.Generator().manual_seed(1))
    results = []
    calls = (denoiser.forward_fast_jacobian, compiled.forward_fast_jacobian) if fast else (denoiser, compiled)
    for call in calls:
        leaf = z.clone().requires_grad_(True)
        eps = call(leaf, t, cond)
        (grad,) = torch.autograd.grad((eps * weights).sum(), leaf)
        results.append((eps.detach(), grad))
    assert not counters["graph_break"], dict(counters["graph_break"])
    assert counters["stats"]["unique_graphs"] >= 1 and compiled.failure is None
    (want_eps, want_grad), (eps, grad) = results
    torch.testing.assert_close(eps, want_eps, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad, want_grad, rtol=1e-4, atol=1e-5)
    assert all(p.requires_grad and p.grad is None for p in denoiser.parameters())


def test_frozen_restores_only_what_it_froze():
    live, fixed = torch.nn.Parameter(torch.ones(2)), torch.nn.Parameter(torch.ones(2), requires_grad=False)
    with frozen((live, fixed)):
        assert not live.requires_grad and not fixed.requires_grad
    assert live.requires_grad and not fixed.requires_grad
    with pytest.raises(RuntimeError), frozen((live,)):
        raise RuntimeError("inside")
    assert live.requires_grad


def test_a_compiled_sampler_draws_the_eager_samples_with_one_compiled_denoiser(tiny_checkpoint, monkeypatch):
    """Every step count of the policy samples through the same compiled denoiser, so graphs are traced once."""
    monkeypatch.setattr(compiling, "BACKEND", "eager")
    eager = Sampler.from_policy(str(tiny_checkpoint), "default")
    traced = Sampler.from_policy(str(tiny_checkpoint), "default", compile=True)
    want = eager.sample(DEMO, samples=4, seed=2).world
    got = traced.sample(DEMO, samples=4, seed=2).world
    assert not counters["graph_break"], dict(counters["graph_break"])
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
    assert np.abs(want[:, 1:] - want[:, :1]).max() > 0.1  # distinct samples, so the comparison is not of one value
    predictor = traced.predictor
    shared = {id(predictor.sampler_for(steps).denoiser) for steps in (10, 3)}
    assert len(shared) == 1 and isinstance(predictor.sampler.denoiser, CompiledDenoiser)


def test_a_failing_compiler_warns_once_and_sampling_continues_eager(tiny_checkpoint, monkeypatch):
    def broken(graph, example_inputs):
        raise RuntimeError("no C++ compiler here")

    monkeypatch.setattr(compiling, "BACKEND", broken)
    eager = Sampler(str(tiny_checkpoint), "rec")
    traced = Sampler(str(tiny_checkpoint), "rec", compile=True)
    with pytest.warns(RuntimeWarning, match="torch.compile of the denoiser failed") as caught:
        got = traced.sample(DEMO, samples=3, seed=1).world
    assert len([w for w in caught if "torch.compile" in str(w.message)]) == 1
    assert "no C++ compiler here" in traced.predictor.sampler.denoiser.failure
    np.testing.assert_array_equal(got, eager.sample(DEMO, samples=3, seed=1).world)


def test_compile_must_be_a_bool(tiny_checkpoint):
    with pytest.raises(ParameterError, match="compile must be True or False, got 'yes'"):
        Sampler(str(tiny_checkpoint), compile="yes")
