"""Windowing, data-root resolution, the eth_ucy dataset, batching (synthetic files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gftd_core.data.batching import bucket_batches, collate
from gftd_core.data.ethucy import EthUcyDataset, EthUcyParams
from gftd_core.data.root import ENV_VAR, default_data_root, resolve_data_root
from gftd_core.data.windows import Window, frame_step, load_part, windows_from_array
from gftd_core.host.errors import DataError, ParameterError


def track(ped: int, frames: list[int], x0: float = 0.0, y0: float = 0.0) -> list[tuple[float, ...]]:
    return [(f, ped, x0 + 0.01 * f, y0 + ped) for f in frames]


def scene_rows() -> np.ndarray:
    """Frames 0..290 step 10, then a jump to 1000..1190.

    ped 1: 0..290 (30 frames) -> 11 windows; ped 2: 50..250 (21 frames) -> 2 windows;
    ped 3: 1000..1190 -> 1 window; ped 4: 200..290 and 1000..1090, 20 consecutive
    distinct frame ids across the jump -> no window; ped 5: 10 frames -> none.
    """
    first = list(range(0, 300, 10))
    rows = track(1, first) + track(2, list(range(50, 260, 10)))
    rows += track(3, list(range(1000, 1200, 10))) + track(4, list(range(200, 300, 10)) + list(range(1000, 1100, 10)))
    rows += track(5, list(range(0, 100, 10)))
    rng = np.random.default_rng(0)
    data = np.array(rows, dtype=np.float64)
    return data[rng.permutation(len(data))]


def test_windows_counts_agents_and_gap() -> None:
    windows = windows_from_array(scene_rows(), "synthetic.txt")
    assert len(windows) == 12  # 11 starts (0..100) with ped 1, one after the jump; ped 4 never
    by_frame = {w.frame: w for w in windows}
    assert sorted(by_frame) == [*range(70, 180, 10), 1070]
    assert by_frame[120].agent_ids.tolist() == [1, 2]  # start 50: ped 2 full
    assert by_frame[130].agent_ids.tolist() == [1, 2]
    assert by_frame[110].agent_ids.tolist() == [1]
    assert by_frame[1070].agent_ids.tolist() == [3]
    assert all(4 not in w.agent_ids for w in windows)


def test_window_contents() -> None:
    w = next(w for w in windows_from_array(scene_rows(), "dir/synthetic.txt") if w.frame == 120)
    assert w.scene == "dir/synthetic.txt" and w.seq == "synthetic"
    assert w.frames.tolist() == list(range(50, 250, 10))
    assert w.traj.shape == (2, 20, 2) and w.history.shape == (2, 8, 2) and w.future.shape == (2, 12, 2)
    np.testing.assert_allclose(w.traj[1, :, 0], 0.01 * np.arange(50, 250, 10))
    np.testing.assert_allclose(w.traj[1, :, 1], 2.0)
    assert w.history[0, -1, 0] == pytest.approx(1.2)  # current frame 120 is the 8th frame


def test_frame_step_is_most_common_gap() -> None:
    assert frame_step(np.array([0, 10, 20, 30, 100, 110])) == 10
    assert frame_step(np.array([0, 6, 12])) == 6
    assert frame_step(np.array([5])) == 0


def test_short_file_has_no_windows() -> None:
    assert windows_from_array(np.array(track(1, list(range(0, 190, 10)))), "x.txt") == []


def write_root(root: Path) -> None:
    for split in ("eth", "hotel"):
        for part in ("train", "val", "test"):
            folder = root / split / part
            folder.mkdir(parents=True)
            rows = scene_rows()
            np.savetxt(folder / "b_scene.txt", rows, fmt="%.2f", delimiter="\t")
            np.savetxt(folder / "a_scene.txt", rows[rows[:, 1] == 3], fmt="%.2f", delimiter="\t")


def test_load_part_orders_files_and_counts(tmp_path: Path) -> None:
    write_root(tmp_path)
    windows = load_part(tmp_path, "eth", "test")
    assert [w.scene for w in windows[:2]] == ["a_scene.txt", "b_scene.txt"]
    assert len(windows) == 1 + 12


def test_load_part_errors(tmp_path: Path) -> None:
    write_root(tmp_path)
    with pytest.raises(DataError, match="unknown split 'mars'"):
        load_part(tmp_path, "mars", "test")
    with pytest.raises(DataError, match="unknown part"):
        load_part(tmp_path, "eth", "dev")
    with pytest.raises(DataError, match="does not exist"):
        load_part(tmp_path, "univ", "test")
    (tmp_path / "zara1" / "test").mkdir(parents=True)
    with pytest.raises(DataError, match="no .txt files"):
        load_part(tmp_path, "zara1", "test")


def test_root_resolution_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    explicit, env, xdg, home = (tmp_path / n for n in ("explicit", "env", "xdg", "home"))
    for folder in (explicit, env, xdg / "gftd" / "eth_ucy", home / ".local" / "share" / "gftd" / "eth_ucy"):
        folder.mkdir(parents=True)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("XDG_DATA_HOME", raising=False)
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert resolve_data_root() == home / ".local" / "share" / "gftd" / "eth_ucy"
    monkeypatch.setenv("XDG_DATA_HOME", str(xdg))
    assert resolve_data_root() == default_data_root() == xdg / "gftd" / "eth_ucy"
    monkeypatch.setenv(ENV_VAR, str(env))
    assert resolve_data_root() == env
    assert resolve_data_root(explicit) == explicit


def test_missing_root_is_one_line_with_hint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "absent"))
    with pytest.raises(DataError) as info:
        resolve_data_root()
    message = str(info.value)
    assert "--data-root" in message and ENV_VAR in message and "\n" not in message


def test_dataset_and_params(tmp_path: Path) -> None:
    write_root(tmp_path)
    ds = EthUcyDataset(root=str(tmp_path), split="hotel")
    assert len(ds.windows("val")) == 13 and ds.windows("val") is ds.windows("val")
    with pytest.raises(DataError, match="unknown part"):
        ds.windows("dev")
    with pytest.raises(ParameterError, match="split"):
        EthUcyDataset(root=str(tmp_path), split="mars")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        EthUcyParams(root=None, split="eth", extra=1)  # type: ignore[call-arg]
    assert EthUcyParams().split == "eth" and EthUcyParams().root is None


def make_windows(counts: list[int]) -> list[Window]:
    out = []
    for i, n in enumerate(counts):
        traj = np.zeros((n, 20, 2))
        traj[..., 0] = np.arange(20) * 0.4
        traj[..., 1] = np.arange(n)[:, None] * 2.0
        out.append(Window("s.txt", 70 + 10 * i, np.arange(n), traj, np.arange(20) * 10 + 10 * i))
    return out


def test_bucket_batches_groups_by_agent_count() -> None:
    windows = make_windows([1, 30, 2, 1, 30, 3, 2])
    chunks = bucket_batches(windows, batch_size=3)
    assert chunks == [[0, 3, 2], [6, 5, 1], [4]]
    capped = bucket_batches(windows, batch_size=10, max_agents=40)
    assert all(len(c) * max(windows[i].n_agents for i in c) <= 40 or len(c) == 1 for c in capped)
    assert [windows[c[-1]].n_agents for c in capped] == [3, 30, 30]
    shuffled = bucket_batches(windows, 2, shuffle=True, generator=torch.Generator().manual_seed(3))
    again = bucket_batches(windows, 2, shuffle=True, generator=torch.Generator().manual_seed(3))
    assert shuffled == again
    assert sorted(i for c in shuffled for i in c) == list(range(len(windows)))
    with pytest.raises(ValueError):
        bucket_batches(windows, 0)


def test_collate_pads_and_derives_frames() -> None:
    windows = make_windows([1, 3])
    batch = collate(windows)
    assert batch.world.shape == (2, 3, 20, 2) and batch.history.shape == (2, 3, 8, 2)
    assert batch.agent_mask.tolist() == [[True, False, False], [True, True, True]]
    assert batch.history_mask[0].tolist() == [[True] * 8, [False] * 8, [False] * 8]
    assert torch.all(batch.world[0, 1:] == 0) and torch.all(batch.history[0, 1:] == 0)
    torch.testing.assert_close(batch.origin, batch.history[:, :, 7])
    torch.testing.assert_close(batch.angle, torch.zeros(2, 3))  # all move along +x
    assert batch.edges.shape == (2, 3, 3, 6) and torch.all(batch.edges[0, 1:] == 0)
    torch.testing.assert_close(batch.edges[1, 0, 1, 0], torch.tensor(2.0))
    assert batch.future.shape == (2, 3, 12, 2) and batch.frames == [70, 80]
    local = batch.local_world()
    torch.testing.assert_close(local[1, :, 7], torch.zeros(3, 2))
