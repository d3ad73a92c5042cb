"""Exact projection onto affine observation constraints (DDNM-style hard conditioning).

For a linear observation ``A z = target`` with some rows masked out, the
minimal-norm correction is ``z + A⁺ (target - A z)``; masked rows are zeroed
in both ``A`` and ``target`` so they impose nothing.
"""

from __future__ import annotations

import torch
from torch import Tensor


def project_affine(z: Tensor, operator: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """Project ``z (..., D)`` onto ``{z : A z = target}`` over the unmasked rows.

    ``operator``: ``(..., M, D)``; ``target``: ``(..., M)``; ``mask``: ``(..., M)``
    bool, ``True`` for rows that constrain. Leading dims broadcast.
    """
    if mask is not None:
        operator = operator * mask.unsqueeze(-1).to(operator.dtype)
        target = target * mask.to(target.dtype)
    residual = target - (operator @ z.unsqueeze(-1)).squeeze(-1)
    pinv = torch.linalg.pinv(operator)
    return z + (pinv @ residual.unsqueeze(-1)).squeeze(-1)
