"""Evaluating a trained model: the gftd predictor, sharding identical to one process."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_cli
from torch._dynamo.utils import counters

from gftd_core.cli.eval import make_predictor
from gftd_core.eval.evaluation import evaluate
from gftd_core.host import compiling
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import load_model


@pytest.fixture(scope="module")
def setup(tiny_checkpoint):
    regs = load_registries()
    root = tiny_checkpoint.parents[1] / "eth_ucy"
    windows = regs.dataset.create("eth_ucy", root=str(root), split="eth").windows("test")
    return regs, root, windows


def test_gftd_predictor_is_finite_and_deterministic(tiny_checkpoint, setup):
    regs, _, windows = setup
    predictor = make_predictor("gftd", str(tiny_checkpoint), "rec", 5, regs)
    a = evaluate(predictor, windows, samples=3, seed=1, batch_size=2)
    b = evaluate(predictor, windows, samples=3, seed=1, batch_size=2)
    assert a.metrics == b.metrics and np.isfinite(a.metrics["min_jade"])


def test_shards_add_up_to_the_single_process_result(tiny_checkpoint, setup):
    regs, _, windows = setup
    model, _ = load_model(tiny_checkpoint, regs)
    predictor = make_predictor("gftd", str(tiny_checkpoint), "rec", 5, regs)
    whole = evaluate(predictor, windows, samples=3, seed=2, batch_size=2)
    parts = [evaluate(predictor, windows, samples=3, seed=2, batch_size=2, shard=(r, 2)) for r in (0, 1)]
    for key, value in whole.per_window.items():
        assert np.array_equal(value, parts[0].per_window[key] + parts[1].per_window[key]), key


def test_torchrun_evaluation_prints_the_single_process_metrics(tiny_checkpoint, setup):
    torchrun = shutil.which("torchrun")
    if torchrun is None:
        pytest.skip("torchrun is not on PATH")
    _, root, _ = setup
    args = [
        "-m",
        "gftd_core.cli.app",
        "eval",
        "--method",
        "gftd",
        "--checkpoint",
        str(tiny_checkpoint),
        "--steps",
        "5",
        "--samples",
        "3",
        "--batch-size",
        "2",
        "--data-root",
        str(root),
        "--json",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    single = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, timeout=120)
    assert single.returncode == 0, single.stderr[-1500:]
    multi = subprocess.run(
        [torchrun, "--nproc-per-node", "2", "--master-port", "29523", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert multi.returncode == 0, multi.stderr[-1500:]
    one, two = json.loads(single.stdout.strip().splitlines()[-1]), json.loads(multi.stdout.strip().splitlines()[-1])
    assert one == two


@pytest.mark.usefixtures("fresh_dynamo")
def test_gftd_eval_compile_prints_the_eager_metrics_to_rounding(tiny_checkpoint, monkeypatch, capsys):
    """``gftd eval --compile`` samples through the compiled denoiser (dynamo's ``eager`` backend here) and
    says so in the JSON; the metrics are the eager run's to float rounding."""
    monkeypatch.setattr(compiling, "BACKEND", "eager")
    root = tiny_checkpoint.parents[1] / "eth_ucy"
    args = ["eval", "--method", "gftd", "--checkpoint", str(tiny_checkpoint), "--data-root", str(root)]
    args += ["--split", "eth", "--samples", "3", "--steps", "4", "--json"]
    results = []
    for extra in ([], ["--compile"]):
        code, out, err = run_cli([*args, *extra], capsys)
        assert code == 0, err
        results.append(json.loads(out))
    eager, traced = results
    assert (eager["compile"], traced["compile"]) == (False, True)
    assert counters["stats"]["unique_graphs"] >= 1
    for key in ("min_jade", "min_jfde", "col_mean"):
        assert traced[key] == pytest.approx(eager[key], rel=1e-4, abs=1e-5)
