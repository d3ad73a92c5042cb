"""Smoke test of ``examples/*.py``: each runs on the tiny checkpoint and writes its PNG.

Numbers printed by the examples are only meaningful with a bundled model;
here they run with 2 samples and 5 steps, as the user would type them.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(
    "script,expect",
    [
        ("goal_and_repeller.py", "rec + goal + rep: goal distance"),
        ("noisy_sensor_auto_sigma.py", "estimated"),
        ("missing_frames.py", "repaint: error on observed frames"),
        ("custom_term.py", "rec + corridor:"),
    ],
)
def test_example_runs_and_writes_a_png(tiny_checkpoint, tmp_path, script, expect):
    png = tmp_path / "out.png"
    cmd = [sys.executable, str(EXAMPLES / script), "--checkpoint", str(tiny_checkpoint)]
    cmd += ["--samples", "2", "--steps", "5", "--out", str(png)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert expect in proc.stdout and f"wrote {png}" in proc.stdout
    assert png.stat().st_size > 10_000


def test_the_local_plugin_example_loads_passes_the_contract_kit_and_samples(tiny_checkpoint, tmp_path, capsys):
    from conftest import run_cli

    from gftd_core.host.loading import load_registries
    from gftd_core.testing import check_guidance_term

    folder = EXAMPLES / "local_plugins"
    regs = load_registries(plugins_dirs=[folder])
    check_guidance_term(regs.guidance.get("endzone"), {"x_min": 0.0, "x_max": 4.0})
    args = ["--plugins-dir", str(folder), "sample", "--checkpoint", str(tiny_checkpoint), "--samples", "2"]
    args += ["--guidance", "rec,endzone:x_min=0:x_max=4", "--no-progress", "--out", str(tmp_path / "o.json")]
    code, out, err = run_cli(args, capsys)
    assert code == 0, err
    assert "endzone=" in out
