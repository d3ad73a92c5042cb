"""The Python API: compose terms in code, sample a scene, read futures, losses and traces."""

from __future__ import annotations

import dataclasses
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import torch

from gftd_core.api import Sampler, SampleResult
from gftd_core.data.scene import load_scene
from gftd_core.host.guidance import StepContext, Term, TermSum, as_terms
from gftd_core.host.sampler import MIN_SNR, SamplerOptions
from gftd_core.predict.policy import SamplingPolicy
from gftd_guidance.terms import Goal, Reconstruction, Repeller

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))
SAMPLES = 4


def test_weighted_sums_compose_into_leaves():
    """``Reconstruction() + 0.1 * Repeller(radius=0.5) + Goal(weight=2)``: three leaves, weights 0.1, 0.1, 2."""
    repeller = Repeller(radius=0.5)
    total = Reconstruction() + 0.1 * repeller + Goal(weight=2)
    leaves = as_terms(total)
    assert isinstance(total, TermSum)
    assert [t.name for t in leaves] == ["rec", "rep", "goal"]
    assert [t.weight for t in leaves] == pytest.approx([0.1, 0.1, 2.0])  # rec default weight 0.1
    assert repeller.weight == 1.0, "scaling copies the term"
    assert leaves[1].radius == 0.5
    halved = as_terms(0.5 * (Reconstruction() + Goal(weight=2)))
    assert [t.weight for t in halved] == pytest.approx([0.05, 1.0])


def _sample(checkpoint: Path, guidance, seed: int = 0, **options) -> SampleResult:
    sampler = Sampler(str(checkpoint), guidance, options=SamplerOptions(**options))
    return sampler.sample(DEMO, samples=SAMPLES, seed=seed)


def test_sample_result_futures_losses_traces_json_and_plot(tiny_checkpoint, tmp_path):
    """``Sampler(path).sample(scene)`` returns metres, per-term final losses, per-step traces, JSON, PNG."""
    guidance = Reconstruction() + Repeller() + Goal(clearance=0)  # the goal energy alone, to be checked below
    result = _sample(tiny_checkpoint, guidance, record_traces=True)
    scene = result.scene
    assert result.futures.shape == (SAMPLES, 4, 12, 2) and result.world.shape == (SAMPLES, 4, 20, 2)
    assert sorted(result.losses) == ["goal", "rec", "rep"]
    assert all(len(v) == SAMPLES for v in result.losses.values())
    goal_distance = np.linalg.norm(result.futures[:, 0, -1] - np.array(scene.goals[1]), axis=-1)
    energy = goal_distance**2 / (2 * 0.1**2)  # the goal energy at its default tolerance, on the clean sample
    assert result.losses["goal"] == pytest.approx(energy.tolist(), rel=1e-4), "unweighted final loss"
    snr = Sampler(str(tiny_checkpoint), guidance).predictor.sampler.schedule.snr[1:]
    guided = int((snr >= SamplingPolicy.preset("default").min_snr).sum())  # steps 1..T-1 above the guidance floor
    assert 0 < guided < len(snr) + 1
    # energies (rep, goal) also guide the last step, which lands the sample (docs/guidance.md)
    expected = {"rec": (guided, SAMPLES), "rep": (guided + 1, SAMPLES), "goal": (guided + 1, SAMPLES)}
    assert {k: v.shape for k, v in result.traces.items()} == expected
    doc = json.loads(json.dumps(result.to_json()))
    assert doc["samples"] == SAMPLES and [a["id"] for a in doc["agents"]] == [1, 2, 3, 4]
    assert np.allclose(doc["agents"][2]["futures"], result.futures[:, 2], atol=1e-4)
    png = result.plot(tmp_path / "scene.png", title="api")
    assert png.stat().st_size > 10_000


def test_history_error_is_the_mean_distance_to_the_observed_frames_only(tiny_checkpoint):
    result = _sample(tiny_checkpoint, Reconstruction())
    scene = result.scene
    manual = np.linalg.norm(result.world[:, :, :8] - scene.history, axis=-1).mean()  # the demo: every frame seen
    assert result.history_error == pytest.approx(float(manual))
    world = result.world.copy()
    world[:, :, :8] = scene.history + np.array([0.3, 0.4])  # 0.5 m off at every frame
    world[:, 0, :3] = 1e3  # far off where agent 1 was not seen
    mask = scene.mask.copy()
    mask[0, :3] = False
    unseen = dataclasses.replace(result, world=world, scene=dataclasses.replace(scene, mask=mask))
    assert unseen.history_error == pytest.approx(0.5)


def test_traces_are_off_by_default(tiny_checkpoint):
    assert _sample(tiny_checkpoint, Reconstruction()).traces == {}


def test_a_plain_callable_is_a_term(tiny_checkpoint):
    """A function ``ctx -> (B,)`` loss is called at every guided step and reported under its name.

    ``stand_still`` pulls future positions to the current one: the mean final
    displacement drops from 5.2 m to 3.0 m on the tiny model (measured);
    asserted: by more than 1.3x.
    """
    calls: list[tuple[int, ...]] = []

    def stand_still(ctx: StepContext) -> torch.Tensor:
        calls.append(tuple(ctx.world.shape))
        return 0.1 * (ctx.world[:, :, 8:] - ctx.world[:, :, 7:8]).norm(dim=-1).sum((1, 2))

    def final_displacement(result: SampleResult) -> float:
        return float(np.linalg.norm(result.futures[:, :, -1] - result.world[:, :, 7], axis=-1).mean())

    free = _sample(tiny_checkpoint, Reconstruction(), min_snr=MIN_SNR)
    held = _sample(tiny_checkpoint, [Reconstruction(), stand_still], min_snr=MIN_SNR)
    assert calls == [(SAMPLES, 4, 20, 2)] * 10, "9 guided steps (the sampler's own floor), then the final loss"
    assert list(held.losses) == ["rec", "stand_still"]
    assert final_displacement(held) * 1.3 < final_displacement(free)


def test_a_term_subclass_with_a_window(tiny_checkpoint):
    """A :class:`Term` active only in the first half of the schedule is traced only there."""

    class Still(Term):
        name = "still"

        def raw_loss(self, ctx: StepContext) -> torch.Tensor:
            return ctx.world[:, :, 8:].diff(dim=2).norm(dim=-1).sum((1, 2))

    guidance = Reconstruction() + Still(weight=0.1, stop=0.5)
    result = _sample(tiny_checkpoint, guidance, record_traces=True, min_snr=MIN_SNR)
    assert result.traces["rec"].shape[0] == 9 and result.traces["still"].shape[0] == 5


def test_same_seed_same_futures(tiny_checkpoint):
    a, b, c = (_sample(tiny_checkpoint, Reconstruction(), seed=s) for s in (1, 1, 2))
    assert np.array_equal(a.futures, b.futures) and not np.array_equal(a.futures, c.futures)


def test_goals_argument_and_model_object(tiny_checkpoint):
    """``goals=`` adds goals by agent id; a loaded :class:`TrajectoryModel` can be passed directly."""
    model = Sampler(str(tiny_checkpoint)).model
    result = Sampler(model, Reconstruction() + Goal(weight=0.2)).sample(
        load_scene(DEMO), samples=2, goals={3: (0.0, 3.0)}
    )
    assert result.scene.goals[3] == (0.0, 3.0) and len(result.losses["goal"]) == 2
    assert result.to_json()["agents"][2]["goal"] == [0.0, 3.0]
