"""Real ETH/UCY statistics: test windows and agents per window of the paper (see gftd_core/data/windows.py).

Uses ``GFTD_DATA_ROOT`` or ``<repo>/../shared/data/eth_ucy``; skipped only if neither exists.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gftd_core.data.fetch import verify
from gftd_core.data.windows import load_part
from gftd_core.eval.evaluation import evaluate
from gftd_core.predict.baselines import ConstantVelocity


def data_root() -> Path:
    candidates = [
        os.environ.get("GFTD_DATA_ROOT"),
        Path(__file__).resolve().parents[2] / "shared/data/eth_ucy",
    ]
    for candidate in candidates:
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    pytest.skip("no ETH/UCY data: set GFTD_DATA_ROOT or place it at <repo>/../shared/data/eth_ucy")


EXPECTED = {
    "eth": (253, 1.44),
    "hotel": (445, 2.69),
    "univ": (947, 25.70),
    "zara1": (705, 3.34),
    "zara2": (998, 5.92),
}


@pytest.mark.parametrize("split", sorted(EXPECTED))
def test_test_part_counts_and_mean_agents(split: str) -> None:
    windows = load_part(data_root(), split, "test")
    count, mean = EXPECTED[split]
    assert len(windows) == count
    assert round(float(np.mean([w.n_agents for w in windows])), 2) == mean
    assert all(np.all(np.diff(w.frames) == 10) for w in windows)


def test_univ_test_files_split_as_in_the_harness() -> None:
    windows = load_part(data_root(), "univ", "test")
    per_file = {name: sum(w.scene == name for w in windows) for name in ("students001.txt", "students003.txt")}
    assert per_file == {"students001.txt": 425, "students003.txt": 522}


def test_checksums_match() -> None:
    root = data_root()
    if not (root / "SHA256SUMS").is_file():
        pytest.skip(f"{root} has no SHA256SUMS")
    assert verify(root).ok


def test_cv_baseline_on_eth() -> None:
    result = evaluate(ConstantVelocity(), load_part(data_root(), "eth", "test"), samples=2)
    assert result.metrics["min_jade"] == pytest.approx(1.1157, abs=1e-3)
    assert result.metrics["min_jfde"] == pytest.approx(2.3034, abs=1e-3)
