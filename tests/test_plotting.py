"""The one plot function: its convention, the guidance's drawings, the animation, and the draw contract."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.patches import Circle, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
from PIL import Image

from gftd_core.host.errors import PluginError
from gftd_core.host.guidance import TermParams
from gftd_core.host.loading import load_registries
from gftd_core.host.registry import Component, Provider, Registrar, Registry
from gftd_core.predict.animation import animate
from gftd_core.predict.plotting import PALETTE, agent_colours, heading_marker, plot_scene, scene_plot
from gftd_core.testing import check_conditioner, check_guidance_term
from gftd_guidance.repaint import Repaint, RepaintParams
from gftd_guidance.terms import Reconstruction

REGISTRIES = load_registries()
K, N, H, F = 5, 3, 8, 12
RED = "#d62728"


def _scene(frames: int = F, seed: int = 0) -> dict:
    """Three agents walking along +x, 1 m apart, one missing early frames; random-walk futures and truth."""
    rng = np.random.default_rng(seed)
    history = np.stack([np.column_stack([np.arange(H) * 0.5 - 4, np.full(H, float(i))]) for i in range(N)])
    mask = np.ones((N, H), bool)
    mask[1, :3] = False
    futures = history[None, :, -1:] + np.cumsum(rng.normal([0.5, 0.0], 0.1, (K, N, frames, 2)), axis=2)
    return {
        "history": history,
        "mask": mask,
        "futures": futures,
        "agent_ids": np.array([7, 8, 9]),
        "goals": {7: (2.0, 0.5)},
        "truth": futures.mean(0),
    }


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_plot_scene_writes_the_picture(tmp_path):
    path = plot_scene(tmp_path / "scene.png", **_scene(), title="tiny")
    assert path == tmp_path / "scene.png" and path.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["scene.png"], "no temporary file is left"


def test_the_convention_history_samples_truth_scale_bar_and_title():
    scene = _scene()
    ax = scene_plot(**scene, title="tiny", guidance=[Reconstruction()]).axes
    convention = ["history (observed)", "now, heading", f"{K} samples (dark: agree)", "sample endpoints"]
    assert _legend(ax) == [*convention, "ground truth"]
    assert ax.get_title() == "tiny\nguidance: rec"
    assert any(isinstance(a, AnchoredSizeBar) for a in ax.artists), "a 1 m scale bar"
    colours = agent_colours(scene["agent_ids"])
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    assert [line.get_color() for line in dashed] == list(colours.values()), "truth dashed in each agent's colour"
    assert np.allclose(dashed[0].get_xydata()[1:], scene["truth"][0])


def test_no_ground_truth_no_dashed_line_and_no_legend_entry():
    scene = {**_scene(), "truth": None}
    ax = scene_plot(**scene).axes
    assert not [line for line in ax.lines if line.get_linestyle() == "--"]
    assert "ground truth" not in _legend(ax)


def test_agent_colours_skip_red():
    colours = agent_colours(range(25))
    assert RED not in colours.values() and len(set(colours.values())) == len(PALETTE)


def test_the_heading_marker_points_along_the_last_step():
    assert heading_marker(np.array([[0.0, 0.0], [1.0, 0.0]])) == (3, 0, -90.0)  # a triangle pointing +x
    assert heading_marker(np.array([[0.0, 0.0], [0.0, 1.0]])) == (3, 0, 0.0)  # pointing +y
    assert heading_marker(np.array([[1.0, 1.0], [1.0, 1.0]])) == heading_marker(np.array([[1.0, 1.0]])) == "o"


def _stars(ax) -> list:
    return [c for c in ax.collections if c.get_label().startswith("goal")]


def test_goals_are_drawn_only_by_a_goal_term_or_goalpin():
    scene = _scene()
    assert not _stars(scene_plot(**scene, guidance=[Reconstruction()]).axes), "a bare rec run shows no goal"
    for guidance in ([REGISTRIES.guidance.create("goal")], [REGISTRIES.conditioner.create("goalpin")]):
        ax = scene_plot(**scene, guidance=guidance).axes
        (stars,) = _stars(ax)
        assert np.allclose(stars.get_offsets(), [scene["goals"][7]])
        assert any(label.startswith(f"goal ({guidance[0].name}") for label in _legend(ax))


def test_keepout_draws_its_obstacles():
    pytest.importorskip("gftd_keepout", reason="pip install -e plugins/gftd-keepout")
    obstacles = [{"center": [1.0, 0.5], "radius": 0.6}, {"points": [[-2, 3], [0, 3], [-1, 4]]}]
    term = REGISTRIES.guidance.create("keepout", obstacles=obstacles)
    ax = scene_plot(**_scene(), guidance=[Reconstruction(), term]).axes
    (circle,) = [p for p in ax.patches if isinstance(p, Circle)]
    (polygon,) = [p for p in ax.patches if isinstance(p, Polygon)]
    assert circle.center == (1.0, 0.5) and circle.radius == 0.6 and circle.get_hatch()
    assert np.allclose(polygon.get_xy()[:3], obstacles[1]["points"])
    assert "keep-out (keepout)" in _legend(ax)
    assert ax.get_ylim()[1] >= 4, "the plot's limits include the obstacles"


class BrokenDraw(Reconstruction):
    """L_rec, with a draw that raises."""

    def draw(self, ax, view):
        raise ValueError("no such colour")


def test_a_failing_draw_is_a_one_line_error_naming_the_term():
    with pytest.raises(PluginError, match="guidance 'rec': draw\\(ax, view\\) failed: ValueError: no such colour"):
        scene_plot(**_scene(), guidance=[BrokenDraw()])


def _component(registry: Registry, factory, params) -> Component:
    Registrar(registry, Provider("probe", "in-process", "local"))("probe", factory, params)
    return registry.get("probe")


def test_the_contract_kit_checks_a_term_draw():
    with pytest.raises(AssertionError, match=r"\(draws\): draw\(ax, view\) raised ValueError: no such colour"):
        check_guidance_term(_component(Registry("guidance"), BrokenDraw, TermParams))


class BrokenRepaint(Repaint):
    """RePaint, with a draw that raises."""

    def draw(self, ax, view):
        ax.plot(view.history[0, :, 0], view.history[0, :, 1], colour="red")  # not a matplotlib keyword


def test_the_conditioner_contract_checks_a_draw():
    with pytest.raises(AssertionError, match=r"conditioner 'probe'.*draw\(ax, view\) raised"):
        check_conditioner(_component(Registry("conditioner"), BrokenRepaint, RepaintParams))


def test_the_animation_has_one_frame_per_future_frame_after_the_history(tmp_path):
    frames = 4
    path = animate(tmp_path / "scene.gif", **_scene(frames), guidance=[REGISTRIES.guidance.create("goal")])
    assert Image.open(path).n_frames == frames + 1
