"""PCA latent of normalised full trajectories (paper §III-E "Trajectory Latent Representation").

A full trajectory ``X^i`` (20 frames × 2, in the agent's own frame, see
:mod:`gftd_core.data.transforms`) is flattened frame-major to 40 numbers
``[x_0, y_0, x_1, y_1, ...]`` and mapped to ``k`` coefficients on the first
``k`` principal components of the training set. The coefficients are divided
by their per-component standard deviation so that the diffusion model sees a
latent of unit variance per dimension::

    z = ((X - mu) V^T) / s          X = (z * s) V + mu

``V`` ``(k, 40)`` are orthonormal components, ``mu`` ``(40,)`` the mean and
``s`` ``(k,)`` the coefficient standard deviations. Both maps are linear torch
ops, so guidance in metres back-propagates to the latent exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from gftd_core.data.transforms import heading_from_history, to_local
from gftd_core.data.windows import CURRENT, OBS_LEN, SEQ_LEN, Window
from gftd_core.host.errors import DataError

FLAT = SEQ_LEN * 2


def local_trajectories(windows: Sequence[Window], dtype: torch.dtype = torch.float64) -> Tensor:
    """All agents' full trajectories ``(M, 20, 2)`` in their own frames (heading from history)."""
    if not windows:
        return torch.zeros((0, SEQ_LEN, 2), dtype=dtype)
    world = torch.from_numpy(np.concatenate([w.traj for w in windows], axis=0)).to(dtype)
    angle = heading_from_history(world[:, :OBS_LEN])
    return to_local(world, world[:, CURRENT], angle)


class TrajectoryPCA:
    """Standardised PCA latent: :meth:`encode` ``(..., 20, 2) -> (..., k)``, :meth:`decode` back."""

    def __init__(self, mean: Tensor, components: Tensor, std: Tensor, explained: Tensor | None = None) -> None:
        if components.ndim != 2 or components.shape[1] != mean.shape[0] or std.shape != (components.shape[0],):
            raise DataError("PCA: mean (D,), components (k, D) and std (k,) do not fit together")
        self.mean = mean.to(torch.float64)
        self.components = components.to(torch.float64)
        self.std = std.to(torch.float64)
        self.explained = explained.to(torch.float64) if explained is not None else None

    def to(self, device: torch.device | str) -> TrajectoryPCA:
        """Move the PCA's tensors to ``device`` in place (float32 on MPS, which has no float64); returns ``self``."""
        device = torch.device(device)
        dtype = torch.float32 if device.type == "mps" else torch.float64
        self.mean, self.components, self.std = (x.to(device, dtype) for x in (self.mean, self.components, self.std))
        if self.explained is not None:
            self.explained = self.explained.to(device, dtype)
        return self

    @property
    def k(self) -> int:
        return int(self.components.shape[0])

    @property
    def frames(self) -> int:
        return int(self.mean.shape[0] // 2)

    @classmethod
    def fit(cls, local_trajs: Tensor, k: int) -> TrajectoryPCA:
        """Fit on ``(M, T, 2)`` normalised trajectories; keep ``k`` components."""
        flat = local_trajs.detach().to(torch.float64).reshape(local_trajs.shape[0], -1)
        count, dim = flat.shape
        if not 1 <= k <= dim:
            raise DataError(f"PCA: k must be between 1 and {dim}, got {k}")
        if count <= k:
            raise DataError(f"PCA: need more than k={k} trajectories to fit, got {count}")
        mean = flat.mean(dim=0)
        _, sing, vh = torch.linalg.svd(flat - mean, full_matrices=False)
        var = sing**2 / (count - 1)
        vh = _fix_signs(vh[:k])
        std = var[:k].sqrt().clamp_min(1e-12)
        return cls(mean, vh, std, var[:k] / var.sum())

    def _params(self, like: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        kw = {"dtype": like.dtype if like.is_floating_point() else torch.float64, "device": like.device}
        return self.mean.to(**kw), self.components.to(**kw), self.std.to(**kw)

    def encode(self, local: Tensor) -> Tensor:
        """``(..., T, 2)`` normalised trajectories -> ``(..., k)`` standardised latent."""
        mean, comps, std = self._params(local)
        flat = local.reshape(*local.shape[:-2], -1)
        return ((flat - mean) @ comps.T) / std

    def decode(self, latent: Tensor) -> Tensor:
        """``(..., k)`` standardised latent -> ``(..., T, 2)`` normalised trajectories."""
        mean, comps, std = self._params(latent)
        flat = (latent * std) @ comps + mean
        return flat.reshape(*latent.shape[:-1], self.frames, 2)

    def frame_operator(self, frames: Sequence[int]) -> tuple[Tensor, Tensor]:
        """Linear map latent -> selected frames: ``(A (2F, k), b (2F,))`` with ``x = A z + b``.

        Rows are frame-major ``[x_f0, y_f0, x_f1, ...]`` for ``f`` in ``frames``.
        """
        cols = torch.tensor([2 * f + c for f in frames for c in (0, 1)], dtype=torch.long, device=self.mean.device)
        matrix = (self.components[:, cols] * self.std[:, None]).T
        return matrix.clone(), self.mean[cols].clone()

    def history_operator(self) -> tuple[Tensor, Tensor]:
        """Latent -> observed frames 0..7: ``(A (16, k), b (16,))``, for RePaint/DDNM projection."""
        return self.frame_operator(range(OBS_LEN))

    def future_operator(self) -> tuple[Tensor, Tensor]:
        """Latent -> future frames 8..19: ``(A (24, k), b (24,))``."""
        return self.frame_operator(range(OBS_LEN, self.frames))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable description (for checkpoints)."""
        out: dict[str, Any] = {
            "k": self.k,
            "frames": self.frames,
            "mean": self.mean.tolist(),
            "components": self.components.tolist(),
            "std": self.std.tolist(),
        }
        if self.explained is not None:
            out["explained_variance_ratio"] = self.explained.tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrajectoryPCA:
        """Inverse of :meth:`to_dict`."""
        try:
            mean = torch.tensor(data["mean"], dtype=torch.float64)
            comps = torch.tensor(data["components"], dtype=torch.float64)
            std = torch.tensor(data["std"], dtype=torch.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"PCA: malformed description ({type(exc).__name__}: {exc})") from None
        explained = data.get("explained_variance_ratio")
        pca = cls(mean, comps, std, torch.tensor(explained, dtype=torch.float64) if explained else None)
        if "k" in data and int(data["k"]) != pca.k:
            raise DataError(f"PCA: description says k={data['k']} but holds {pca.k} components")
        return pca


def _fix_signs(components: Tensor) -> Tensor:
    """Make each component's largest-magnitude entry positive (deterministic signs)."""
    pivot = components.abs().argmax(dim=1)
    signs = torch.sign(components[torch.arange(components.shape[0]), pivot])
    return components * torch.where(signs == 0, torch.ones_like(signs), signs)[:, None]
