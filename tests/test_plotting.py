"""The one plot function: its convention, the guidance's drawings, the animations, and the draw contract."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli
from matplotlib.patches import Circle, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
from PIL import Image

from gftd_core.api import Sampler
from gftd_core.host.denoiser import SceneContext
from gftd_core.host.errors import ParameterError, PluginError
from gftd_core.host.guidance import FunctionTerm, Problem, TermParams
from gftd_core.host.loading import load_registries
from gftd_core.host.registry import Component, Provider, Registrar, Registry
from gftd_core.host.sampler import DenoisingTrace, GuidedSampler, SampleOutput, SamplerOptions
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.predict import animation
from gftd_core.predict.animation import animate, step_caption
from gftd_core.predict.plotting import PALETTE, PlotInput, agent_colours, heading_marker, plot_scene, scene_plot
from gftd_core.testing import check_conditioner, check_guidance_term
from gftd_core.testing.analytic import GaussianDenoiser
from gftd_guidance.repaint import Repaint, RepaintParams
from gftd_guidance.terms import Reconstruction

REGISTRIES = load_registries()
DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))
K, N, H, F = 5, 3, 8, 12
RED = "#d62728"


def _scene(frames: int = F, seed: int = 0, **changes) -> PlotInput:
    """Three agents walking along +x, 1 m apart, one missing early frames; random-walk futures and truth."""
    rng = np.random.default_rng(seed)
    history = np.stack([np.column_stack([np.arange(H) * 0.5 - 4, np.full(H, float(i))]) for i in range(N)])
    mask = np.ones((N, H), bool)
    mask[1, :3] = False
    futures = history[None, :, -1:] + np.cumsum(rng.normal([0.5, 0.0], 0.1, (K, N, frames, 2)), axis=2)
    fields = {"goals": {7: (2.0, 0.5)}, "truth": futures.mean(0), **changes}
    return PlotInput(history, mask, futures, np.array([7, 8, 9]), **fields)


def _frames(path: Path) -> int:
    """The frame count of a GIF (the file closed again)."""
    with Image.open(path) as image:
        return image.n_frames


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_plot_scene_writes_the_picture(tmp_path):
    path = plot_scene(tmp_path / "scene.png", _scene(title="tiny"))
    assert path == tmp_path / "scene.png" and path.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["scene.png"], "no temporary file is left"


def test_the_convention_history_samples_truth_scale_bar_and_title():
    scene = _scene(title="tiny", guidance=[Reconstruction()])
    ax = scene_plot(scene).axes
    convention = ["history (observed)", "now, heading", f"{K} samples (dark: agree)", "sample endpoints"]
    assert _legend(ax) == [*convention, "ground truth"]
    assert ax.get_title() == "tiny\nguidance: rec"
    assert any(isinstance(a, AnchoredSizeBar) for a in ax.artists), "a 1 m scale bar"
    colours = agent_colours(scene.agent_ids)
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    assert [line.get_color() for line in dashed] == list(colours.values()), "truth dashed in each agent's colour"
    assert np.allclose(dashed[0].get_xydata()[1:], scene.truth[0])


def test_no_ground_truth_no_dashed_line_and_no_legend_entry():
    ax = scene_plot(_scene(truth=None)).axes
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
    assert not _stars(scene_plot(_scene(guidance=[Reconstruction()])).axes), "a bare rec run shows no goal"
    for guidance in ([REGISTRIES.guidance.create("goal")], [REGISTRIES.conditioner.create("goalpin")]):
        scene = _scene(guidance=guidance)
        ax = scene_plot(scene).axes
        (stars,) = _stars(ax)
        assert np.allclose(stars.get_offsets(), [scene.goals[7]])
        assert any(label.startswith(f"goal ({guidance[0].name}") for label in _legend(ax))


def test_keepout_draws_its_obstacles():
    pytest.importorskip("gftd_keepout", reason="pip install -e plugins/gftd-keepout")
    obstacles = [{"center": [1.0, 0.5], "radius": 0.6}, {"points": [[-2, 3], [0, 3], [-1, 4]]}]
    term = REGISTRIES.guidance.create("keepout", obstacles=obstacles)
    ax = scene_plot(_scene(guidance=[Reconstruction(), term])).axes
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
        scene_plot(_scene(guidance=[BrokenDraw()]))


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
    path = animate(tmp_path / "scene.gif", _scene(frames, guidance=[REGISTRIES.guidance.create("goal")]))
    assert _frames(path) == frames + 1


@pytest.mark.skipif(animation.ffmpeg_path() is None, reason="no ffmpeg (pip install imageio-ffmpeg, in [dev])")
def test_an_mp4_animation_has_the_same_frames_as_the_gif(tmp_path):
    import imageio_ffmpeg

    frames = 4
    path = animate(tmp_path / "scene.mp4", _scene(frames))
    assert path.read_bytes()[4:8] == b"ftyp", "an MP4 container"
    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == frames + 1


def test_an_mp4_without_ffmpeg_is_refused_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(animation, "ffmpeg_path", lambda: None)
    with pytest.raises(ParameterError, match=r"--animate out\.mp4: an MP4 needs ffmpeg, and none was found"):
        animation.check_movie_path("--animate", Path("out.mp4"))
    with pytest.raises(ParameterError, match=r"animation .*scene\.mp4: an MP4 needs ffmpeg"):
        animate(tmp_path / "scene.mp4", _scene(2))
    assert not list(tmp_path.iterdir()), "nothing written"
    animation.check_movie_path("--animate", Path("out.gif"))  # a GIF needs no ffmpeg


# -- x̂0 over the reverse process -----------------------------------------------------------------


def _analytic(record: int) -> SampleOutput:
    """The analytic Gaussian denoiser (no decoder: latents are recorded) under a pull, 2 windows x 3 samples."""
    schedule = NoiseSchedule.named("linear", 20)
    denoiser = GaussianDenoiser(torch.zeros(4), torch.eye(4), schedule)
    context = SceneContext(torch.zeros(2, 3, 3, 6), torch.ones(2, 3, dtype=torch.bool))
    problem = Problem(agent_mask=torch.ones(2, 3, dtype=torch.bool))
    pull = FunctionTerm(lambda ctx: (ctx.x0 - 2.0).flatten(1).norm(dim=1), name="pull")
    sampler = GuidedSampler(denoiser, schedule, pull, options=SamplerOptions(record_x0=record, record_traces=True))
    return sampler.sample(context, problem, 3, generator=torch.Generator().manual_seed(0))


def test_recording_x0_changes_no_sampled_value():
    """The recorder reads what each step computed anyway and draws no noise: identical samples and losses."""
    plain, recorded = _analytic(0), _analytic(2)
    assert plain.denoising is None
    assert torch.equal(plain.z0, recorded.z0)
    assert all(torch.equal(plain.traces[k], recorded.traces[k]) for k in plain.traces)
    trace = recorded.denoising
    assert trace.worlds.shape == (21, 2, 2, 3, 4), "S + 1 frames x W windows x the first 2 samples"
    assert torch.equal(trace.worlds[-1], recorded.per_window(recorded.z0)[:, :2]), "the last frame is the sample"
    assert len(trace.timesteps) == len(trace.snr) == len(trace.losses) == 20
    assert trace.timesteps == sorted(trace.timesteps, reverse=True), "from pure noise to the last step"
    guided = [j for j, losses in enumerate(trace.losses) if losses]
    assert len(guided) == recorded.traces["pull"].shape[0] and trace.losses[guided[0]]["pull"].shape == (2, 2)
    assert float(trace.worlds[0].sub(2).abs().mean()) > float(trace.worlds[-1].sub(2).abs().mean())


def test_recording_x0_through_the_api_gives_the_same_samples_decoded_to_metres(tiny_checkpoint):
    guidance = "rec,goal"
    plain = Sampler(str(tiny_checkpoint), guidance).sample(DEMO, samples=3, seed=1)
    sampler = Sampler(str(tiny_checkpoint), guidance, options=SamplerOptions(record_x0=2))
    recorded = sampler.sample(DEMO, samples=3, seed=1)
    assert np.array_equal(plain.world, recorded.world)
    trace = recorded.output.denoising
    steps = sampler.predictor.sampler.schedule.steps
    assert trace.worlds.shape == (steps + 1, 1, 2, 4, 20, 2), "metres: (S + 1, W, R, N, 20, 2)"
    assert np.allclose(trace.worlds[-1, 0].numpy(), recorded.world[:2], atol=1e-5), "the last frame: the samples"


def test_the_denoising_animation_has_a_frame_per_step_and_the_guidance_in_its_title(tiny_checkpoint, tmp_path):
    result = Sampler(str(tiny_checkpoint), "rec,goal", options=SamplerOptions(record_x0=2)).sample(DEMO, 3, 0)
    trace = result.output.denoising
    path = result.animate_denoising(tmp_path / "x0.gif", title="demo")
    assert _frames(path) == trace.steps + 1
    guided = next(j for j, losses in enumerate(trace.losses) if losses)
    caption = step_caption(trace, guided)
    assert f"step {guided + 1}/{trace.steps}" in caption and "guided by rec" in caption and "goal" in caption
    assert step_caption(trace, trace.steps) == f"the samples after {trace.steps} steps"
    with pytest.raises(ParameterError, match="record_x0"):
        Sampler(str(tiny_checkpoint), "rec").sample(DEMO, 2, 0).animate_denoising(tmp_path / "no.gif")


def test_unguided_steps_say_so_in_the_caption():
    trace = DenoisingTrace(torch.zeros(2, 1, 1, 1, 20, 2), [999], [1e-4], [{}], ["goalpin"])
    assert step_caption(trace, 0).endswith("no guidance; then goalpin")


def test_gftd_sample_animate_denoising_writes_the_gif(tiny_checkpoint, tmp_path, capsys):
    gif = tmp_path / "sub" / "x0.gif"
    args = ["sample", "--checkpoint", str(tiny_checkpoint), "--samples", "2", "--no-progress"]
    code, out, err = run_cli([*args, "--out", str(tmp_path / "o.json"), "--animate-denoising", str(gif)], capsys)
    assert code == 0, err
    assert _frames(gif) >= 2
    code, _, err = run_cli([*args, "--out", str(tmp_path / "o.json"), "--animate-denoising", "x0.png"], capsys)
    assert code == 2 and "--animate-denoising x0.png: give a name ending in .gif or .mp4" in err
