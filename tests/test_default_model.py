"""Which bundled model a scene gets when none is named (issue 22): the model that never saw a benchmark
test recording, and the ``all`` model for every other scene."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import run_cli, write_synthetic_scene

from gftd_core.data.root import EVERY_SCENE, TEST_RECORDINGS, model_for
from gftd_core.model.checkpoint import bundled_names


@pytest.mark.parametrize(
    "scene, model",
    [
        ("data/zara1/test/crowds_zara01.txt", "zara1"),
        ("students003.txt", "univ"),
        ("biwi_eth.txt", "eth"),
        ("crowds_zara03.txt", EVERY_SCENE),  # in every split's train part: no benchmark holds it out
        ("my_scene.json", EVERY_SCENE),
    ],
)
def test_model_for_a_scene(scene: str, model: str) -> None:
    assert model_for(scene) == model


def test_every_default_is_bundled() -> None:
    assert {*TEST_RECORDINGS.values(), EVERY_SCENE} <= set(bundled_names())


def test_sample_without_checkpoint_says_which_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene, out = tmp_path / "site.txt", tmp_path / "out.json"
    write_synthetic_scene(scene, agents=2)
    code, _, err = run_cli(
        ["sample", str(scene), "--samples", "2", "--steps", "2", "--no-progress", "--out", str(out)], capsys
    )
    assert code == 0, err
    assert "model: all" in err
    assert json.loads(out.read_text())["samples"]
