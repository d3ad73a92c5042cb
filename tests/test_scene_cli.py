"""``gftd scene demo`` and ``gftd scene from-sgan``: JSON scenes on stdout that load back as the same scene."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
from conftest import run_cli, write_synthetic_scene
from typer.testing import CliRunner

from gftd_core.cli.app import app
from gftd_core.data.scene import Scene, load_scene, scene_from_sgan

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))


def _same(a: Scene, b: Scene) -> None:
    assert a.agent_ids.tolist() == b.agent_ids.tolist() and a.goals == b.goals
    assert np.array_equal(a.mask, b.mask) and np.array_equal(a.history[a.mask], b.history[b.mask])


def _written(args: list[str], path: Path) -> Scene:
    """Run ``gftd ARGS`` and load what it printed, as a shell redirect into ``path`` would."""
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    path.write_text(result.stdout)
    return load_scene(path)


def test_demo_prints_the_bundled_scene(tmp_path):
    scene = _written(["scene", "demo"], tmp_path / "my_scene.json")
    _same(scene, load_scene(DEMO))
    assert json.loads((tmp_path / "my_scene.json").read_text()) == json.loads(DEMO.read_text())


def test_from_sgan_writes_the_scene_at_the_frame(tmp_path):
    text = tmp_path / "frames.txt"
    write_synthetic_scene(text, agents=4)
    rows = text.read_text().splitlines(keepends=True)
    text.write_text("".join(r for r in rows if not r.startswith("150.0\t2.0\t")))  # agent 2 missed frame 150
    scene = _written(["scene", "from-sgan", str(text), "--frame", "200"], tmp_path / "my_scene.json")
    original = scene_from_sgan(text, 200)
    _same(scene, original)
    assert not original.mask.all(), "a missing frame survives as null"


def test_from_sgan_errors_are_one_line(tmp_path, capsys):
    text = tmp_path / "frames.txt"
    write_synthetic_scene(text)
    for args, message in [
        ([str(tmp_path / "none.txt")], "none.txt: no such file"),
        ([str(text), "--frame", "205"], "frame 205 does not occur in the file"),
    ]:
        code, out, err = run_cli(["scene", "from-sgan", *args], capsys)
        assert code == 2 and not out
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
