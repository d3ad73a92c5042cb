"""Faults: non-finite guidance, scenes too large for memory, and training killed mid-epoch.

``docs/reliability.md`` states the guarantees these tests check.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY_CONFIG, run_cli, write_synthetic_scene

from gftd_core.api import DEFAULT_MAX_MEMORY_GIB, Sampler, sampling_memory_bytes
from gftd_core.cli.sample import sample_command, sampler_options
from gftd_core.data.scene import Scene
from gftd_core.host.errors import ResourceError, SamplingError
from gftd_core.host.guidance import FunctionTerm
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.model.checkpoint import load_model, read_json, read_tensors, recover, write_checkpoint
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer
from gftd_guidance.terms import Reconstruction

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _scene(n: int = 2, seed: int = 0) -> Scene:
    """``n`` agents on straight walks, spread over 60 m."""
    rng = np.random.default_rng(seed)
    start, velocity = rng.uniform(-30, 30, (n, 2)), rng.uniform(-1.5, 1.5, (n, 2))
    history = start[:, None] + velocity[:, None] * 0.4 * np.arange(8)[None, :, None]
    return Scene(f"walk{n}", 0, np.arange(1, n + 1), history, np.ones((n, 8), bool))


def _scene_file(tmp_path: Path, n: int = 2) -> Path:
    scene = _scene(n)
    doc = {
        "agents": [{"id": int(a), "history": h.tolist()} for a, h in zip(scene.agent_ids, scene.history, strict=True)]
    }
    path = tmp_path / f"walk{n}.json"
    path.write_text(json.dumps(doc))
    return path


def _futures(path: Path) -> np.ndarray:
    """``(agents, K, 12, 2)`` futures of a ``gftd sample`` JSON file."""
    return np.array([a["futures"] for a in json.loads(path.read_text())["agents"]])


# -- non-finite guidance --------------------------------------------------------------------------

NAN_GRADIENT_PLUGIN = """
from gftd_core.host.guidance import Term, TermParams
from gftd_core.host.hookspecs import hookimpl


class NanGradient(Term):
    '''A finite loss (zero) whose gradient is NaN: sqrt at 0 times a zero factor.'''

    name = "nangrad"

    def raw_loss(self, ctx):
        return (ctx.world[..., 0] * 0.0).abs().sqrt().sum((1, 2))


@hookimpl
def register_guidance(register):
    register("nangrad", NanGradient, TermParams)
"""


@pytest.fixture
def nan_plugin_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "plugins"
    folder.mkdir()
    (folder / "nangrad_plugin.py").write_text(NAN_GRADIENT_PLUGIN)
    return folder


def _sample(tiny_checkpoint: Path, out: Path, scene: Path, *extra: str) -> list[str]:
    args = ["sample", str(scene), "--checkpoint", str(tiny_checkpoint), "--samples", "3", "--no-progress"]
    return [*args, "--out", str(out), *extra]


def test_a_term_with_a_nan_gradient_is_named_by_gftd_sample(tiny_checkpoint, tmp_path, nan_plugin_dir, capsys):
    """The loss is finite, only its gradient is NaN: the sampler still finds and names the term."""
    scene = _scene_file(tmp_path)
    args = ["--plugins-dir", str(nan_plugin_dir), *_sample(tiny_checkpoint, tmp_path / "o.json", scene)]
    code, _, err = run_cli([*args, "--guidance", "rec,nangrad"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert re.match(r"error: guidance 'nangrad' gave a non-finite gradient at step t=\d+ in 3 rows", err), err
    assert not (tmp_path / "o.json").exists()


def test_on_nonfinite_skip_gives_finite_output(tiny_checkpoint, tmp_path, nan_plugin_dir, capsys):
    """``--on-nonfinite skip`` zeroes the bad rows' guidance step: finite futures, equal to no guidance."""
    scene = _scene_file(tmp_path)
    plug = ["--plugins-dir", str(nan_plugin_dir)]
    skipped, plain = tmp_path / "skip.json", tmp_path / "plain.json"
    code, _, err = run_cli(
        [*plug, *_sample(tiny_checkpoint, skipped, scene, "--guidance", "rec,nangrad", "--on-nonfinite", "skip")],
        capsys,
    )
    assert code == 0, err
    assert re.search(r"note: skipped \d+ non-finite guidance steps", err), err
    futures = _futures(skipped)
    assert futures.shape == (2, 3, 12, 2) and np.isfinite(futures).all()
    code, _, err = run_cli([*plug, *_sample(tiny_checkpoint, plain, scene, "--guidance", "none")], capsys)
    assert code == 0, err
    assert np.allclose(futures, _futures(plain), atol=1e-6), "every guided row was skipped: no guidance at all"


