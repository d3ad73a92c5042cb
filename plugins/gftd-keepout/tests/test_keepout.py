"""The keepout term: zero outside, positive inside, pushes out, per row, validated, found by gftd."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
import torch

pytest.importorskip("gftd_keepout", reason="pip install -e plugins/gftd-keepout")

from gftd_core.plugin import (
    NoiseSchedule,
    ParameterError,
    Problem,
    StepContext,
    build_guidance,
    check_guidance_term,
    load_registries,
)

CIRCLE = {"center": [0.0, 0.0], "radius": 1.0}
SQUARE = {"points": [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]}
REGISTRY = load_registries().guidance


def _keepout(**params):
    return REGISTRY.create("keepout", **params)


def _ctx(positions: list[list[float]], agent_mask: list[bool] | None = None) -> StepContext:
    """One agent per row (or several, one position each) standing still for 1 observed + 4 future frames."""
    world = torch.tensor(positions).view(len(positions), -1, 1, 2).repeat(1, 1, 5, 1).requires_grad_(True)
    b, n = world.shape[:2]
    mask = torch.ones(b, n, dtype=torch.bool) if agent_mask is None else torch.tensor(agent_mask).view(b, n)
    problem = Problem(agent_mask=mask, decoder=lambda z, p: z, history_steps=1)
    sched = NoiseSchedule.named("cosine", 10)
    return StepContext(0, 0, 0.0, sched, world, world, world, problem, b, 1)


def test_registered_through_the_entry_point():
    comp = REGISTRY.get("keepout")
    assert comp.provider.distribution == "gftd-keepout" and comp.description


@pytest.mark.parametrize("shape", [CIRCLE, SQUARE], ids=["circle", "polygon"])
def test_zero_outside_positive_inside_and_in_the_margin(shape):
    term = _keepout(obstacles=[shape], margin=0.2)
    loss = term.loss(_ctx([[3.0, 0.0], [0.0, 0.5], [1.1, 0.0]])).detach()
    assert loss[0] == 0
    # inside: 4 future frames × (m - d)² / (2 s²) with d = -0.5 and the default tolerance s = 0.05 m
    # (the problem has no frame covariance, so the energy is the plain Gaussian one)
    assert float(loss[1]) == pytest.approx(4 * 0.7**2 / (2 * 0.05**2))
    # outside by 0.1 < margin
    assert float(loss[2]) == pytest.approx(4 * 0.1**2 / (2 * 0.05**2), rel=1e-4)


@pytest.mark.parametrize(
    "shape,point,outward",
    [(CIRCLE, [0.3, 0.4], [0.6, 0.8]), (SQUARE, [0.6, 0.1], [1.0, 0.0]), (SQUARE, [-0.2, -0.7], [0.0, -1.0])],
    ids=["circle", "square-right-edge", "square-bottom-edge"],
)
def test_the_gradient_pushes_out_through_the_nearest_boundary(shape, point, outward):
    ctx = _ctx([point])
    _keepout(obstacles=[shape]).loss(ctx).sum().backward()
    descent = -ctx.z_t.grad[0, 0, 1:].sum(0)
    assert torch.allclose(descent / descent.norm(), torch.tensor(outward), atol=1e-5)


def test_a_concave_polygon_leaves_its_notch_free():
    ell = {"points": [[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]]}
    loss = _keepout(obstacles=[ell], margin=0.0).loss(_ctx([[2.0, 2.0], [0.5, 2.0], [2.0, 0.5]]))
    assert loss[0] == 0 and loss[1] > 0 and loss[2] > 0


def test_rows_and_padded_agents_are_independent():
    ctx = _ctx([[3.0, 0.0, 0.2, 0.0], [0.2, 0.0, 3.0, 0.0]], agent_mask=[[True, False], [True, True]])
    loss = _keepout(obstacles=[CIRCLE]).loss(ctx)
    # row 0: its only real agent is outside (the padded one inside counts for nothing)
    assert loss[0] == 0 and loss[1] > 0
    loss.sum().backward()
    assert ctx.z_t.grad[0].abs().max() == 0 and ctx.z_t.grad[1, 0].abs().max() > 0


@pytest.mark.parametrize(
    "params,message",
    [
        ({}, "give obstacles"),
        ({"obstacles": [CIRCLE], "radius": 1}, "radius: Extra inputs are not permitted"),
        ({"obstacles": [{"center": [0, 0], "radius": 0}]}, "greater than 0"),
        ({"obstacles": [{"center": [0, 0]}]}, "radius: Field required"),
        ({"obstacles": [{"points": [[0, 0], [1, 1]]}]}, "at least 3 items"),
        ({"obstacles": [{"points": [[0, 0], [1, 1], [2, 2]]}]}, "zero area"),
        ({"obstacles": [CIRCLE], "margin": -0.1}, "greater than or equal to 0"),
    ],
    ids=["none", "unknown-param", "zero-radius", "no-radius", "two-points", "collinear", "negative-margin"],
)
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ParameterError, match=message):
        _keepout(**params)


def test_obstacles_from_a_file_through_the_cli_spec(tmp_path, monkeypatch):
    (tmp_path / "obstacles.json").write_text(json.dumps({"obstacles": [CIRCLE, SQUARE]}))
    (tmp_path / "more.yaml").write_text("obstacles:\n  - center: [5, 5]\n    radius: 0.5\n")
    monkeypatch.chdir(tmp_path)
    terms, _ = build_guidance("rec,keepout:file=obstacles.json:margin=0.1", load_registries())
    assert [t.name for t in terms] == ["rec", "keepout"]
    assert len(terms[1].obstacles) == 2 and terms[1].margin == 0.1
    assert len(_keepout(file="more.yaml", obstacles=[CIRCLE]).obstacles) == 2


@pytest.mark.parametrize(
    "content,message",
    [
        (None, "No such file"),
        ("obstacles: [", "line 1, column 13: expected the node content"),
        ('{"obstacles": [{"radius": 1}]}', "center"),
    ],
    ids=["missing", "not-yaml", "bad-obstacle"],
)
def test_bad_obstacle_files_name_the_file(tmp_path, content, message):
    path = tmp_path / "obstacles.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ParameterError, match=f"keepout file {path}.*{message}"):
        _keepout(file=str(path))


@pytest.mark.parametrize("params", [None, {"obstacles": [SQUARE], "margin": 0.5}], ids=["example", "square"])
def test_keepout_meets_the_guidance_contract(params):
    check_guidance_term(REGISTRY.get("keepout"), params)


def test_draw_adds_one_hatched_patch_per_obstacle_and_one_legend_entry():
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon

    ax = Figure().add_subplot()
    _keepout(obstacles=[CIRCLE, SQUARE]).draw(ax, SimpleNamespace())  # keepout reads nothing of the view
    assert [type(p) for p in ax.patches] == [Circle, Polygon] and all(p.get_hatch() for p in ax.patches)
    assert ax.get_legend_handles_labels()[1] == ["keep-out (keepout)"]


def test_a_walker_is_pushed_across_its_path_never_back_along_it():
    """Frames walking through a disc are pushed sideways only (the along-path part is dropped) and the energy is
    the plain one; the same frames standing still are pushed straight out (radially)."""
    xs = torch.arange(5, dtype=torch.float32) * 0.5 - 1.0  # along +x at 0.5 m a frame, 0.1 m beside the centre
    walk = torch.stack([xs, torch.full_like(xs, 0.1)], -1).view(1, 1, 5, 2).requires_grad_(True)
    problem = Problem(agent_mask=torch.ones(1, 1, dtype=torch.bool), decoder=lambda z, p: z, history_steps=1)
    ctx = StepContext(0, 0, 0.0, NoiseSchedule.named("cosine", 10), walk, walk, walk, problem, 1, 1)
    term = _keepout(obstacles=[CIRCLE], margin=0.2)
    loss = term.loss(ctx)
    depth = 0.2 + 1.0 - walk.detach()[0, 0, 1:].norm(dim=-1)
    assert float(loss[0]) == pytest.approx(float((depth.clamp_min(0) ** 2).sum() / (2 * 0.05**2)), rel=1e-5)
    loss.sum().backward()
    descent = -walk.grad[0, 0, 1:]
    assert torch.all(descent[:, 0].abs() < 1e-6) and torch.all(descent[:, 1] > 0)
    standing = _ctx([[0.5, 0.1]])
    term.loss(standing).sum().backward()
    push = -standing.z_t.grad[0, 0, 1:].sum(0)
    assert torch.allclose(push / push.norm(), torch.tensor([0.5, 0.1]) / torch.tensor([0.5, 0.1]).norm(), atol=1e-5)
