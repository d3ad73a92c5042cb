"""Signed distances to circles and polygons: values, sign, gradients."""

from __future__ import annotations

import math

import pytest
import torch

pytest.importorskip("gftd_keepout", reason="pip install -e plugins/gftd-keepout")

from gftd_keepout.geometry import circle_distance, inside_polygon, polygon_distance, segment_distance

SQUARE = torch.tensor([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])


def test_circle_distance_is_signed():
    points = torch.tensor([[2.0, 0.0], [0.0, 0.0], [0.0, -0.5]])
    d = circle_distance(points, torch.zeros(2), 1.0)
    assert torch.allclose(d, torch.tensor([1.0, -1.0, -0.5]), atol=1e-5)


def test_segment_distance_clamps_to_the_end_points():
    d = segment_distance(torch.tensor([[1.0, 1.0], [3.0, 0.0], [-1.0, -1.0]]), SQUARE[:1], SQUARE[1:2])
    assert torch.allclose(d[:, 0], torch.tensor([1.0, 1.0, math.sqrt(2)]), atol=1e-5)


@pytest.mark.parametrize("orientation", [1, -1], ids=["ccw", "cw"])
def test_polygon_distance_inside_outside_and_corners(orientation):
    vertices = SQUARE.flip(0) if orientation < 0 else SQUARE
    points = torch.tensor([[1.0, 1.0], [1.5, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 0.0]])
    d = polygon_distance(points, vertices)
    assert torch.allclose(d, torch.tensor([-1.0, -0.5, 1.0, math.sqrt(2), 0.0]), atol=1e-5)


def test_inside_rule_handles_horizontal_edges_and_vertex_heights():
    points = torch.tensor([[1.0, 0.0], [1.0, 2.0], [-1.0, 0.0], [1.0, 1e-4], [5.0, 1.0]])
    inside = inside_polygon(points, SQUARE)
    assert inside[3] and not inside[2] and not inside[4]


def test_polygon_distance_has_a_finite_unit_gradient():
    points = torch.tensor([[1.5, 1.0], [3.0, 3.0]], requires_grad=True)
    polygon_distance(points, SQUARE).sum().backward()
    assert torch.isfinite(points.grad).all()
    assert torch.allclose(points.grad.norm(dim=-1), torch.ones(2), atol=1e-5)