def test_on_nonfinite_skip_through_the_python_api(tiny_checkpoint):
    nan_loss = FunctionTerm(lambda ctx: ctx.world.sum((1, 2, 3)) * math.nan, name="nan_loss")
    with pytest.raises(SamplingError, match="guidance 'nan_loss' gave a non-finite gradient"):
        Sampler(tiny_checkpoint, nan_loss).sample(_scene(), samples=2)
    result = Sampler(tiny_checkpoint, nan_loss, options=SamplerOptions(on_nonfinite="skip")).sample(_scene(), 2)
    assert np.isfinite(result.world).all() and result.output.skipped_rows > 0


def test_clip_reaches_the_sampler(tiny_checkpoint, tmp_path, capsys):
    """``--clip`` bounds the guidance change: a tiny clip gives (nearly) the unguided samples."""
    scene = _scene_file(tmp_path)
    outs = {name: tmp_path / f"{name}.json" for name in ("plain", "rec", "clipped")}
    for name, extra in (
        ("plain", ["--guidance", "none"]),
        ("rec", ["--guidance", "rec:weight=1"]),
        ("clipped", ["--guidance", "rec:weight=1", "--clip", "1e-9"]),
    ):
        code, _, err = run_cli(_sample(tiny_checkpoint, outs[name], scene, *extra), capsys)
        assert code == 0, err
    plain, rec, clipped = (_futures(outs[n]) for n in ("plain", "rec", "clipped"))
    assert np.abs(rec - plain).max() > 1e-3, "the guidance must matter for this check to mean anything"
    assert np.abs(clipped - plain).max() < 1e-4
    assert sampler_options("skip", 0.5) == SamplerOptions(clip=0.5, on_nonfinite="skip")


def test_non_finite_samples_are_refused(tiny_checkpoint):
    """A model that outputs NaN (weights edited after loading, past the load-time check) is caught at the end."""
    model, _ = load_model(tiny_checkpoint, load_registries())
    with torch.no_grad():
        next(model.denoiser.head.parameters()).fill_(math.nan)
    with pytest.raises(SamplingError, match=r"walk2: 2 of 2 samples hold NaN or inf positions"):
        Sampler(model).sample(_scene(), samples=2)


# -- large scenes ----------------------------------------------------------------------------------


def test_the_memory_bound_at_300_agents():
    """300 agents run with up to 46 samples at edge width 32 (the bundled models), 20 at 128, under 4 GiB."""
    bound = DEFAULT_MAX_MEMORY_GIB * 2**30
    assert sampling_memory_bytes(300, 46, 32) <= bound < sampling_memory_bytes(300, 47, 32)
    assert sampling_memory_bytes(300, 20, 128) <= bound < sampling_memory_bytes(300, 21, 128)
    assert sampling_memory_bytes(300, 20, 128) == 20 * 300**2 * (14 * 128 + 100 + 24 * 20)
    default = inspect.signature(sample_command).parameters["max_memory_gib"].default
    assert default == DEFAULT_MAX_MEMORY_GIB, "gftd sample's --max-memory-gib default is the API's"


def test_300_agents_pass_the_check_on_the_bundled_model_and_run_on_a_tiny_one(tiny_checkpoint):
    Sampler("eth", Reconstruction())._check_memory(_scene(300), 46)  # 3.96 GiB estimated: allowed
    with pytest.raises(ResourceError, match="lower --samples to 46 or less"):
        Sampler("eth", Reconstruction())._check_memory(_scene(300), 47)
    result = Sampler(tiny_checkpoint, Reconstruction(), steps=3).sample(_scene(300), samples=2)
    assert result.futures.shape == (2, 300, 12, 2) and np.isfinite(result.futures).all()


