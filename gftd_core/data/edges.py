"""Edge features E^{ij} of the scene graph at the current frame (paper §IV "Data Representation").

For agents ``i`` (receiver) and ``j`` with current positions ``p`` and headings
``theta``, the 6-D feature is, in this order::

    [ d^{ij}, r^{ij}_x, r^{ij}_y, theta^{ij}, cos theta^{ij}, sin theta^{ij} ]

``d^{ij} = |p_j - p_i|``; ``r^{ij} = R(-theta_i) (p_j - p_i) / d^{ij}`` the unit
direction of ``j`` in ``i``'s frame (zero when ``d = 0``, so on the diagonal);
``theta^{ij} = wrap(theta_j - theta_i)`` in ``[-pi, pi)``. Padding rows and
columns (``agent_mask`` False) are zero.
"""

from __future__ import annotations

import torch
from torch import Tensor

from gftd_core.data.transforms import rotate, wrap_angle

EDGE_DIM = 6
EDGE_FEATURES = (
    "distance",
    "direction_x",
    "direction_y",
    "rel_heading",
    "cos_rel_heading",
    "sin_rel_heading",
)


def edge_features(origin: Tensor, angle: Tensor, agent_mask: Tensor | None = None) -> Tensor:
    """``(W, N, N, 6)`` edge features from current positions ``(W, N, 2)`` and headings ``(W, N)``.

    Entry ``[w, i, j]`` describes agent ``j`` as seen from agent ``i``.
    """
    rel = origin.unsqueeze(-3) - origin.unsqueeze(-2)  # [w, i, j] = p_j - p_i
    sq = (rel * rel).sum(dim=-1)
    positive = sq > 0
    dist = torch.where(positive, sq.clamp_min(torch.finfo(sq.dtype).tiny).sqrt(), torch.zeros_like(sq))
    unit = rel / torch.where(positive, dist, torch.ones_like(dist)).unsqueeze(-1)
    direction = rotate(unit, -angle.unsqueeze(-1).expand(dist.shape))
    rel_heading = wrap_angle(angle.unsqueeze(-2) - angle.unsqueeze(-1))  # theta_j - theta_i
    feats = torch.cat(
        (
            dist.unsqueeze(-1),
            direction,
            rel_heading.unsqueeze(-1),
            torch.cos(rel_heading).unsqueeze(-1),
            torch.sin(rel_heading).unsqueeze(-1),
        ),
        dim=-1,
    )
    if agent_mask is not None:
        pair = agent_mask.unsqueeze(-1) & agent_mask.unsqueeze(-2)
        feats = feats * pair.unsqueeze(-1).to(feats.dtype)
    return feats
