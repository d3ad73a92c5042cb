"""A user's own data (issue 22, part 3): folders of Social-GAN text and TrajNet++ ndjson files.

Every file is tiny and synthetic, written to ``tmp_path``: walkers on straight lines, so that
resampling a faster or slower recording onto the 0.4 s grid gives back the 2.5 fps positions.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_CONFIG, run_cli

from gftd_core.cli import eval as eval_cli
from gftd_core.data.folder import FolderDataset, draw_even, load_folder, track_files, window_stats
from gftd_core.data.ndjson import parse_ndjson_text
from gftd_core.data.tracks import ETHUCY_FRAME_RATE
from gftd_core.data.windows import load_file
from gftd_core.host.errors import DataError


def walkers(seconds: float, rate: float, agents: int = 3, seed: int = 0, unit: float = 1.0) -> list[tuple]:
    """Rows ``(frame, ped, x, y)``: ``agents`` walkers at 1.2 m/s sampled ``rate`` times a second.

    Frame ids count 25 a second (ETH/UCY's), so a rate of 2.5 steps by 10 and 5 by 5; ``unit``
    is the coordinates' units per metre. Agent 1 stands still.
    """
    rng = np.random.default_rng(seed)
    step = ETHUCY_FRAME_RATE / rate
    rows = []
    for ped in range(1, agents + 1):
        start = rng.uniform(-4, 4, 2)
        heading = rng.uniform(0, 2 * np.pi)
        velocity = 0.0 if ped == 1 else 1.2 * np.array([np.cos(heading), np.sin(heading)])
        for k in range(int(seconds * rate)):
            t = k / rate
            x, y = (start + velocity * t) * unit
            rows.append((round(k * step), ped, x, y))
    return sorted(rows)


def write_sgan(path: Path, rows: list[tuple], sep: str = "\t") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(sep.join([f"{f:.1f}", f"{p:.1f}", f"{x:.6f}", f"{y:.6f}"]) + "\n" for f, p, x, y in rows))
    return path


def write_ndjson(path: Path, rows: list[tuple], fps: float | None = 2.5) -> Path:
    scene = {"id": 0, "p": 1, "s": rows[0][0], "e": rows[-1][0], **({"fps": fps} if fps else {})}
    lines = [json.dumps({"scene": scene})]
    lines += [json.dumps({"track": {"f": f, "p": p, "x": x, "y": y}}) for f, p, x, y in rows]
    lines.append(json.dumps({"track": {"f": rows[0][0], "p": 1, "x": 0.0, "y": 0.0, "prediction_number": 0}}))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def positions(windows) -> np.ndarray:
    return np.stack([w.traj for w in windows])


# -- reading and checking ----------------------------------------------------------------------------


def test_folder_reads_both_formats_recursively(tmp_path: Path) -> None:
    rows = walkers(12, 2.5)
    write_sgan(tmp_path / "a.txt", rows)
    write_sgan(tmp_path / "sub" / "b.txt", rows, sep=" ")
    write_ndjson(tmp_path / "sub" / "c.ndjson", rows)
    (tmp_path / "README.md").write_text("notes")
    (tmp_path / ".hidden.csv").write_text("x")
    folder = load_folder(tmp_path)
    assert [f.name for f in folder.files] == ["a.txt", "sub/b.txt", "sub/c.ndjson"]
    reference = load_file(tmp_path / "a.txt")
    assert len(reference) == 30 - 19
    for item in folder.files:
        assert not item.rate.resampled and item.rate.step == 10 and item.rate.fps == pytest.approx(2.5)
        assert {w.scene for w in item.windows} == {item.name}
        np.testing.assert_allclose(positions(item.windows), positions(reference), atol=1e-6)
    assert folder.files[2].rate.source == "the file's scene lines"


def test_five_fps_file_is_resampled_to_the_2_5_fps_grid(tmp_path: Path) -> None:
    slow = load_folder(write_sgan(tmp_path / "slow" / "walk.txt", walkers(12, 2.5))).files[0]
    fast = load_folder(write_sgan(tmp_path / "fast" / "walk.txt", walkers(12, 5.0))).files[0]
    assert fast.rate.step == 5 and fast.rate.fps == pytest.approx(5.0) and fast.rate.resampled
    assert fast.note is not None and "resampled to 2.5 fps" in fast.note and "--fps" in fast.note
    assert [w.frame for w in fast.windows] == [w.frame for w in slow.windows]
    np.testing.assert_allclose(positions(fast.windows), positions(slow.windows), atol=1e-5)
    # the same recording with frame ids 0, 1, 2, ...: --fps states their rate
    renumbered = [(f // 5, p, x, y) for f, p, x, y in walkers(12, 5.0)]
    stated = load_folder(write_sgan(tmp_path / "ids" / "walk.txt", renumbered), fps=5.0).files[0]
    assert stated.rate.source == "--fps" and stated.rate.resampled
    np.testing.assert_allclose(positions(stated.windows), positions(slow.windows), atol=1e-5)
    # a TrajNet++ file states the rate of its rows in its scene lines
    scenes = load_folder(write_ndjson(tmp_path / "nd" / "walk.ndjson", renumbered, fps=5.0)).files[0]
    assert scenes.rate.source == "the file's scene lines" and scenes.rate.fps == pytest.approx(5.0)
    np.testing.assert_allclose(positions(scenes.windows), positions(slow.windows), atol=1e-5)


def test_two_fps_file_is_upsampled_and_one_fps_refused(tmp_path: Path) -> None:
    renumbered = [(round(f / 12.5), p, x, y) for f, p, x, y in walkers(16, 2.0)]  # frame ids 0, 1, 2, ...
    two = load_folder(write_sgan(tmp_path / "two.txt", renumbered), fps=2.0).files[0]
    assert two.rate.fps == pytest.approx(2.0) and two.windows
    slow = load_folder(write_sgan(tmp_path / "ref" / "walk.txt", walkers(16, 2.5))).files[0]
    np.testing.assert_allclose(positions(two.windows[:3]), positions(slow.windows[:3]), atol=1e-5)
    write_sgan(tmp_path / "one" / "walk.txt", walkers(40, 1.0))
    with pytest.raises(DataError, match=r"walk.txt: frame step 25 .* is 1 fps, too coarse .* pass --fps"):
        load_folder(tmp_path / "one")


def test_pixel_coordinates_are_refused_without_scale(tmp_path: Path) -> None:
    path = write_sgan(tmp_path / "pixels.txt", walkers(12, 2.5, unit=40.0))
    with pytest.raises(DataError, match=r"pixels.txt: coordinates look like pixels.*pass --scale"):
        load_folder(path)
    scaled = load_folder(path, scale=1 / 40).files[0]
    reference = load_file(write_sgan(tmp_path / "metres" / "pixels.txt", walkers(12, 2.5)))
    np.testing.assert_allclose(positions(scaled.windows), positions(reference), atol=1e-5)
    with pytest.raises(DataError, match=r"after --scale 0\.5"):
        load_folder(path, scale=0.5)


def test_ndjson_reader() -> None:
    text = "\n".join(
        [
            '{"scene": {"id": 1, "p": 2, "s": 0, "e": 10, "fps": 2.5}}',
            '{"track": {"f": 0, "p": 2, "x": 1.0, "y": 2.0}}',
            "",
            '{"track": {"f": 10, "p": 2, "x": 1.5, "y": 2.0, "scene_id": 1}}',
            '{"track": {"f": 10, "p": 2, "x": 9.0, "y": 9.0, "prediction_number": 3}}',
        ]
    )
    rows, fps = parse_ndjson_text(text, "t.ndjson")
    assert fps == 2.5 and rows.tolist() == [[0, 2, 1.0, 2.0], [10, 2, 1.5, 2.0]]
    bad = {
        '{"track": {"f": 0, "p": 1, "x": 1}}': r"t.ndjson:1: track lacks 'y'",
        '{"track": {"f": 0, "p": 1, "x": "a", "y": 1}}': r"t.ndjson:1: track field 'x' is \"a\", not a number",
        '{"track": {"f": 0.5, "p": 1, "x": 1, "y": 1}}': r"t.ndjson:1: frame id 0.5 is not integer-valued",
        '{"track": {"f": 0, "p": 1, "x": 1, "y": 1}}\n{"track": {"f": 0, "p": 1, "x": 2, "y": 1}}': r"t.ndjson:2: dup",
        "{not json": r"t.ndjson:1: not valid JSON",
        '{"person": 1}': r"t.ndjson:1: expected \{\"scene\"",
        '{"scene": {"fps": 2.5}}\n{"scene": {"fps": 5}}': r"t.ndjson:2: scene fps 5 differs from 2.5 \(line 1\)",
        '{"scene": {"fps": 2.5}}': r"t.ndjson: no track lines",
    }
    for text, pattern in bad.items():
        with pytest.raises(DataError, match=pattern):
            parse_ndjson_text(text, "t.ndjson")


def test_bad_folders(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match=r"empty: no track files; expected .txt"):
        track_files(empty)
    with pytest.raises(DataError, match=r"nowhere: no such folder or file"):
        track_files(tmp_path / "nowhere")
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / "tracks.csv").write_text("1,2,3,4\n")
    with pytest.raises(DataError, match=r"tracks.csv: unknown extension '.csv'; expected .txt"):
        track_files(tmp_path / "odd")
    short = write_sgan(tmp_path / "short" / "a.txt", walkers(4, 2.5))
    folder = load_folder(short.parent)
    assert folder.windows == []


def test_draw_even_spreads_windows_across_files() -> None:
    groups = [list(range(100)), list(range(100, 103)), list(range(200, 240))]
    drawn = draw_even(groups, 20, seed=0)
    assert len(drawn) == 20 and len(set(drawn)) == 20
    counts = [sum(1 for w in drawn if lo <= w < lo + 100) for lo in (0, 100, 200)]
    assert counts[1] == 3 and abs(counts[0] - counts[2]) <= 1  # the small file gives its rest to the others
    assert drawn == sorted(drawn)  # file, then frame order
    assert draw_even(groups, 20, seed=0) == drawn and draw_even(groups, 20, seed=1) != drawn
    assert draw_even(groups, None) == draw_even(groups, 1000) == [w for g in groups for w in g]
    assert len(draw_even(groups, 2, seed=3)) == 2


def test_window_stats_counts_standing_agents(tmp_path: Path) -> None:
    windows = load_file(write_sgan(tmp_path / "a.txt", walkers(12, 2.5)))
    stats = window_stats(windows)
    assert stats["windows"] == len(windows) and stats["mean_agents"] == 3
    assert stats["standing"] == pytest.approx(1 / 3) and stats["extent_median"] > 0


# -- the command line ----------------------------------------------------------------------------------


def user_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "mine"
    write_sgan(folder / "long.txt", walkers(40, 2.5, agents=4, seed=1))
    write_sgan(folder / "fast.txt", walkers(12, 5.0, seed=2))
    write_ndjson(folder / "scenes" / "c.ndjson", walkers(14, 2.5, seed=3))
    return folder


def test_eval_data_prints_a_per_file_breakdown(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = user_folder(tmp_path)
    code, out, err = run_cli(["eval", "--data", str(folder), "--samples", "2"], capsys)
    assert code == 0, err
    assert "fast.txt: frame step 5 read as 5 fps" in err and "resampled" in err
    assert f"cv on {folder}: 108 windows" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("  ") and ".txt" in line}
    assert rows["long.txt"][1] == "81" and rows["fast.txt"][1] == "11"
    assert "scenes/c.ndjson" in out
    code, out, _ = run_cli(["eval", "--data", str(folder), "--samples", "2", "--json", "--limit", "30"], capsys)
    report = json.loads(out)
    files = report["files"]
    assert list(files) == ["fast.txt", "long.txt", "scenes/c.ndjson"]
    assert report["windows"] == 30 and [files[f]["windows"] for f in files] == [10, 10, 10]
    weighted = sum(f["min_jade"] * f["windows"] for f in files.values()) / report["windows"]
    assert weighted == pytest.approx(report["min_jade"])
    assert report["data"] == str(folder) and report["limit"] == 30


def test_eval_data_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = user_folder(tmp_path)
    (folder / "long.txt").write_text((folder / "long.txt").read_text() + "1 2 3\n")
    bad = tmp_path / "pix"
    write_sgan(bad / "p.txt", walkers(12, 2.5, unit=50.0))
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = {
        ("eval", "--data", str(folder)): r"long.txt:\d+: expected 4 columns",
        ("eval", "--data", str(bad)): r"p.txt: coordinates look like pixels.*--scale",
        ("eval", "--data", str(empty)): r"empty: no track files",
        ("eval", "--data", str(empty), "--split", "eth"): r"--data and --split: choose one",
        ("eval", "--split", "eth", "--fps", "5"): r"--fps and --scale apply to --data",
        ("data", "stats", str(bad)): r"p.txt: coordinates look like pixels",
        ("data", "stats", str(bad), "--scale", "-1"): r"--scale -1: must be a positive",
        ("data", "stats"): r"give a folder \(gftd data stats DIR\) or --split NAME",
    }
    for args, pattern in cases.items():
        code, out, err = run_cli(list(args), capsys)
        assert code == 2 and out == "", (args, out)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        assert err.startswith("error: ") and re.search(pattern, err), (args, err)


def test_data_stats_on_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = user_folder(tmp_path)
    code, out, err = run_cli(["data", "stats", str(folder)], capsys)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split() == ["file", "windows", "peds", "agents/win", "step", "fps", "extent", "m", "standing"]
    fast = next(line.split() for line in lines if line.startswith("fast.txt"))
    assert fast[1:6] == ["11", "3", "3.00", "5", "5"] and fast[-1] == "33.3%"
    assert lines[-1].split()[:2] == ["all", "108"]
    code, out, _ = run_cli(["data", "stats", str(folder), "--json"], capsys)
    report = json.loads(out)
    assert [r["file"] for r in report["files"]] == ["fast.txt", "long.txt", "scenes/c.ndjson"]
    assert report["files"][0]["resampled"] and report["total"]["windows"] == 108


def test_eval_data_default_checkpoint(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(eval_cli, "bundled_names", lambda: ["all", "eth"])
    assert eval_cli.default_data_checkpoint() == "all" and capsys.readouterr().err == ""
    monkeypatch.setattr(eval_cli, "bundled_names", lambda: ["eth", "univ"])
    assert eval_cli.default_data_checkpoint() == "univ"
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'all' model is not installed" in err and "--checkpoint" in err


def test_train_on_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "mine"
    write_sgan(data / "train" / "a.txt", walkers(30, 2.5, agents=4, seed=1))
    write_sgan(data / "train" / "b.txt", walkers(12, 5.0, seed=2))
    write_ndjson(data / "val" / "c.ndjson", walkers(14, 2.5, seed=3))
    source = FolderDataset(str(data))
    assert len(source.windows("train")) == 75 - 19 + 11 and len(source.windows("val")) == 16
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_CONFIG.replace("epochs = 2", "epochs = 1"))
    out = tmp_path / "run"
    args = ["train", "--data", str(data), "--config", str(config), "--out", str(out), "--no-progress"]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    assert (out / "best" / "model.json").is_file()
    code, _, err = run_cli(["train", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r2")], capsys)
    assert code == 2 and "nowhere/train: no such folder" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(["train", "--data", str(data), "--split", "eth", "--out", str(tmp_path / "r3")], capsys)
    assert code == 2 and "drop --split" in err