def test_the_memory_estimate_reads_the_edge_width():
    """The bundled model (``edge_hidden = 32``) estimated with edges as wide as its nodes (128) fits fewer samples."""
    sampler = Sampler("eth", Reconstruction())
    denoiser = sampler.model.denoiser
    assert denoiser.params.edge_width == 32
    denoiser.params = denoiser.params.model_copy(update={"edge_hidden": None})
    sampler._check_memory(_scene(300), 20)  # 3.98 GiB at width 128, 1.72 GiB at 32
    with pytest.raises(ResourceError, match="lower --samples to 20 or less"):
        sampler._check_memory(_scene(300), 21)


def test_max_memory_gib_moves_the_bound(tiny_checkpoint, tmp_path, capsys):
    """40 agents x 2 samples on the tiny model need ~2.5 MB: refused under 0.001 GiB, run under 0.01 GiB."""
    scene = _scene_file(tmp_path, 40)
    need = sampling_memory_bytes(40, 2, 16) / 2**30
    assert 0.001 < need < 0.01
    base = _sample(tiny_checkpoint, tmp_path / "o.json", scene, "--samples", "2", "--steps", "2", "--set", "x0_clip=5")
    code, _, err = run_cli([*base, "--max-memory-gib", "0.001"], capsys)
    assert code == 2 and "above the 0.001 GiB bound; lower --samples to 0" not in err
    assert re.match(r"error: walk40\.json: 40 agents x 2 samples need an estimated 0\.0024 GiB .*split the scene", err)
    code, _, err = run_cli([*base, "--max-memory-gib", "0.01"], capsys)
    assert code == 0, err
    assert Sampler(tiny_checkpoint, max_memory_gib=None).max_memory_gib is None  # None: no bound


# -- training killed mid-epoch ---------------------------------------------------------------------

EPOCHS = 8


def _training_setup(tmp_path: Path) -> tuple[Path, Path]:
    """A data root whose epochs take a few tenths of a second with the tiny model, and the config."""
    root = tmp_path / "eth_ucy"
    for seed, part in enumerate(["train", "val", "test"]):
        folder = root / "eth" / part
        folder.mkdir(parents=True)
        big = part == "train"
        write_synthetic_scene(folder / f"{part}.txt", agents=16 if big else 3, frames=300 if big else 40, seed=seed)
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_CONFIG)
    return root, config


def _train_cmd(root: Path, config: Path, out: Path, *extra: str) -> list[str]:
    args = ["--config", str(config), "--data-root", str(root), "--out", str(out), "--epochs", str(EPOCHS)]
    return [sys.executable, "-m", "gftd_core.cli.app", "train", *args, "--no-progress", *extra]


def _saved_epoch(folder: Path) -> tuple[int, float]:
    """Epoch in ``folder/train.json`` and the seconds its last epoch took; (0, 0) while absent or mid-swap."""
    try:
        info = json.loads((folder / "train.json").read_text())
    except (OSError, ValueError):
        return 0, 0.0
    return int(info["epoch"]), float(info["history"][-1]["seconds"])


def _check_checkpoint(folder: Path, with_train_state: bool) -> dict:
    """Loads with :func:`load_model`, and every safetensors file matches the sha256 in its JSON."""
    model, meta = load_model(folder, load_registries())
    read_tensors(folder / "model.safetensors", meta["files_sha256"]["model.safetensors"])
    assert model.pca.k == 4
    if not with_train_state:
        return meta
    info = read_json(folder / "train.json")
    read_tensors(folder / "train.safetensors", info["files_sha256"]["train.safetensors"])
    return info


