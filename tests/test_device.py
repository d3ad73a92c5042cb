"""Devices: ``--device`` / ``device=`` resolution, tensors made on the model's device, portable
generators, the distributed backend, threads; CPU against CUDA where a GPU exists.

Most of the device handling cannot do real work without a GPU, so the CPU tests run its code paths
three ways: the resolution logic with the availability checks patched; the ``meta`` device, which
has shapes but no data (a model moved there has every tensor there); and a *leak guard*: sampling
and training a CPU model while torch's default device is ``meta``, so that any tensor created
without an explicit ``device=`` lands on ``meta`` and the first operation mixing it with the model's
CPU tensors raises. The CUDA tests skip cleanly without CUDA and compare metrics within float
tolerance (the noise is drawn on the CPU either way, so the samples match up to rounding).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli, write_synthetic_scene

from gftd_core.api import Sampler
from gftd_core.data.scene import load_scene
from gftd_core.data.windows import load_file
from gftd_core.eval.evaluation import evaluate
from gftd_core.host import runtime
from gftd_core.host.errors import DeviceError
from gftd_core.host.loading import load_registries
from gftd_core.host.runtime import distributed_backend, generator_for, resolve_device
from gftd_core.host.sampler import AgentNoise
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.build import build_predictor
from gftd_core.train import trainer as trainer_module
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="needs a CUDA GPU")


@contextmanager
def leak_guard() -> Iterator[None]:
    """Torch's default device is ``meta`` inside: a tensor made without ``device=`` is caught."""
    torch.set_default_device("meta")
    try:
        yield
    finally:
        torch.set_default_device(None)


@pytest.fixture
def scene_file(tmp_path: Path) -> Path:
    path = tmp_path / "walk.txt"
    write_synthetic_scene(path, agents=4, frames=40, seed=5)
    return path


# -- resolution ------------------------------------------------------------------------------------


def _fake_machine(monkeypatch: pytest.MonkeyPatch, cuda: int = 0, mps: bool = False) -> None:
    monkeypatch.setattr(runtime, "_cuda_available", lambda: cuda > 0)
    monkeypatch.setattr(runtime, "_mps_available", lambda: mps)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: cuda)


