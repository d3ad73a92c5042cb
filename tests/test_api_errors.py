"""Issue 23, round two: the Python API refuses bad arguments with the project's errors, guidance that
guides no step is warned about, resumed runs keep their learning-rate decay, eval outputs are atomic.

The one-line messages of most of these are also cases of ``tests/test_bad_inputs.py`` (and so rows of
``docs/reliability.md``); this file walks the public API more widely and checks behaviour a table row
cannot (warnings, training with more epochs, files left after a failed write).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import TINY_CONFIG, run_cli
from test_evaluation import Jitter, linear_window

import gftd_core.plugin as plugin
from gftd_core.api import Sampler
from gftd_core.data.scene import load_scene
from gftd_core.eval import evaluation
from gftd_core.eval.evaluation import evaluate, export_harness, save_predictions
from gftd_core.host.errors import DataError, GftdError, GftdWarning
from gftd_core.host.guidance import FunctionTerm
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer, lr_at
from gftd_guidance.terms import Goal, Reconstruction, Repeller

DEMO = Path(__file__).resolve().parents[1] / "gftd_core" / "assets" / "demo_scene.json"


def _bad_calls(ck: Path) -> dict[str, Callable[[], Any]]:
    """Calls on the public API with one bad argument each."""

    def sampler(**kw: Any) -> Sampler:
        return Sampler(ck, Reconstruction(), **kw)

    return {
        "Sampler(3)": lambda: Sampler(3),
        "Sampler(None)": lambda: Sampler(None),
        "Sampler('nope')": lambda: Sampler("nope"),
        "Sampler(guidance=3)": lambda: Sampler(ck, 3),
        "Sampler(guidance='bogus')": lambda: Sampler(ck, "bogus"),
        "Sampler(steps='5')": lambda: sampler(steps="5"),
        "Sampler(steps=0)": lambda: sampler(steps=0),
        "Sampler(options=3)": lambda: sampler(options=3),
        "Sampler(registries=3)": lambda: sampler(registries=3),
        "Sampler(max_memory_gib='a')": lambda: sampler(max_memory_gib="a"),
        "Sampler(agent_frame='x')": lambda: sampler(agent_frame="x"),
        "Sampler(selector='nope')": lambda: sampler(selector="nope"),
        "Sampler(selector=3)": lambda: sampler(selector=3),
        "Sampler(policy=3)": lambda: sampler(policy=3),
        "Sampler(policy='nope')": lambda: sampler(policy="nope"),
        "Sampler(conditioners=3)": lambda: sampler(conditioners=3),
        "Sampler(conditioners=[3])": lambda: sampler(conditioners=[3]),
        "Sampler(device='tpu')": lambda: sampler(device="tpu"),
        "from_policy(overrides=3)": lambda: Sampler.from_policy(ck, overrides=3),
        "from_policy(overrides=['x'])": lambda: Sampler.from_policy(ck, overrides=["x"]),
        "sample(samples=0)": lambda: sampler().sample(DEMO, samples=0),
        "sample(seed=-1)": lambda: sampler().sample(DEMO, samples=2, seed=-1),
        "sample(scene=None)": lambda: sampler().sample(None, samples=2),
        "sample(scene='missing.json')": lambda: sampler().sample("missing.json", samples=2),
        "sample(goals=3)": lambda: sampler().sample(DEMO, samples=2, goals=3),
        "sample(goals={99: (1, 1)})": lambda: sampler().sample(DEMO, samples=2, goals={99: (1.0, 1.0)}),
        "sample(goals={1: None})": lambda: sampler().sample(DEMO, samples=2, goals={1: None}),
        "sample(progress=3)": lambda: sampler().sample(DEMO, samples=2, progress=3),
        "Reconstruction() * 'a'": lambda: Reconstruction() * "a",
        "Reconstruction() * None": lambda: Reconstruction() * None,
        "Reconstruction() * [2]": lambda: Reconstruction() * [2],
        "Reconstruction() + 3": lambda: Reconstruction() + 3,
        "'x' + Reconstruction()": lambda: "x" + Reconstruction(),
        "Repeller(weight='a')": lambda: Repeller(weight="a"),
        "Goal(start=None)": lambda: Goal(start=None),
        "load_scene(3)": lambda: load_scene(3),
        "plugin.load_registries(plugins_dirs=3)": lambda: plugin.load_registries(plugins_dirs=3),
        "plugin.build_guidance(3)": lambda: plugin.build_guidance(3, load_registries()),
        "plugin.build_guidance('bogus')": lambda: plugin.build_guidance("bogus", load_registries()),
    }


def test_the_public_api_raises_only_the_projects_errors(tiny_checkpoint: Path) -> None:
    """Every bad call raises a GftdError with a one-line message, never a raw TypeError or ValueError."""
    raw = {}
    for name, call in _bad_calls(tiny_checkpoint).items():
        try:
            call()
        except GftdError as exc:
            assert "\n" not in str(exc) and str(exc), name
        except Exception as exc:  # noqa: BLE001 - what the walk looks for
            raw[name] = f"{type(exc).__name__}: {exc}"
        else:
            raw[name] = "accepted"
    assert not raw, raw


def test_sum_of_terms_starts_at_zero() -> None:
    """``sum(terms)`` works: ``0 + term`` is the term."""
    total = sum([Reconstruction(), Repeller()])
    assert [t.name for t in total.terms()] == ["rec", "rep"]


# -- guidance that guides no step ----------------------------------------------------------------------


def _idle(tiny_checkpoint: Path, guidance: Any, steps: int) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        Sampler(tiny_checkpoint, guidance, steps=steps)
    lines = [str(w.message) for w in caught if issubclass(w.category, GftdWarning)]
    return [line for line in lines if line.startswith("guidance ")]  # the few-step note: tests/test_few_steps.py


def test_a_window_between_the_steps_is_warned_about_by_name(tiny_checkpoint: Path) -> None:
    # the tiny model has 10 trained steps (progress t/9); at 3 steps none falls in [0.15, 0.3]
    lines = _idle(tiny_checkpoint, Reconstruction(start=0.3, stop=0.15) + Repeller(), 3)
    assert lines == [
        "guidance 'rec' guides none of the 3 sampling steps: none falls in its active window (start=0.3, stop=0.15); "
        "widen the window or take more --steps"
    ]
    assert _idle(tiny_checkpoint, Reconstruction(start=0.3, stop=0.15), 10) == []  # t = 2 (progress 0.22) does


def test_weight_zero_is_warned_about_and_ordinary_guidance_is_not(tiny_checkpoint: Path) -> None:
    assert _idle(tiny_checkpoint, 0 * Reconstruction(), 5) == ["guidance 'rec' has weight 0: it guides no step"]
    assert _idle(tiny_checkpoint, Reconstruction() + Repeller(), 5) == []
    assert _idle(tiny_checkpoint, "rec,gauss", 5) == []
    assert _idle(tiny_checkpoint, "rec", 2) == []  # no guided step at 2 (SNR floor, last step): not warned about


def _sample_warnings(tiny_checkpoint: Path, guidance: Any, goals: dict | None = None) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        Sampler(tiny_checkpoint, guidance, steps=5).sample(DEMO, samples=2, seed=0, goals=goals)
    return [str(w.message) for w in caught if "gradient path" in str(w.message)]


def test_a_term_without_a_gradient_path_is_warned_about_once(tiny_checkpoint: Path) -> None:
    flat = FunctionTerm(lambda ctx: ctx.world.detach().sum((1, 2, 3)), name="flat")
    lines = _sample_warnings(tiny_checkpoint, Reconstruction() + flat)
    assert lines == [
        "guidance 'flat' has no gradient path to the sample (its loss does not depend on ctx.x0, or detaches it): "
        "it guides nothing"
    ]
    assert _sample_warnings(tiny_checkpoint, "rec,rep,goal,gauss", goals={1: (2.0, 2.0)}) == []


def test_the_cli_prints_the_warning_in_one_line(tiny_checkpoint: Path, tmp_path: Path, capsys) -> None:
    args = ["sample", str(DEMO), "--checkpoint", str(tiny_checkpoint), "--samples", "2", "--no-progress"]
    args += ["--steps", "3", "--guidance", "rec:start=0.3:stop=0.15", "--out", str(tmp_path / "o.json")]
    code, out, err = run_cli(args, capsys)
    assert code == 0 and "wrote" in out
    lines = [line for line in err.splitlines() if line.startswith("warning: guidance ")]
    assert lines == [
        "warning: guidance 'rec' guides none of the 3 sampling steps: none falls in its active window "
        "(start=0.3, stop=0.15); widen the window or take more --steps"
    ], err


# -- resuming with more epochs --------------------------------------------------------------------------


def _trainer(root: Path, out: Path, tmp_path: Path, *overrides: str) -> Trainer:
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_CONFIG)
    regs = load_registries()
    cfg = load_config(config, list(overrides), data_root=str(root))
    src = regs.dataset.create("eth_ucy", root=cfg.data_root, split=cfg.split)
    return Trainer(cfg, src.windows("train"), src.windows("val"), regs, out)


def test_more_epochs_continue_at_the_final_learning_rate(synthetic_root: Path, tmp_path: Path) -> None:
    """A 2-epoch run resumed with 3 epochs keeps its 2-epoch cosine decay: epoch 3 trains at the final rate."""
    _trainer(synthetic_root, tmp_path / "run", tmp_path, "epochs=2").fit()
    longer = _trainer(synthetic_root, tmp_path / "run", tmp_path, "epochs=3")
    assert longer.resume() and longer.state.epoch == 2 and longer.lr_epochs == 2
    state = longer.fit()
    final = lr_at(longer.config, 1.0)
    assert math.isclose(final, longer.config.lr * longer.config.lr_final_fraction)
    assert [r["epoch"] for r in state.history] == [1, 2, 3]
    assert math.isclose(state.history[-1]["lr"], final) and math.isclose(longer.opt.param_groups[0]["lr"], final)
    again = _trainer(synthetic_root, tmp_path / "run", tmp_path, "epochs=3")
    assert again.resume() and again.lr_epochs == 2  # recorded in train.json


def test_the_cli_notes_the_extension(synthetic_root: Path, tmp_path: Path, capsys) -> None:
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_CONFIG)
    base = ["train", "--data-root", str(synthetic_root), "--out", str(tmp_path / "run"), "--no-progress"]
    base += ["--config", str(config)]
    assert run_cli([*base, "--set", "epochs=1"], capsys)[0] == 0
    code, _, err = run_cli([*base, "--resume", "--set", "epochs=2"], capsys)
    assert code == 0, err
    assert "note: the run's learning-rate decay spans 1 epochs; epochs 2 to 2 train at its final rate" in err


def test_a_run_records_its_data_root_and_is_readable_by_others(
    synthetic_root: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    """The root taken from GFTD_DATA_ROOT is saved with the run (not ``null``), and the weights are
    written with the umask's mode (0644 under 022), not safetensors' 0600."""
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_CONFIG)
    monkeypatch.setenv("GFTD_DATA_ROOT", str(synthetic_root))
    old = os.umask(0o022)
    try:
        args = ["train", "--config", str(config), "--out", str(tmp_path / "run"), "--no-progress", "--set", "epochs=1"]
        code, _, err = run_cli(args, capsys)
    finally:
        os.umask(old)
    assert code == 0, err
    saved = json.loads((tmp_path / "run" / "best" / "model.json").read_text())
    assert saved["config"]["data_root"] == str(synthetic_root.resolve())
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "run").glob("*/*.safetensors")}
    assert modes and set(modes.values()) == {0o644}, modes


# -- eval outputs ------------------------------------------------------------------------------------------


@pytest.fixture
def kept() -> evaluation.EvalResult:
    return evaluate(Jitter(), [linear_window(2, frame=120)], samples=3, keep_predictions=True)


def test_save_predictions_is_atomic(kept: evaluation.EvalResult, tmp_path: Path, monkeypatch) -> None:
    path = save_predictions(kept, tmp_path / "new" / "p.npz")  # a missing folder is created
    assert sorted(p.name for p in path.parent.iterdir()) == ["p.npz"]
    before = path.read_bytes()

    def full(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.raises(DataError, match=r"p\.npz: cannot write \(No space left on device\)"):
        save_predictions(kept, path)
    assert path.read_bytes() == before and sorted(p.name for p in path.parent.iterdir()) == ["p.npz"]


def test_export_harness_swaps_the_method_folder_whole(kept: evaluation.EvalResult, tmp_path: Path, monkeypatch):
    stale = tmp_path / "cv" / "old_scene" / "frame_000010"
    stale.mkdir(parents=True)
    (stale / "sample_099.txt").write_text("stale\n")
    base = export_harness(kept, tmp_path, "cv")
    assert sorted(p.name for p in base.iterdir()) == ["scene_a"]  # the previous export is gone, not merged
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cv"]  # no temporary folder left

    def failing(path: Path, *args: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(evaluation, "_write_rows", failing)
    with pytest.raises(DataError, match=r"cv: cannot write \(No space left on device\)"):
        export_harness(kept, tmp_path, "cv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cv"]
    assert (base / "scene_a" / "frame_000120" / "gt.txt").is_file()  # the previous export is intact


def test_options_are_still_accepted(tiny_checkpoint: Path) -> None:
    """The argument checks let the documented kinds through."""
    sampler = Sampler(tiny_checkpoint, Reconstruction(), options=SamplerOptions(), steps=5, conditioners=[])
    result = sampler.sample(str(DEMO), samples=2, goals={1: (1.0, 1.0)}, progress=lambda n: None)
    assert result.futures.shape[:2] == (2, 4)