def test_sigkill_mid_epoch_loses_at_most_one_epoch_and_resume_completes(tmp_path):
    """Kill ``gftd train`` after the first checkpoints, check them, resume: exactly the uninterrupted run."""
    root, config = _training_setup(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.Popen(_train_cmd(root, config, out), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    seen, seconds = 0, 0.0
    while seen < 2:
        assert proc.poll() is None, f"training ended before it could be killed: {proc.stderr.read().decode()}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.01)
        seen, seconds = _saved_epoch(out / "last")
    time.sleep(0.4 * seconds)  # into the next epoch
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()

    last = recover(out / "last")
    recover(out / "best")
    info = _check_checkpoint(last, with_train_state=True)
    _check_checkpoint(out / "best", with_train_state=False)
    saved = int(info["epoch"])
    logged = [int(m) for m in re.findall(r"^\S+ \S+ epoch=(\d+) ", (out / "train.log").read_text(), re.M)]
    assert saved < EPOCHS, "killed before the end"
    assert saved >= seen and saved >= max(logged), "an epoch reported done is missing from last/"
    assert saved <= max(logged) + 1, "last/ is saved before the epoch is logged, never more than one ahead"
    assert [r["epoch"] for r in info["history"]] == list(range(1, saved + 1))

    resumed = subprocess.run(_train_cmd(root, config, out, "--resume"), env=ENV, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resumed at epoch {saved}" in (out / "train.log").read_text()
    final = _check_checkpoint(out / "last", with_train_state=True)
    assert final["epoch"] == EPOCHS and [r["epoch"] for r in final["history"]] == list(range(1, EPOCHS + 1))
    assert final["history"][:saved] == info["history"], "the epochs before the kill are kept as they were"

    # the resumed run ends exactly where an uninterrupted one does (same seed, same thread count)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        regs = load_registries()
        cfg = load_config(config, [], epochs=EPOCHS, data_root=str(root))
        source = regs.dataset.create(cfg.dataset, root=cfg.data_root, split=cfg.split)
        Trainer(cfg, source.windows("train"), source.windows("val"), regs, tmp_path / "straight").fit()
    finally:
        torch.set_num_threads(threads)
    a = read_tensors(out / "last" / "train.safetensors")
    b = read_tensors(tmp_path / "straight" / "last" / "train.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a if k != "rng.torch")


def test_a_crash_while_writing_a_checkpoint_keeps_the_old_one(tmp_path, monkeypatch):
    """``write_checkpoint`` fails before its swap: the folder still holds the old checkpoint, whole."""
    folder = tmp_path / "ck"
    write_checkpoint(folder, {"w.safetensors": {"w": torch.ones(3)}, "meta.json": {"v": 1}})

    def fail(fd: int) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OSError, match="disk full"):
        write_checkpoint(folder, {"w.safetensors": {"w": torch.zeros(3)}, "meta.json": {"v": 2}})
    meta = read_json(folder / "meta.json")
    assert meta["v"] == 1 and torch.equal(
        read_tensors(folder / "w.safetensors", meta["files_sha256"]["w.safetensors"])["w"], torch.ones(3)
    )


def test_a_crash_between_the_renames_is_recovered_on_resume(tiny_checkpoint, tmp_path):
    """Killed after ``last/`` and ``best/`` were moved aside but before the new ones arrived."""
    out = tmp_path / "run"
    shutil.copytree(tiny_checkpoint.parent, out)
    for name in ("last", "best"):
        (out / name).rename(out / f".{name}.old-12345")
    regs = load_registries()
    root = tiny_checkpoint.parents[1] / "eth_ucy"
    # the run's own settings (tests/conftest.py), one epoch more: resume refuses another configuration
    cfg = load_config(tiny_checkpoint.parents[1] / "tiny.toml", ["epochs=21", "lr=0.01"], data_root=str(root))
    source = regs.dataset.create(cfg.dataset, root=cfg.data_root, split=cfg.split)
    trainer = Trainer(cfg, source.windows("train"), source.windows("val"), regs, out)
    assert trainer.resume() and trainer.state.epoch == 20
    assert (out / "best" / "model.json").exists() and (out / "last" / "train.json").exists()
    _check_checkpoint(out / "best", with_train_state=False)
