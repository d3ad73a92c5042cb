"""User scenes for ``gftd sample`` (``docs/scene-format.md``): JSON and Social-GAN text."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import torch

from gftd_core.data.scene import Scene, load_scene, scene_from_json, scene_from_sgan
from gftd_core.host.errors import DataError


def _history(start: tuple[float, float], velocity: tuple[float, float]) -> list[list[float]]:
    return [[start[0] + velocity[0] * 0.4 * f, start[1] + velocity[1] * 0.4 * f] for f in range(8)]


def _write_json(tmp_path: Path, doc: object, name: str = "scene.json") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


# -- JSON ------------------------------------------------------------------------------------------


def test_json_scene_with_missing_frames_and_a_goal(tmp_path):
    """``null`` frames are masked (and zeroed in the batch); goals are read; the batch is one window."""
    first = _history((0.0, 0.0), (1.0, 0.0))
    first[2] = None
    doc = {
        "agents": [
            {"id": 7, "history": first, "goal": [6.0, 1.0]},
            {"id": 3, "history": _history((0, 2), (0, -1))},
        ]
    }
    scene = scene_from_json(_write_json(tmp_path, doc))
    assert scene.agent_ids.tolist() == [7, 3] and scene.frame == 0 and scene.goals == {7: (6.0, 1.0)}
    assert scene.mask[0].tolist() == [True, True, False] + [True] * 5 and scene.mask[1].all()
    batch = scene.to_batch()
    assert batch.history.shape == (1, 2, 8, 2) and batch.world.shape == (1, 2, 20, 2)
    assert batch.history[0, 0, 2].tolist() == [0.0, 0.0]
    assert torch.allclose(batch.origin[0], torch.tensor([[2.8, 0.0], [0.0, -0.8]]))
    assert torch.allclose(batch.angle[0], torch.tensor([0.0, -np.pi / 2]))
    goals, goal_mask = scene.goal_tensors()
    assert goals[0, 0].tolist() == [6.0, 1.0] and goal_mask.tolist() == [[True, False]]


GOOD = _history((0.0, 0.0), (1.0, 0.0))


@pytest.mark.parametrize(
    "doc,match",
    [
        ("{not json", "not a readable JSON scene"),
        ([], "an 'agents' list"),
        ({"agents": {"id": 1}}, "an 'agents' list"),
        ({"agents": [{"id": "a", "history": GOOD}]}, "integer 'id'"),
        ({"agents": [{"id": 1, "history": GOOD[:7]}]}, "expected 8 entries"),
        ({"agents": [{"id": 1, "history": [[0, 0, 0]] + GOOD[1:]}]}, r"history\[0\]: expected \[x, y\]"),
        ({"agents": [{"id": 1, "history": [["a", 0]] + GOOD[1:]}]}, r"history\[0\]: expected \[x, y\]"),
        ({"agents": [{"id": 1, "history": GOOD[:7] + [None]}]}, "no position at the current frame"),
        ({"agents": [{"id": 1, "history": [None] * 7 + [[0, 0]]}]}, "at least 2 are needed"),
        ({"agents": [{"id": 1, "history": GOOD}, {"id": 1, "history": GOOD}]}, "duplicate agent ids"),
        ({"agents": [{"id": 1, "history": GOOD, "goal": [1]}]}, r"goal: expected \[x, y\]"),
        ('{"agents": [{"id": 1, "history": [[NaN, 0]' + ", [0, 0]" * 6 + ", [1, 0]]}]}", "NaN or infinite"),
        ({"agents": []}, "no agent"),
    ],
)
def test_bad_json_scenes_are_one_line_errors(tmp_path, doc, match):
    """Each malformed scene names the file and the field, in one line."""
    path = _write_json(tmp_path, doc, "bad.json")
    with pytest.raises(DataError, match=match) as err:
        load_scene(path)
    assert "\n" not in str(err.value) and "bad.json" in str(err.value)


def test_goal_for_an_unknown_agent_names_the_agents(tmp_path):
    scene = scene_from_json(_write_json(tmp_path, {"agents": [{"id": 1, "history": GOOD}]}))
    scene.goals[9] = (1.0, 1.0)
    with pytest.raises(DataError, match=r"goal for agent 9.*agents: 1\)"):
        scene.goal_tensors()


def test_the_bundled_demo_scene_loads():
    """The demo scene of ``gftd sample``: 4 fully observed walkers, a goal for agent 1."""
    scene = load_scene(Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json")))
    assert scene.agent_ids.tolist() == [1, 2, 3, 4] and scene.mask.all() and 1 in scene.goals


# -- Social-GAN text -------------------------------------------------------------------------------


def _write_sgan(path: Path, tracks: dict[int, list[int]]) -> Path:
    """Agents walking along x at 1 m/s, agent ``a`` at y = a, at the listed frame ids."""
    rows = sorted((f, a, 0.04 * f, float(a)) for a, frames in tracks.items() for f in frames)
    path.write_text("".join(f"{f:.1f}\t{a:.1f}\t{x:.3f}\t{y:.3f}\n" for f, a, x, y in rows))
    return path


TRACKS = {
    1: list(range(0, 200, 10)),  # whole file: history and a full future at frame 70
    2: list(range(0, 200, 10)),
    3: list(range(0, 50, 10)),  # leaves before frame 70: ignored and reported
    4: [70, 80, 90],  # enters at frame 70: one observed frame, ignored and reported
    5: [30, 50, 70, 80, 90],  # frames 40 and 60 missing: masked
    6: [150, 160],  # never near frame 70: not mentioned
}


def test_sgan_scene_at_a_frame(tmp_path):
    """History = the 8 frames ending at ``frame``; absent and just-entered agents are ignored."""
    scene = scene_from_sgan(_write_sgan(tmp_path / "walk.txt", TRACKS), frame=70)
    assert scene.frame == 70 and scene.agent_ids.tolist() == [1, 2, 5]
    assert scene.ignored == [3, 4]
    assert scene.mask[2].tolist() == [False, False, False, True, False, True, False, True]
    assert np.allclose(scene.history[0, :, 0], 0.04 * np.arange(0, 80, 10))
    assert scene.future is None, "agent 5 has no full future: no ground truth is plotted"


def test_sgan_scene_defaults_to_the_last_frame_and_keeps_a_full_future(tmp_path):
    path = _write_sgan(tmp_path / "walk.txt", {1: list(range(0, 200, 10)), 2: list(range(0, 200, 10))})
    assert scene_from_sgan(path).frame == 190
    scene = load_scene(path, frame=70)
    assert scene.future is not None and scene.future.shape == (2, 12, 2)
    assert np.allclose(scene.future[0, :, 0], 0.04 * np.arange(80, 200, 10))


@pytest.mark.parametrize(
    "tracks,frame,match",
    [
        ({1: [0, 10, 20]}, 15, "frame 15 does not occur"),
        ({1: [0, 10], 2: [20]}, 20, "no agent at frame 20 has another observation"),
        ({1: [0]}, None, "two distinct frames"),
    ],
)
def test_bad_sgan_scenes_are_one_line_errors(tmp_path, tracks, frame, match):
    path = _write_sgan(tmp_path / "bad.txt", tracks)
    with pytest.raises(DataError, match=match) as err:
        load_scene(path, frame)
    assert "\n" not in str(err.value)


def test_scene_rejects_agents_without_a_current_position():
    """The Scene contract itself: the current frame is required for every agent."""
    mask = np.ones((1, 8), bool)
    mask[0, -1] = False
    with pytest.raises(DataError, match="agent 5 has no position at the current frame"):
        Scene("x", 0, np.array([5]), np.zeros((1, 8, 2)), mask)
