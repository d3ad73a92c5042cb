"""Training through ``torch.compile`` (``compile = true``): one graph, the eager loss, a fallback that warns."""

from __future__ import annotations

import pytest
import torch
from conftest import make_trainer, run_cli
from torch._dynamo.utils import counters

from gftd_core.cli.train import COMPILE_NOTE
from gftd_core.data.batching import collate
from gftd_core.host import compiling as compiled
from gftd_core.model.checkpoint import read_json
from gftd_core.train.resume import RESUME_FREE
from gftd_core.train.trainer import Trainer

pytestmark = pytest.mark.usefixtures("fresh_dynamo")


def _steps(trainer: Trainer, count: int) -> list[float]:
    """Losses of the first ``count`` batches of epoch 0, on a fixed generator."""
    gen = torch.Generator().manual_seed(3)
    chunks = trainer.batches(0)[:count]
    return [trainer.train_step(collate([trainer.train[i] for i in c]), gen, 0.5) for c in chunks]


def test_compiled_training_is_one_graph_and_takes_the_eager_steps(tiny_config, synthetic_root, tmp_path, monkeypatch):
    """The GAT's training graph traces without a break, and its steps follow eager training to float rounding.

    Dynamo's ``eager`` backend runs the trace without inductor's C++ build (seconds, not a minute);
    ``benchmarks/train_speed.py --compile`` runs inductor itself.
    """
    monkeypatch.setattr(compiled, "BACKEND", "eager")
    eager = make_trainer(tiny_config, synthetic_root, tmp_path / "a")
    traced = make_trainer(tiny_config, synthetic_root, tmp_path / "b", "compile=true")
    assert isinstance(traced.step_loss, compiled.CompiledCall)
    want, got = _steps(eager, 3), _steps(traced, 3)
    assert not counters["graph_break"], dict(counters["graph_break"])
    assert counters["stats"]["unique_graphs"] >= 1 and traced.step_loss.failure is None
    assert len(set(want)) == 3  # three different batches and updates, so the comparison is not one value
    torch.testing.assert_close(torch.tensor(got), torch.tensor(want), rtol=1e-5, atol=1e-6)
    for name, p in eager.model.denoiser.named_parameters():
        torch.testing.assert_close(traced.model.denoiser.get_parameter(name), p, rtol=1e-4, atol=1e-5)


def test_a_failing_compiler_warns_once_and_training_continues_eager(tiny_config, synthetic_root, tmp_path, monkeypatch):
    def broken(graph, example_inputs):
        raise RuntimeError("no C++ compiler here")

    monkeypatch.setattr(compiled, "BACKEND", broken)
    eager = make_trainer(tiny_config, synthetic_root, tmp_path / "a")
    traced = make_trainer(tiny_config, synthetic_root, tmp_path / "b", "compile=true")
    with pytest.warns(RuntimeWarning, match="torch.compile of the training loss failed") as caught:
        got = _steps(traced, 2)
    assert len([w for w in caught if "torch.compile" in str(w.message)]) == 1
    assert "no C++ compiler here" in traced.step_loss.failure
    assert got == _steps(eager, 2)


def test_compile_may_change_on_resume():
    assert "compile" in RESUME_FREE


def test_gftd_train_compile_says_so_and_saves_the_setting(tiny_config, synthetic_root, tmp_path, monkeypatch, capsys):
    """``--compile`` reaches the configuration a checkpoint saves, and the run says why its first batches are slow."""
    monkeypatch.setattr(compiled, "BACKEND", "eager")
    out = tmp_path / "run"
    args = ["train", "--config", str(tiny_config), "--data-root", str(synthetic_root), "--epochs", "1"]
    code, _, err = run_cli([*args, "--out", str(out), "--no-progress", "--compile"], capsys)
    assert code == 0 and f"note: {COMPILE_NOTE}" in err
    assert read_json(out / "last" / "model.json")["config"]["compile"] is True
    code, _, err = run_cli([*args, "--out", str(tmp_path / "plain"), "--no-progress"], capsys)
    assert code == 0 and COMPILE_NOTE not in err
