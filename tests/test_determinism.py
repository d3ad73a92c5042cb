"""Determinism on CPU: same seed and inputs give bit-identical samples and metrics; other seeds differ.

The guarantee (``docs/reliability.md``) holds for one machine, one torch build and one thread
count; these tests run with whatever ``OMP_NUM_THREADS`` pytest has, subprocesses with the same.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli

from gftd_core.api import Sampler
from gftd_core.data.scene import Scene
from gftd_core.host.sampler import SamplerOptions
from gftd_guidance.noise import GaussianLikelihood
from gftd_guidance.terms import Reconstruction, Repeller

GUIDANCE = "rec,rep:radius=0.4:weight=0.2"


def _sample_args(checkpoint: Path, out: Path, seed: int) -> list[str]:
    """``gftd sample`` of the bundled demo scene with three terms (``gauss`` via ``--noise-std``)."""
    args = ["sample", "--checkpoint", str(checkpoint), "--samples", "4", "--seed", str(seed), "--no-progress"]
    return [*args, "--guidance", GUIDANCE, "--noise-std", "0.1", "--out", str(out)]


def test_gftd_sample_json_is_bit_identical_for_one_seed(tiny_checkpoint, tmp_path, capsys):
    texts = {}
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        code, _, err = run_cli(_sample_args(tiny_checkpoint, tmp_path / f"{name}.json", seed), capsys)
        assert code == 0, err
        texts[name] = (tmp_path / f"{name}.json").read_text()
    assert texts["a"] == texts["b"]
    futures = {k: np.array([a["futures"] for a in json.loads(v)["agents"]]) for k, v in texts.items()}
    assert np.abs(futures["a"] - futures["c"]).min() > 0, "another seed gives other samples everywhere"


def test_a_fresh_process_gives_the_same_json(tiny_checkpoint, tmp_path, capsys):
    """No state of the test process (plugins loaded, RNG used, caches) leaks into the samples."""
    torch.manual_seed(1234)
    torch.rand(10)
    code, _, err = run_cli(_sample_args(tiny_checkpoint, tmp_path / "here.json", 3), capsys)
    assert code == 0, err
    cmd = [sys.executable, "-m", "gftd_core.cli.app", *_sample_args(tiny_checkpoint, tmp_path / "there.json", 3)]
    env = {**os.environ, "OMP_NUM_THREADS": str(torch.get_num_threads())}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "here.json").read_text() == (tmp_path / "there.json").read_text()


def _scene() -> Scene:
    rng = np.random.default_rng(5)
    start, velocity = rng.uniform(-3, 3, (5, 2)), rng.uniform(-1.3, 1.3, (5, 2))
    history = start[:, None] + velocity[:, None] * 0.4 * np.arange(8)[None, :, None]
    mask = np.ones((5, 8), bool)
    mask[2, :3] = False
    return Scene("five", 0, np.arange(1, 6), history, mask)


def test_sampler_sample_is_bit_identical_and_ignores_the_global_rng(tiny_checkpoint):
    """Two calls with one seed: the same worlds, losses and traces, whatever the global RNG state."""
    guidance = Reconstruction() + 0.2 * Repeller(radius=0.4) + GaussianLikelihood(noise_std=0.1)
    sampler = Sampler(tiny_checkpoint, guidance, options=SamplerOptions(record_traces=True))
    torch.manual_seed(0)
    first = sampler.sample(_scene(), samples=6, seed=11)
    torch.manual_seed(99)
    torch.randn(100)
    second = sampler.sample(_scene(), samples=6, seed=11)
    other = sampler.sample(_scene(), samples=6, seed=12)
    assert np.array_equal(first.world, second.world)
    assert first.losses == second.losses
    assert first.traces.keys() == second.traces.keys() and first.traces
    assert all(np.array_equal(first.traces[k], second.traces[k]) for k in first.traces)
    assert not np.isclose(first.futures, other.futures).any()
    again = Sampler(tiny_checkpoint, guidance, options=SamplerOptions(record_traces=True))
    assert np.array_equal(again.sample(_scene(), samples=6, seed=11).world, first.world), "a new Sampler too"


def _eval(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    code, out, err = run_cli(["eval", "--json", *args], capsys)
    assert code == 0, err
    return json.loads(out)


def test_evaluation_metrics_are_identical_across_runs(tiny_checkpoint, synthetic_root, capsys):
    """``gftd eval`` of the diffusion model, with sensor noise and missing frames: same seed, same numbers."""
    base = ["--method", "gftd", "--checkpoint", str(tiny_checkpoint), "--data-root", str(synthetic_root)]
    base += ["--samples", "3", "--corrupt", "noise:sigma=0.1", "--corrupt", "missing:ratio=0.25", "--limit", "8"]
    first, second = _eval(capsys, *base, "--seed", "4"), _eval(capsys, *base, "--seed", "4")
    other = _eval(capsys, *base, "--seed", "5")
    assert first == second
    assert first["min_jade"] != other["min_jade"] and first["min_ade"] != other["min_ade"]


def test_corrupted_evaluation_does_not_depend_on_the_batch_size(synthetic_root, capsys):
    """Each window's corruption has its own seed: constant velocity scores the same in batches of 1 or 64."""
    base = ["--method", "cv", "--data-root", str(synthetic_root), "--corrupt", "noise:sigma=0.2", "--seed", "2"]
    one, many = _eval(capsys, *base, "--batch-size", "1"), _eval(capsys, *base, "--batch-size", "64")
    clean = _eval(capsys, "--method", "cv", "--data-root", str(synthetic_root))
    assert one == many and one["min_ade"] != clean["min_ade"]