def test_resolve_device_names_and_auto(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_device(None) == torch.device("cpu") == resolve_device("cpu") == resolve_device(" CPU ")
    _fake_machine(monkeypatch)
    assert resolve_device("auto") == torch.device("cpu")
    _fake_machine(monkeypatch, mps=True)
    assert resolve_device("auto") == torch.device("mps")
    _fake_machine(monkeypatch, cuda=2, mps=True)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    assert resolve_device(torch.device("cuda", 1)) == torch.device("cuda", 1)
    monkeypatch.setenv("LOCAL_RANK", "1")  # under torchrun a bare cuda is this process's GPU
    assert resolve_device("cuda") == torch.device("cuda", 1)


@pytest.mark.parametrize(
    "name,cuda,match",
    [
        ("cuda", 0, r"--device cuda: CUDA is not available on this machine \(torch .*\); use --device cpu"),
        ("cuda:3", 2, r"--device cuda:3: cuda:3 asked, this machine has 2 GPU\(s\)"),
        ("mps", 0, r"--device mps: Apple's MPS is not available"),
        ("tpu", 0, r"--device tpu: expected one of cpu, cuda, mps, auto \(or cuda:N\)"),
        ("xla", 0, r"--device xla: expected one of"),
    ],
)
def test_unavailable_devices_are_one_line_errors(monkeypatch, name, cuda, match) -> None:
    _fake_machine(monkeypatch, cuda=cuda)
    with pytest.raises(DeviceError, match=match) as info:
        resolve_device(name)
    assert "\n" not in str(info.value)


@pytest.mark.skipif(CUDA, reason="checks the error of a machine without CUDA")
@pytest.mark.parametrize("command", ["sample", "eval", "train"])
def test_cli_device_cuda_without_cuda_is_one_line_exit_2(command, tiny_checkpoint, tmp_path, capsys) -> None:
    extra = {
        "sample": ["--checkpoint", str(tiny_checkpoint), "--out", str(tmp_path / "o.json")],
        "eval": ["--method", "gftd", "--checkpoint", str(tiny_checkpoint)],
        "train": ["--out", str(tmp_path / "run")],
    }[command]
    code, _, err = run_cli([command, *extra, "--device", "cuda"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("error: --device cuda: CUDA is not available on this machine"), err


# -- generators, noise, backend ------------------------------------------------------------------


def test_generators_are_portable_and_seeded() -> None:
    gen = generator_for("meta", 7)
    assert gen.device == torch.device("cpu")
    assert generator_for("cpu", 7, portable=False).device == torch.device("cpu")
    a = torch.randn(5, generator=generator_for("cuda", 3))  # portable: no GPU needed for a CUDA model's seed
    assert torch.equal(a, torch.randn(5, generator=torch.Generator().manual_seed(3)))


def test_agent_noise_is_drawn_where_the_generator_is_and_moved_to_the_device() -> None:
    """The per-agent streams live with the caller's (CPU) generator: a model elsewhere gets the same noise."""
    here = AgentNoise(4, torch.Generator().manual_seed(1), torch.device("cpu")).draw(3, 2)
    moved = AgentNoise(4, torch.Generator().manual_seed(1), torch.device("meta"))
    assert moved.where == torch.device("cpu")
    got = moved.draw(3, 2)
    assert got.device.type == "meta" and got.shape == here.shape == (3, 4, 2)
    again = AgentNoise(4, torch.Generator().manual_seed(1), torch.device("cpu")).draw(3, 2)
    assert torch.equal(here, again)


def test_distributed_backend_follows_the_device_used(monkeypatch: pytest.MonkeyPatch) -> None:
    assert distributed_backend(torch.device("cpu")) == "gloo" == distributed_backend(None)
    assert distributed_backend("mps") == "gloo"
    assert distributed_backend(torch.device("cuda", 1)) == "nccl"
    seen: list[str] = []
    current: list[torch.device] = []
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setattr(trainer_module.dist, "is_initialized", lambda: False)
    monkeypatch.setattr(trainer_module.dist, "init_process_group", lambda backend: seen.append(backend))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # CUDA present, but the run is on the CPU
    monkeypatch.setattr(torch.cuda, "set_device", lambda d: current.append(torch.device(d)))
    assert trainer_module.setup_distributed(torch.device("cpu")) and seen == ["gloo"]
    assert trainer_module.setup_distributed() and seen == ["gloo", "gloo"]
    assert trainer_module.setup_distributed(torch.device("cuda", 1)) and seen[-1] == "nccl"
    assert current == [torch.device("cuda", 1)]


# -- the model's device ----------------------------------------------------------------------------


def test_a_model_moved_to_meta_has_every_tensor_there(tiny_checkpoint) -> None:
    model, _ = load_model(tiny_checkpoint, load_registries())
    assert model.device == torch.device("cpu")
    model.to("meta")
    assert model.device.type == "meta"
    assert all(p.device.type == "meta" for p in model.denoiser.parameters())
    assert all(b.device.type == "meta" for b in model.denoiser.buffers())
    assert {t.device.type for t in (model.pca.mean, model.pca.components, model.pca.std)} == {"meta"}
    assert model.schedule.betas.device.type == "cpu"  # read as 0-d values and floats, from any device
    assert model.schedule.to("meta").snr.device.type == "meta"  # what training indexes with device timesteps


@pytest.mark.parametrize(
    "guidance,extra",
    [
        ("rec,rep,goal", {}),
        ("gauss,repaint", {"select": "kmeans:candidates=5"}),
        ("rec", {"agent_frame": "fitted", "jacobian_snr": 1.0, "temperature": 0.5, "solo_temperature": 0.9}),
        ("gauss,goal", {"agent_frame": "curve", "missing": True}),  # a missing frame: that window's exact rows
    ],
)
def test_sampling_makes_every_tensor_on_the_models_device(tiny_checkpoint, scene_file, guidance, extra) -> None:
    """The leak guard over the whole predictor: terms, operators, selectors, frames, exact rows."""
    select, missing = extra.pop("select", None), extra.pop("missing", False)
    predictor = build_predictor(tiny_checkpoint, guidance, select=select, steps=4, device="cpu", **extra)
    scene = load_scene(scene_file)
    scene = dataclasses.replace(scene, goals={int(scene.agent_ids[0]): (1.0, 2.0)})
    if missing:
        mask = scene.mask.copy()
        mask[0, 2] = False
        scene = dataclasses.replace(scene, mask=mask)
    batch, (goals, goal_mask) = scene.to_batch(), scene.goal_tensors()
    _ = batch.edges  # the batch is the caller's, made before
    want, _ = predictor.sample(batch, 3, torch.Generator().manual_seed(0), goals, goal_mask)
    with leak_guard():
        got, out = predictor.sample(batch, 3, torch.Generator().manual_seed(0), goals, goal_mask)
    assert got.device.type == "cpu" and torch.equal(got, want)


def test_training_makes_every_tensor_on_the_models_device(tiny_config, synthetic_root, tmp_path) -> None:
    regs = load_registries()
    cfg = load_config(tiny_config, ["epochs=1"], data_root=str(synthetic_root))
    src = regs.dataset.create("eth_ucy", root=cfg.data_root, split=cfg.split)
    trainer = Trainer(cfg, src.windows("train"), src.windows("val"), regs, tmp_path / "run", device="cpu")
    chunk = trainer.batches(0)[0]
    from gftd_core.data.batching import collate

    batch = collate([trainer.train[i] for i in chunk])
    _ = batch.edges
    with leak_guard():
        loss = trainer.train_step(batch, torch.Generator().manual_seed(0), 0.0)
    assert math.isfinite(loss)


# -- CPU results unchanged -------------------------------------------------------------------------


def test_device_cpu_changes_nothing_on_the_cpu(tiny_checkpoint, scene_file) -> None:
    plain = Sampler(tiny_checkpoint, "rec,rep", steps=4).sample(scene_file, samples=3, seed=2)
    on_cpu = Sampler(tiny_checkpoint, "rec,rep", steps=4, device="cpu").sample(scene_file, samples=3, seed=2)
    auto = Sampler(tiny_checkpoint, "rec,rep", steps=4, device="auto" if not CUDA else "cpu")
    assert np.array_equal(plain.futures, on_cpu.futures)
    assert np.array_equal(plain.futures, auto.sample(scene_file, samples=3, seed=2).futures)
    assert plain.losses == on_cpu.losses


def test_training_on_device_cpu_matches_the_default(tiny_config, synthetic_root, tmp_path) -> None:
    regs = load_registries()
    cfg = load_config(tiny_config, ["epochs=1"], data_root=str(synthetic_root))
    src = regs.dataset.create("eth_ucy", root=cfg.data_root, split=cfg.split)
    runs = []
    for device in (None, "cpu"):
        trainer = Trainer(cfg, src.windows("train"), src.windows("val"), regs, tmp_path / str(device), device=device)
        runs.append(trainer.fit().history[-1]["train_loss"])
    assert runs[0] == runs[1]


# -- threads ---------------------------------------------------------------------------------------


def test_default_threads_do_not_oversubscribe(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runtime, "usable_cores", lambda: 8)
    monkeypatch.setattr(runtime, "_torch_default_threads", [4])
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert runtime.default_threads() == 4  # at most torch's own default (physical cores)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "4")
    assert runtime.default_threads() == 2  # the cores shared among torchrun's processes
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "16")
    assert runtime.default_threads() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert runtime.default_threads() == 3


def test_set_threads_applies_and_refuses_bad_counts() -> None:
    before = torch.get_num_threads()
    try:
        assert runtime.set_threads(1) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    with pytest.raises(Exception, match="--threads 0: expected a positive integer"):
        runtime.set_threads(0)


# -- CUDA against the CPU --------------------------------------------------------------------------


@needs_cuda
def test_cuda_samples_match_the_cpu_within_float_tolerance(tiny_checkpoint, scene_file) -> None:
    cpu = Sampler(tiny_checkpoint, "rec,rep,goal", steps=6).sample(scene_file, samples=5, seed=1)
    gpu = Sampler(tiny_checkpoint, "rec,rep,goal", steps=6, device="cuda").sample(scene_file, samples=5, seed=1)
    assert isinstance(gpu.futures, np.ndarray)
    np.testing.assert_allclose(gpu.futures, cpu.futures, rtol=1e-3, atol=1e-3)


@needs_cuda
def test_cuda_evaluation_metrics_match_the_cpu(tiny_checkpoint, scene_file) -> None:
    windows = load_file(scene_file)[:6]
    metrics = {}
    for device in ("cpu", "cuda"):
        predictor = build_predictor(tiny_checkpoint, "rec", steps=6, device=device)
        metrics[device] = evaluate(predictor, windows, samples=5, seed=0).metrics
    for key, value in metrics["cpu"].items():
        assert metrics["cuda"][key] == pytest.approx(value, rel=1e-3, abs=1e-4), key


@needs_cuda
def test_cuda_training_matches_the_cpu(tiny_config, synthetic_root, tmp_path) -> None:
    regs = load_registries()
    cfg = load_config(tiny_config, ["epochs=1"], data_root=str(synthetic_root))
    src = regs.dataset.create("eth_ucy", root=cfg.data_root, split=cfg.split)
    losses = {}
    for device in ("cpu", "cuda"):
        trainer = Trainer(cfg, src.windows("train"), src.windows("val"), regs, tmp_path / device, device=device)
        losses[device] = trainer.fit().history[-1]
    assert losses["cuda"]["train_loss"] == pytest.approx(losses["cpu"]["train_loss"], rel=1e-3)
    assert losses["cuda"]["val_loss"] == pytest.approx(losses["cpu"]["val_loss"], rel=1e-3)
