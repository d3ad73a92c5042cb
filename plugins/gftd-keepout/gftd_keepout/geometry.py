"""Differentiable signed distances to circles and polygons, negative inside.

Points are ``(..., 2)`` world metres; every function returns ``(...)``.
Gradients flow through the distances; which side of a polygon a point is on
is piecewise constant and computed without gradient.
"""

from __future__ import annotations

import torch
from torch import Tensor

TINY = 1e-12


def safe_norm(x: Tensor) -> Tensor:
    """‖x‖₂ over the last axis with a finite gradient at zero."""
    return torch.sqrt((x * x).sum(-1) + TINY)


def circle_distance(points: Tensor, center: Tensor, radius: float) -> Tensor:
    """d(p) = ‖p - c‖ - r."""
    return safe_norm(points - center) - radius


def segment_distance(points: Tensor, start: Tensor, end: Tensor) -> Tensor:
    """Distance from ``points`` ``(..., 2)`` to ``E`` segments a→b (``(E, 2)`` each): ``(..., E)``.

    d = ‖p - (a + s*(b - a))‖ with s* = clamp(((p - a)·(b - a)) / ‖b - a‖², 0, 1)
    (a zero-length segment is its point a).
    """
    p = points.unsqueeze(-2)
    edge = end - start
    s = (((p - start) * edge).sum(-1) / (edge * edge).sum(-1).clamp_min(TINY)).clamp(0, 1)
    return safe_norm(p - (start + s.unsqueeze(-1) * edge))


def inside_polygon(points: Tensor, vertices: Tensor) -> Tensor:
    """Even-odd rule: ``True`` where a ray from p towards +x crosses the boundary an odd number of times."""
    p = points.detach().unsqueeze(-2)
    a, b = vertices, vertices.roll(-1, dims=0)
    straddles = (a[:, 1] > p[..., 1]) != (b[:, 1] > p[..., 1])
    rise = torch.where(straddles, b[:, 1] - a[:, 1], torch.ones_like(a[:, 1]))
    crossing_x = a[:, 0] + (p[..., 1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / rise
    return (straddles & (p[..., 0] < crossing_x)).sum(-1) % 2 == 1


def polygon_distance(points: Tensor, vertices: Tensor) -> Tensor:
    """d(p) = ± min_e dist(p, e) over the edges e of the closed polygon ``vertices`` ``(V, 2)``, - inside."""
    nearest = segment_distance(points, vertices, vertices.roll(-1, dims=0)).min(-1).values
    return torch.where(inside_polygon(points, vertices), -nearest, nearest)
