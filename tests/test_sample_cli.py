"""``gftd sample`` end to end on a tiny trained checkpoint, and its one-line errors (exit code 2).

Commands go through :func:`gftd_core.cli.app.main`, which turns user errors into
``error: ...`` and exit code 2; most run in-process (fast), one through
``python -m gftd_core.cli.app`` to check the real entry point.

``tiny_checkpoint`` is the session fixture of ``conftest.py``.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_cli, write_synthetic_scene

from gftd_core.cli.sample import parse_goal
from gftd_core.host.errors import ParameterError
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import build_guidance, merge_entry, parse_spec
from gftd_guidance.noise import GaussianLikelihood


def _sample_args(checkpoint: Path, out: Path, *extra: str) -> list[str]:
    """``sample`` on the tiny checkpoint, 3 samples, no progress bar, JSON to ``out``."""
    args = ["sample", "--checkpoint", str(checkpoint), "--samples", "3"]
    return [*args, "--no-progress", "--out", str(out), *extra]


# -- bad --guidance strings ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec,match",
    [
        ("rec,bogus", "unknown guidance 'bogus'; available: .*goal.*rec.*repaint"),
        (
            "rep:radious=0.4",
            "guidance 'rep': radious: Extra inputs are not permitted; valid parameters: .*radius",
        ),
        ("rep:radius=-1", "guidance 'rep': radius: Input should be greater than 0"),
        ("rec:weight=abc", "guidance 'rec': weight: Input should be a valid number"),
        ("gauss:noise_std=.inf", "guidance 'gauss': noise_std: Input should be a finite number"),
        ("rec,,rep", "empty entry"),
        ("rec,", "empty entry"),
        ("rep:radius", "'radius' must look like param=value"),
        ("rep:=3", "'=3' must look like param=value"),
        ("repaint:mix=2", "conditioner 'repaint': mix: Input should be less than or equal to 1"),
    ],
)
def test_bad_guidance_is_a_one_line_error(tiny_checkpoint, tmp_path, capsys, spec, match):
    """Unknown name or parameter, bad value, empty entry, malformed pair: one ``error:`` line, exit 2."""
    code, out, err = run_cli(_sample_args(tiny_checkpoint, tmp_path / "o.json", "--guidance", spec), capsys)
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert out == "" and re.search(match, err), err
    assert not (tmp_path / "o.json").exists()


def test_the_real_entry_point_exits_2_with_one_line(tiny_checkpoint, tmp_path):
    """``python -m gftd_core.cli.app`` (what the ``gftd`` script runs): no traceback, exit code 2."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "gftd_core.cli.app", *_sample_args(tiny_checkpoint, tmp_path / "o.json")]
    proc = subprocess.run([*cmd, "--guidance", "rec,nope"], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: unknown guidance 'nope'") and proc.stderr.count("\n") == 1


@pytest.mark.parametrize(
    "extra,match",
    [
        (["--goal", "1:3"], "--goal '1:3' must look like AGENT:X,Y"),
        (["--goal", "9:1,1", "--guidance", "rec,goal"], "goal for agent 9, which is not in the scene"),
        (["--guidance", "rec,goal"], "goal guidance needs goals"),
        (["--checkpoint", "nowhere"], "checkpoint 'nowhere' is neither a folder nor a bundled model"),
        (["--select", "medoids"], "unknown selector 'medoids'"),
        (["--select", "kmeans:candidates=2"], "selector: 3 samples asked of 2 candidates"),
    ],
)
def test_other_user_errors_are_one_line(tiny_checkpoint, tmp_path, capsys, sgan_scene, extra, match):
    """Bad goals, goal guidance with no goal, unknown checkpoint: one line, exit 2."""
    code, _, err = run_cli([*_sample_args(tiny_checkpoint, tmp_path / "o.json", str(sgan_scene)), *extra], capsys)
    assert code == 2 and err.count("\n") <= 2 and match in err.splitlines()[-1], err


# -- end to end ------------------------------------------------------------------------------------


def _check_output(path: Path, agents: list[int], samples: int = 3, png: Path | None = None) -> dict:
    """The JSON written by ``gftd sample``: per agent the history and K futures of 12 points; the PNG
    only where ``--plot`` asked for one (``png``)."""
    doc = json.loads(path.read_text())
    assert doc["samples"] == samples
    assert [a["id"] for a in doc["agents"]] == agents
    for agent in doc["agents"]:
        assert len(agent["history"]) == 8 and agent["history"][-1] is not None
        assert len(agent["futures"]) == samples
        assert all(len(f) == 12 and all(len(p) == 2 for p in f) for f in agent["futures"])
    if png is None:
        assert not path.with_suffix(".png").exists(), "no picture is drawn unless --plot asks"
    else:
        assert png.stat().st_size > 10_000
    return doc


def test_sample_the_bundled_demo_scene(tiny_checkpoint, tmp_path, capsys):
    """No scene argument: the demo scene; JSON with per-term losses per sample, and the PNG."""
    out = tmp_path / "demo.json"
    png = tmp_path / "demo.png"
    args = _sample_args(tiny_checkpoint, out, "--guidance", "rec,rep:radius=0.4:weight=0.2", "--plot", str(png))
    code, stdout, _ = run_cli(args, capsys)
    assert code == 0 and "wrote" in stdout and str(png) in stdout
    line = r"; history error \d+\.\d{3} m; final losses rec=[-\d.]+, rep=[-\d.]+; endpoint spread 1: "
    assert re.search(line, stdout), stdout
    doc = _check_output(out, [1, 2, 3, 4], png=png)
    assert sorted(doc["losses"]) == ["rec", "rep"] and all(len(v) == 3 for v in doc["losses"].values())
    assert doc["agents"][0]["goal"] == [3.5, 1.0]
    assert doc["scene"] == "demo_scene.json" and doc["ignored_agents"] == []


def test_sample_with_a_selector_returns_k_means_of_the_candidates(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "modes.json"
    code, _, err = run_cli(_sample_args(tiny_checkpoint, out, "--select", "kmeans:candidates=7"), capsys)
    assert code == 0, err
    doc = _check_output(out, [1, 2, 3, 4])
    assert doc["candidates"] == 7 and all(len(v) == 7 for v in doc["losses"].values())


@pytest.fixture
def sgan_scene(tmp_path: Path) -> Path:
    """A Social-GAN text scene: agents 1-4 for 40 frames, agent 2 gone before the last frame."""
    path = tmp_path / "walk.txt"
    write_synthetic_scene(path, agents=4, frames=40, seed=3)
    lines = [
        line
        for line in path.read_text().splitlines()
        if not (line.split()[1] == "2.0" and float(line.split()[0]) > 350)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_sample_a_social_gan_text_scene_reports_absent_agents(tiny_checkpoint, tmp_path, capsys, sgan_scene):
    out = tmp_path / "walk.json"
    code, _, err = run_cli(
        [*_sample_args(tiny_checkpoint, out, str(sgan_scene)), "--plot", str(tmp_path / "walk.png")], capsys
    )
    assert code == 0
    assert "ignored agents (absent at frame 390, or seen only there): [2]" in err
    doc = _check_output(out, [1, 3, 4], png=tmp_path / "walk.png")
    assert doc["frame"] == 390 and doc["ignored_agents"] == [2]
    assert list(doc["losses"]) == ["gauss"]  # the default policy's guidance


def test_sample_a_json_scene_with_goal_and_noise_std(tiny_checkpoint, tmp_path, capsys):
    """``--goal`` sets a goal (in the JSON output, with a goal loss); ``--noise-std`` adds ``gauss``."""
    scene = tmp_path / "two.json"
    walk = [[0.4 * f, 0.0] for f in range(8)]
    walk[3] = None
    scene.write_text(
        json.dumps(
            {
                "agents": [
                    {"id": 5, "history": walk},
                    {"id": 6, "history": [[0, 2 - 0.3 * f] for f in range(8)]},
                ]
            }
        )
    )
    out = tmp_path / "two.json.out.json"
    args = [
        *_sample_args(tiny_checkpoint, out, str(scene)),
        "--guidance",
        "rec,goal:weight=0.1",
        "--goal",
        "6:1.5,-2",
    ]
    code, _, err = run_cli([*args, "--noise-std", "0.1"], capsys)
    assert code == 0, err
    doc = _check_output(out, [5, 6])
    assert sorted(doc["losses"]) == ["gauss", "goal", "rec"]
    assert doc["agents"][1]["goal"] == [1.5, -2.0] and "goal" not in doc["agents"][0]
    assert doc["agents"][0]["history"][3] is None


def test_goal_without_a_goal_term_is_noted(tiny_checkpoint, tmp_path, capsys, sgan_scene):
    code, _, err = run_cli(
        [*_sample_args(tiny_checkpoint, tmp_path / "o.json", str(sgan_scene)), "--goal", "1:0,0"], capsys
    )
    assert code == 0 and "--goal has no effect without a goal term" in err


def test_goalpin_uses_the_goal_and_is_not_noted(tiny_checkpoint, tmp_path, capsys, sgan_scene):
    args = [*_sample_args(tiny_checkpoint, tmp_path / "o.json", str(sgan_scene)), "--goal", "1:0,0"]
    code, _, err = run_cli([*args, "--guidance", "rec,goalpin"], capsys)
    assert code == 0 and "no effect" not in err


def test_a_goal_beyond_reach_is_noted(tiny_checkpoint, tmp_path, capsys):
    """A goal further than goal:max_speed covers in the horizon is named, with where the agent is aimed."""
    scene = tmp_path / "far.json"
    scene.write_text(json.dumps({"agents": [{"id": 1, "history": [[0.4 * f, 0.0] for f in range(8)]}]}))
    args = [*_sample_args(tiny_checkpoint, tmp_path / "o.json", str(scene)), "--guidance", "rec,goal"]
    code, _, err = run_cli([*args, "--goal", "1:22.8,0"], capsys)
    assert code == 0, err
    assert "goal of agent 1 is 20.0 m away, beyond 14.4 m" in err and "goal:max_speed=3" in err
    code, _, err = run_cli([*args, "--goal", "1:5,0"], capsys)
    assert code == 0 and "beyond" not in err


# -- the pieces --------------------------------------------------------------------------------------


def test_noise_std_adds_or_sets_gauss_in_the_parsed_spec():
    assert merge_entry(parse_spec("rec"), "gauss", noise_std=0.1) == [("rec", {}), ("gauss", {"noise_std": 0.1})]
    merged = merge_entry(parse_spec("rec,gauss:floor=0.01"), "gauss", noise_std=0.2)
    assert merged == [("rec", {}), ("gauss", {"floor": 0.01, "noise_std": 0.2})]
    spec = merge_entry(parse_spec("rec,gauss:noise_std=0.5,repaint"), "gauss", noise_std=0.2)
    terms, conditioners = build_guidance(spec, load_registries())
    gauss = [t for t in terms if isinstance(t, GaussianLikelihood)]
    assert len(gauss) == 1 and gauss[0].noise_std == 0.2
    assert [c.name for c in conditioners] == ["repaint"]


def test_one_grammar_for_every_spec_option():
    with pytest.raises(ParameterError, match="--corrupt .*separated by ':'"):
        parse_spec("missing:ratio=0.5,seed=1", "--corrupt")
    assert parse_spec("missing:ratio=0.5:seed=1", "--corrupt") == [("missing", {"ratio": 0.5, "seed": 1})]


def test_parse_spec_reads_yaml_scalars():
    assert parse_spec("rec, rep:radius=0.4:weight=2 ,gauss:noise_std=null") == [
        ("rec", {}),
        ("rep", {"radius": 0.4, "weight": 2}),
        ("gauss", {"noise_std": None}),
    ]


def test_parse_goal():
    assert parse_goal("3:1.5,-2.0") == (3, (1.5, -2.0))
    for bad in ("3", "3:1", "a:1,2", "3:1,2,3"):
        with pytest.raises(ParameterError, match="AGENT:X,Y"):
            parse_goal(bad)


def test_policy_and_set_change_only_their_keys(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "p.json"
    args = [*_sample_args(tiny_checkpoint, out), "--policy", "paper", "--set", "guidance=rec,goal", "--goal", "1:0,0"]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    assert sorted(json.loads(out.read_text())["losses"]) == ["goal", "rec"]
    code, _, err = run_cli([*_sample_args(tiny_checkpoint, out), "--set", "temperature=-1"], capsys)
    assert code == 2 and err.startswith("error: --set: temperature") and err.count("\n") == 1, err
