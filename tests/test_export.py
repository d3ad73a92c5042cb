"""Exports of sampled futures: CSV rows, Social-GAN folders that read back as scenes, the spread summary."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from gftd_core.data.scene import load_scene
from gftd_core.host.errors import DataError
from gftd_core.predict.export import atomic_write, spread_summary, spread_text, to_csv, to_sgan

K, N, F, H = 4, 3, 12, 8
IDS = [3, 5, 11]
FRAME = 700


def _futures(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 3, (K, N, F, 2))


def _history() -> tuple[np.ndarray, np.ndarray]:
    history = np.stack([np.column_stack([np.linspace(-3, 0, H), np.full(H, float(i))]) for i in range(N)])
    mask = np.ones((N, H), bool)
    mask[2, :4] = False
    return history, mask


def test_csv_has_one_row_per_sample_agent_and_frame(tmp_path):
    futures = _futures()
    path = to_csv(tmp_path / "samples.csv", futures, IDS, FRAME)
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == K * N * F and list(rows[0]) == ["sample", "agent", "frame", "x", "y"]
    last = rows[-1]
    assert (int(last["sample"]), int(last["agent"]), int(last["frame"])) == (K - 1, IDS[-1], FRAME + 10 * F)
    back = np.array([[float(r["x"]), float(r["y"])] for r in rows]).reshape(K, N, F, 2)
    assert np.allclose(back, futures, atol=1e-4)


def test_sgan_writes_one_scene_per_sample_that_reads_back(tmp_path):
    futures, (history, mask) = _futures(), _history()
    paths = to_sgan(tmp_path / "out", futures, IDS, FRAME, history=history, mask=mask)
    assert [p.name for p in paths] == [f"sample_{k:03d}.txt" for k in range(K)]
    scene = load_scene(paths[2], FRAME)
    assert scene.agent_ids.tolist() == IDS and np.array_equal(scene.mask, mask)
    assert np.allclose(scene.history[mask], history[mask], atol=1e-4)
    assert np.allclose(scene.future, futures[2], atol=1e-4), "sample k is the file's ground truth"
    assert paths[0].read_text().splitlines()[0].split("\t") == [f"{FRAME - 70:.1f}", "3.0", "-3.0000", "0.0000"]


def test_sgan_futures_alone_and_a_rerun_with_fewer_samples(tmp_path):
    folder = tmp_path / "out"
    to_sgan(folder, _futures(), IDS, FRAME)
    (folder / "notes.txt").write_text("mine")
    paths = to_sgan(folder, _futures(1)[:2], IDS, FRAME)
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt", "sample_000.txt", "sample_001.txt"]
    lines = paths[0].read_text().splitlines()
    assert len(lines) == N * F and lines[0].startswith(f"{FRAME + 10:.1f}\t3.0\t")


def test_spread_is_the_distance_between_the_two_farthest_endpoints():
    futures = np.zeros((3, 2, F, 2))
    futures[:, 0, -1] = [[0, 0], [3, 4], [1, 1]]
    futures[:, 1, -1] = [[2, 2], [2, 2], [2, 2]]
    spread = spread_summary(futures, [1, 2])
    assert spread == {1: pytest.approx(5.0), 2: 0.0}
    assert spread_text(spread) == "endpoint spread 1: 5.00 m, 2: 0.00 m"
    assert spread_summary(futures[:1], [1, 2]) == {1: 0.0, 2: 0.0}, "one sample spreads nowhere"


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "samples.csv"
    path.write_text("old")

    def fail(tmp):
        tmp.write_text("half")
        raise ValueError("interrupted")

    with pytest.raises(ValueError):
        atomic_write(path, fail)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["samples.csv"]


def test_a_missing_folder_is_a_one_line_error(tmp_path):
    with pytest.raises(DataError, match=r"nowhere/samples.csv: cannot write"):
        to_csv(tmp_path / "nowhere" / "samples.csv", _futures(), IDS, FRAME)
