"""Training: config loading, Min-SNR weights, checkpoints, exact resume, torchrun."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import make_trainer
from safetensors.torch import load_file

from gftd_core.data.windows import Window
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import CheckpointError, load_model
from gftd_core.train.config import ConfigError, load_config
from gftd_core.train.trainer import adam_kernel, min_snr_weight, speed_ramped, speed_scaled


def test_config_from_toml_yaml_and_overrides(tmp_path, tiny_config):
    cfg = load_config(tiny_config, ["lr=0.01", "denoiser.params.hidden=32"], epochs=3)
    assert (cfg.lr, cfg.epochs, cfg.pca_k, cfg.denoiser.params["hidden"]) == (0.01, 3, 4, 32)
    yml = tmp_path / "c.yaml"
    yml.write_text("split: hotel\nmin_snr_gamma: null\n")
    cfg = load_config(yml)
    assert cfg.split == "hotel" and cfg.min_snr_gamma is None


@pytest.mark.parametrize(
    "text,match",
    [
        ("epochz = 3\n", "epochz"),
        ("epochs = -1\n", "epochs"),
        ("split = 'mars'\n", "split"),
        ("[[x\n", "not valid"),
    ],
)
def test_bad_configs_are_one_line_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_config(path)
    assert "\n" not in str(err.value) and "bad.toml" in str(err.value)


def test_min_snr_weight():
    snr = torch.tensor([100.0, 5.0, 0.5])
    assert torch.allclose(min_snr_weight(snr, 5.0), torch.tensor([0.05, 1.0, 1.0]))
    assert torch.equal(min_snr_weight(snr, None), torch.ones(3))


def test_training_lowers_loss_and_writes_loadable_checkpoints(tiny_config, synthetic_root, tmp_path):
    out = tmp_path / "run"
    trainer = make_trainer(tiny_config, synthetic_root, out, "epochs=6", "lr=0.01")
    state = trainer.fit()
    assert state.history[-1]["train_loss"] < state.history[0]["train_loss"]
    for name in ("best", "last"):
        model, meta = load_model(out / name, load_registries())
        assert model.pca.k == 4 and meta["config"]["epochs"] == 6
    assert (out / "last" / "train.json").exists() and not (out / "best" / "train.json").exists()


def test_speed_scaling_keeps_the_centre_and_scales_every_step_by_one_factor_in_range():
    rng = np.random.default_rng(0)
    windows = [
        Window("s.txt", 70, np.arange(3), rng.normal(size=(3, 20, 2)).cumsum(1), np.arange(20) * 10) for _ in range(50)
    ]
    scaled = speed_scaled(windows, (0.5, 2.0), torch.Generator().manual_seed(0))
    factors = []
    for before, after in zip(windows, scaled, strict=True):
        steps_before, steps_after = (np.linalg.norm(np.diff(w.traj, axis=1), axis=-1) for w in (before, after))
        ratio = steps_after / steps_before
        assert np.allclose(ratio, ratio.flat[0])
        assert np.allclose(after.traj.reshape(-1, 2).mean(0), before.traj.reshape(-1, 2).mean(0))
        factors.append(ratio.flat[0])
    assert 0.5 <= min(factors) < 0.8 and 1.4 < max(factors) <= 2.0
    again = speed_scaled(windows, (0.5, 2.0), torch.Generator().manual_seed(0))
    assert all(np.array_equal(a.traj, b.traj) for a, b in zip(scaled, again, strict=True))


def test_speed_scale_trains_and_bad_ranges_are_refused(tiny_config, synthetic_root, tmp_path):
    state = make_trainer(tiny_config, synthetic_root, tmp_path / "run", "epochs=1", "speed_scale=[0.7,1.5]").fit()
    assert np.isfinite(state.history[-1]["train_loss"])
    with pytest.raises(ConfigError, match="speed_scale"):
        load_config(tiny_config, ["speed_scale=[1.5,0.7]"])


def test_speed_ramp_keeps_the_current_position_and_changes_speed_linearly_within_the_bound():
    velocity = np.array([[0.4, 0.1], [-0.2, 0.3]])
    walk = np.arange(20)[None, :, None] * velocity[:, None] + np.array([[1.0, 2.0], [0.0, -1.0]])[:, None]
    windows = [Window("s.txt", 70, np.arange(2), walk, np.arange(20) * 10) for _ in range(200)]
    ramped = speed_ramped(windows, 0.3, torch.Generator().manual_seed(0))
    changes = []
    for after in ramped:
        assert np.allclose(after.traj[:, 7], walk[:, 7])
        speed = np.linalg.norm(np.diff(after.traj, axis=1), axis=-1) / np.linalg.norm(velocity, axis=-1)[:, None]
        assert np.allclose(np.diff(speed, 2), 0, atol=1e-9)  # a constant rate of change
        changes.append(speed[0, -1] / speed[0, 6] - 1)
    changes = np.array(changes)
    assert np.all(np.abs(changes) < 0.3 / (1 - 0.3 / 24)) and changes.min() < -0.2 and changes.max() > 0.2
    again = speed_ramped(windows, 0.3, torch.Generator().manual_seed(0))
    assert all(np.array_equal(a.traj, b.traj) for a, b in zip(ramped, again, strict=True))


def test_speed_ramp_trains_and_bad_values_are_refused(tiny_config, synthetic_root, tmp_path):
    state = make_trainer(tiny_config, synthetic_root, tmp_path / "run", "epochs=1", "speed_ramp=0.3").fit()
    assert np.isfinite(state.history[-1]["train_loss"])
    with pytest.raises(ConfigError, match="speed_ramp"):
        load_config(tiny_config, ["speed_ramp=1.5"])


def test_a_narrower_edge_layer_trains_and_loads_at_its_width(tiny_config, synthetic_root, tmp_path):
    """``denoiser.params.edge_hidden`` reaches the model, its checkpoint and the model loaded back."""
    out = tmp_path / "run"
    make_trainer(tiny_config, synthetic_root, out, "epochs=1", "denoiser.params.edge_hidden=6").fit()
    model, meta = load_model(out / "best", load_registries())
    assert meta["denoiser"]["params"]["edge_hidden"] == 6
    denoiser = model.denoiser
    assert (denoiser.edge_in.out_features, denoiser.edge_out.in_features, denoiser.edge_out.out_features) == (6, 6, 16)


class _Interrupt(Exception):
    pass


def test_resume_continues_exactly(tiny_config, synthetic_root, tmp_path):
    straight = make_trainer(tiny_config, synthetic_root, tmp_path / "a", "epochs=2")
    straight.fit()
    interrupted = make_trainer(tiny_config, synthetic_root, tmp_path / "b", "epochs=2")

    def stop(record):
        raise _Interrupt

    with pytest.raises(_Interrupt):
        interrupted.fit(on_epoch=stop)
    resumed = make_trainer(tiny_config, synthetic_root, tmp_path / "b", "epochs=2")
    assert resumed.resume() and resumed.state.epoch == 1
    resumed.fit()
    a = load_file(str(tmp_path / "a" / "last" / "train.safetensors"))
    b = load_file(str(tmp_path / "b" / "last" / "train.safetensors"))
    for key in a:
        if not key.startswith("rng."):
            assert torch.equal(a[key], b[key]), key


@pytest.fixture
def checkpoint(tiny_config, synthetic_root, tmp_path) -> Path:
    make_trainer(tiny_config, synthetic_root, tmp_path / "run", "epochs=1").fit()
    return tmp_path / "run" / "best"


def test_corrupt_checkpoints_are_refused(checkpoint, tmp_path):
    regs = load_registries()
    weights = checkpoint / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-20])
    with pytest.raises(CheckpointError, match="sha256"):
        load_model(checkpoint, regs)


def test_foreign_and_pickle_files_are_refused(checkpoint, tmp_path):
    regs = load_registries()
    pickled = tmp_path / "model.pt"
    torch.save({"a": 1}, pickled)
    with pytest.raises(CheckpointError, match="never unpickles"):
        load_model(pickled, regs)
    meta = json.loads((checkpoint / "model.json").read_text())
    (checkpoint / "model.json").write_text(json.dumps({**meta, "format": "other"}))
    with pytest.raises(CheckpointError, match="not a gftd checkpoint"):
        load_model(checkpoint, regs)
    (checkpoint / "model.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_model(checkpoint, regs)
    with pytest.raises(CheckpointError, match="neither a folder nor a bundled model"):
        load_model(tmp_path / "nowhere", regs)


def test_pca_size_mismatch_is_named(checkpoint):
    meta = json.loads((checkpoint / "model.json").read_text())
    meta["denoiser"]["params"]["latent_dim"] = 6
    (checkpoint / "model.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="k=4 .*latent_dim=6"):
        load_model(checkpoint, load_registries())


def test_torchrun_two_cpu_processes(tiny_config, synthetic_root, tmp_path):
    torchrun = shutil.which("torchrun")
    if torchrun is None:
        pytest.skip("torchrun is not on PATH")
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        torchrun,
        "--nproc-per-node",
        "2",
        "--master-port",
        "29517",
        "-m",
        "gftd_core.cli.app",
        "train",
        "--config",
        str(tiny_config),
        "--data-root",
        str(synthetic_root),
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    model, meta = load_model(out / "last", load_registries())
    assert meta["epoch"] == 2
    assert "best val loss" in proc.stdout
    assert sys.executable


def test_a_run_lock_is_exclusive_released_and_taken_over_when_stale(tmp_path):
    import subprocess
    import sys

    from gftd_core.host.errors import ParameterError
    from gftd_core.train.lock import LOCK, run_lock

    with run_lock(tmp_path / "run") as lock:
        assert lock.read_text() == str(os.getpid())
    assert not (tmp_path / "run" / LOCK).exists()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / "run" / LOCK).write_text(gone.stdout.strip())  # a killed run's lock
    with run_lock(tmp_path / "run"):
        pass
    (tmp_path / "run" / LOCK).write_text(str(os.getppid()))  # a live one
    with pytest.raises(ParameterError, match="another training"):
        with run_lock(tmp_path / "run"):
            pass


def test_overwrite_replaces_a_run_and_resume_with_overwrite_is_refused(tmp_path):
    from gftd_core.cli.train import check_run_folder, clear_run
    from gftd_core.host.errors import ParameterError

    (tmp_path / "best").mkdir()
    (tmp_path / "train.log").write_text("old")
    check_run_folder(tmp_path, resume=False, overwrite=True)
    clear_run(tmp_path)
    assert not (tmp_path / "best").exists() and not (tmp_path / "train.log").exists()
    with pytest.raises(ParameterError, match="choose one"):
        check_run_folder(tmp_path, resume=True, overwrite=True)


def test_adam_kernel_takes_the_steps_of_the_per_tensor_loop():
    """The trainer's Adam implementation (fused on CPU) follows torch's reference loop to float32 rounding."""
    gen = torch.Generator().manual_seed(0)
    start = [torch.randn(shape, generator=gen) for shape in ((7, 5), (5,), (3, 2, 4))]
    grads = [[torch.randn(p.shape, generator=gen) for p in start] for _ in range(20)]
    runs = []
    for kernel in (adam_kernel(torch.device("cpu")), {"foreach": False}):
        params = [p.clone().requires_grad_() for p in start]
        opt = torch.optim.Adam(params, lr=1e-2, weight_decay=1e-3, **kernel)
        for step in grads:
            for p, g in zip(params, step, strict=True):
                p.grad = g.clone()
            opt.step()
        runs.append(params)
    assert adam_kernel(torch.device("cpu")) == ({"fused": True} if torch.__version__ >= (2, 4) else {"foreach": True})
    assert adam_kernel(torch.device("mps")) == {"foreach": True}
    for fused, loop, first in zip(*runs, start, strict=True):
        assert (fused - first).abs().max() > 0.05  # the steps moved the parameters
        torch.testing.assert_close(fused, loop, rtol=1e-5, atol=1e-6)
