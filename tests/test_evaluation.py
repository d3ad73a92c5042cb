"""Evaluation path: CV baseline, evaluate(), .npz and harness export, the data/eval CLI."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

from gftd_core.cli.data import data_app
from gftd_core.cli.eval import eval_command
from gftd_core.data.batching import Batch, collate
from gftd_core.data.windows import Window
from gftd_core.eval.evaluation import evaluate, export_harness, save_predictions
from gftd_core.host.errors import DataError, SamplingError, UnknownComponentError
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import build_corruptions
from gftd_core.predict.baselines import ConstantVelocity, constant_velocity
from gftd_guidance.corruptions import MissingFrames, Noise


def linear_window(n: int, frame: int = 70, turn: float = 0.0) -> Window:
    t = np.arange(20, dtype=np.float64)
    v = np.stack([0.4 + 0.1 * np.arange(n), 0.2 * np.ones(n)], axis=-1)  # (N, 2) per step
    traj = v[:, None, :] * t[None, :, None] + np.arange(n)[:, None, None] * np.array([0.0, 3.0])
    traj[:, 8:, 1] += turn * np.arange(1, 13)
    frames = np.arange(20, dtype=np.int64) * 10 + frame - 70
    return Window("scene_a.txt", frame, np.arange(n) + 1, traj, frames)


def test_constant_velocity_uses_last_two_available_frames() -> None:
    hist = torch.arange(8, dtype=torch.float32)[:, None] * torch.tensor([1.0, 0.5])
    mask = torch.ones(8, dtype=torch.bool)
    torch.testing.assert_close(constant_velocity(hist, mask, 2), torch.tensor([[8.0, 4.0], [9.0, 4.5]]))
    hist[6] = 100.0  # garbage in a missing frame
    mask[6] = False
    torch.testing.assert_close(constant_velocity(hist, mask, 1), torch.tensor([[8.0, 4.0]]))
    mask[:] = False
    mask[7] = True
    torch.testing.assert_close(constant_velocity(hist, mask, 2), hist[7].expand(2, 2))
    mask[:] = False
    mask[4] = mask[5] = True  # current frame missing: extrapolate from frame 5
    torch.testing.assert_close(constant_velocity(hist, mask, 1), torch.tensor([[8.0, 4.0]]))


def test_evaluate_cv_is_exact_on_linear_motion() -> None:
    windows = [linear_window(n, frame=70 + 10 * n) for n in (1, 3, 2)]
    result = evaluate(ConstantVelocity(), windows, samples=4, batch_size=2)
    for key in ("min_jade", "min_jfde", "min_ade", "min_fde"):
        assert result.metrics[key] == pytest.approx(0.0, abs=1e-5)  # float32 batches
    assert result.metrics["windows"] == 3 and result.metrics["agents"] == 6
    turned = evaluate(ConstantVelocity(), [linear_window(2, turn=0.1)], samples=3)
    assert turned.metrics["min_jfde"] == pytest.approx(1.2, abs=1e-5)  # 12 steps * 0.1 m


def test_corruption_does_not_depend_on_batch_size() -> None:
    windows = [linear_window(n, frame=70 + 10 * n) for n in (1, 3, 2, 4)]
    kw = {"samples": 2, "seed": 3, "corruption": [Noise(0.1), MissingFrames(0.5)]}
    a = evaluate(ConstantVelocity(), windows, batch_size=1, **kw)
    b = evaluate(ConstantVelocity(), windows, batch_size=64, **kw)
    assert a.metrics == pytest.approx(b.metrics)
    assert a.metrics["min_jade"] > 0.01
    np.testing.assert_allclose(a.per_window["min_jade"], b.per_window["min_jade"])
    c = evaluate(ConstantVelocity(), windows, batch_size=1, **{**kw, "seed": 4})
    assert c.metrics["min_jade"] != pytest.approx(a.metrics["min_jade"])


class BadShape:
    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> torch.Tensor:
        return torch.zeros(batch.size, samples, batch.max_agents, 11, 2)


class NotFinite:
    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> torch.Tensor:
        return torch.full((batch.size, samples, batch.max_agents, 12, 2), float("nan"))


def test_evaluate_rejects_bad_predictions() -> None:
    with pytest.raises(ValueError, match="expected"):
        evaluate(BadShape(), [linear_window(2)], samples=2)
    with pytest.raises(SamplingError):
        evaluate(NotFinite(), [linear_window(2)], samples=2)
    with pytest.raises(DataError):
        evaluate(ConstantVelocity(), [], samples=2)


class Jitter:
    """Distinct samples: CV plus k centimetres along x for sample k."""

    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> torch.Tensor:
        base = ConstantVelocity().predict(batch, samples, generator)
        return base + 0.01 * torch.arange(samples, dtype=base.dtype)[None, :, None, None, None] * torch.tensor(
            [1.0, 0.0], dtype=base.dtype
        )


def test_save_predictions_layout(tmp_path: Path) -> None:
    windows = [linear_window(3), linear_window(1, frame=200)]
    result = evaluate(Jitter(), windows, samples=3, keep_predictions=True, corruption=MissingFrames(0.25))
    path = save_predictions(result, tmp_path / "out" / "eth.npz")
    with np.load(path, allow_pickle=False) as data:
        assert data["scene"].tolist() == ["scene_a.txt", "scene_a.txt"]
        assert data["frame"].tolist() == [70, 200]
        assert data["agent_offsets"].tolist() == [0, 3, 4]
        assert data["agent_ids"].tolist() == [1, 2, 3, 1]
        assert data["pred"].shape == (4, 3, 12, 2) and data["pred"].dtype == np.float32
        np.testing.assert_allclose(data["future_gt"][:3], windows[0].future)
        np.testing.assert_allclose(data["history_gt"][3], windows[1].history[0])
        assert data["history_mask"].sum(axis=1).tolist() == [6, 6, 6, 6]
        np.testing.assert_allclose(data["pred"][0, 2] - data["pred"][0, 0], np.tile([0.02, 0.0], (12, 1)), atol=1e-6)
        assert data["frame_ids"][1, 7] == 200
        assert '"samples": 3' in str(data["meta"])


def test_save_requires_kept_predictions(tmp_path: Path) -> None:
    result = evaluate(ConstantVelocity(), [linear_window(2)], samples=2)
    with pytest.raises(DataError, match="keep_predictions"):
        save_predictions(result, tmp_path / "x.npz")


def test_export_harness_layout(tmp_path: Path) -> None:
    window = linear_window(2, frame=120)
    result = evaluate(Jitter(), [window], samples=3, keep_predictions=True)
    base = export_harness(result, tmp_path, "cv")
    folder = base / "scene_a" / "frame_000120"
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["gt.txt", "obs.txt", "sample_000.txt", "sample_001.txt", "sample_002.txt"]
    obs = np.loadtxt(folder / "obs.txt")
    gt = np.loadtxt(folder / "gt.txt")
    assert obs.shape == (16, 4) and gt.shape == (24, 4)
    assert obs[-1, 0] == 120 and obs[:, 0].max() == 120 and gt[0, 0] == 130
    assert obs[:2, 1].tolist() == [1, 2]  # frame-major, agent ids
    np.testing.assert_allclose(gt[gt[:, 1] == 2][:, 2:], window.future[1], atol=1e-6)
    s2 = np.loadtxt(folder / "sample_002.txt")
    np.testing.assert_allclose(s2[:, 2] - gt[:, 2], 0.02, atol=1e-5)


def write_data_root(root: Path) -> None:
    t = np.arange(30)
    lines = [f"{10 * f}\t{p}.0\t{0.4 * f + p:.3f}\t{1.5 * p:.3f}" for f in t for p in (1, 2)]
    text = "\n".join(lines) + "\n"
    sums = []
    for part in ("train", "val", "test"):
        folder = root / "eth" / part
        folder.mkdir(parents=True)
        (folder / f"toy_{part}.txt").write_text(text)
        sums.append(f"{hashlib.sha256(text.encode()).hexdigest()}  eth/{part}/toy_{part}.txt")
    (root / "SHA256SUMS").write_text("\n".join(sums) + "\n")


def eval_app() -> typer.Typer:
    app = typer.Typer()
    app.command("eval")(eval_command)
    app.command("noop")(lambda: None)
    return app


def test_cli_stats_verify_and_eval(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    write_data_root(tmp_path)
    runner = CliRunner()
    out = runner.invoke(data_app, ["stats", "--split", "eth", "--data-root", str(tmp_path)])
    assert out.exit_code == 0, out.output
    assert "test       11        2.00          2" in out.output
    out = runner.invoke(data_app, ["verify", "--data-root", str(tmp_path)])
    assert out.exit_code == 0 and "all 3 files match" in out.output
    (tmp_path / "eth" / "val" / "toy_val.txt").write_text("0 1 0 0\n")
    out = runner.invoke(data_app, ["verify", "--data-root", str(tmp_path)])
    assert isinstance(out.exception, DataError) and "wrong checksum" in str(out.exception)
    npz, harness = tmp_path / "p.npz", tmp_path / "h"
    args = [
        "eval",
        "--split",
        "eth",
        "--data-root",
        str(tmp_path),
        "--samples",
        "2",
        "--save-npz",
        str(npz),
        "--export-harness",
        str(harness),
        "--corrupt",
        "noise:sigma=0.05",
    ]
    out = runner.invoke(eval_app(), args)
    assert out.exit_code == 0, out.output
    assert "minJADE" in out.output and "11 windows" in out.output and "noise:sigma=0.05" in out.output
    assert npz.is_file() and (harness / "cv" / "toy_test" / "frame_000070" / "sample_001.txt").is_file()


def test_cli_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runner = CliRunner()
    monkeypatch.setenv("GFTD_DATA_ROOT", str(tmp_path / "none"))
    out = runner.invoke(data_app, ["stats", "--split", "eth"])
    assert isinstance(out.exception, DataError) and "GFTD_DATA_ROOT" in str(out.exception)
    out = runner.invoke(eval_app(), ["eval", "--method", "magic"])
    assert isinstance(out.exception, UnknownComponentError)
    monkeypatch.setenv("GFTD_BLOCK_PLUGINS", "core")
    with pytest.raises(Exception, match="sigma"):
        build_corruptions("noise:sigma=-1", load_registries())
    assert [type(c) for c in build_corruptions("missing:ratio=0.5", load_registries())] == [MissingFrames]


def test_collate_cv_shapes() -> None:
    batch = collate([linear_window(2), linear_window(4)])
    pred = ConstantVelocity().predict(batch, 5, torch.Generator())
    assert pred.shape == (2, 5, 4, 12, 2) and torch.all(pred[0, :, 2:] == 0)
