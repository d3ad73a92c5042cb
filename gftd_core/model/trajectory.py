"""A trained trajectory diffusion model: denoiser + PCA latent + schedule.

:class:`TrajectoryModel` is what a checkpoint loads into. It turns a padded
:class:`~gftd_core.data.batching.Batch` into the pieces the sampler needs
(paper §IV "Data Representation"): the per-agent normalised latent, the
denoiser context (edges E, mask) and a :class:`~gftd_core.host.guidance.Problem`
whose decoder maps latents back to world metres through the PCA and the
per-agent rotation and translation, differentiably, so guidance in metres reaches the latent.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from gftd_core.data.batching import Batch
from gftd_core.data.pca import TrajectoryPCA
from gftd_core.data.transforms import to_world
from gftd_core.data.windows import OBS_LEN
from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.host.guidance import AffineMap, Problem
from gftd_core.host.schedule import NoiseSchedule


@dataclass
class TrajectoryModel:
    """Everything needed to sample: denoiser, PCA, schedule."""

    denoiser: Denoiser
    pca: TrajectoryPCA
    schedule: NoiseSchedule

    def encode(self, batch: Batch) -> Tensor:
        """Ground-truth full trajectories -> standardised latent ``(W, N, k)`` (training)."""
        latent = self.pca.encode(batch.local_world()).float()
        return latent * batch.agent_mask.unsqueeze(-1)

    @property
    def device(self) -> torch.device:
        """Where the denoiser's weights are (the CPU for a denoiser without parameters)."""
        first = next(iter(self.denoiser.parameters()), None) if hasattr(self.denoiser, "parameters") else None
        return first.device if first is not None else torch.device("cpu")

    def to(self, device: torch.device | str) -> TrajectoryModel:
        """The model on ``device``, in place: the denoiser's weights and the PCA's tensors move; the
        schedule stays on the CPU (the sampler reads its values as 0-d tensors and floats, which combine
        with tensors on any device and never wait for one). Returns ``self``."""
        device = torch.device(device)
        if hasattr(self.denoiser, "to"):
            self.denoiser.to(device)
        self.pca.to(device)
        return self

    def batch_on_device(self, batch: Batch) -> Batch:
        """``batch`` with its tensors (and cached edge features) on the model's device."""
        from gftd_core.host.runtime import move_tensors

        return move_tensors(batch, self.device)

    @staticmethod
    def context(batch: Batch) -> SceneContext:
        return SceneContext(edges=batch.edges, mask=batch.agent_mask)

    def decode(self, latent: Tensor, problem: Problem) -> Tensor:
        """Latent ``(B, N, k)`` -> world metres ``(B, N, 20, 2)`` via PCA and the agent transforms."""
        local = self.pca.decode(latent)
        return to_world(local, problem.extras["origin"], problem.extras["angle"])

    def problem(
        self,
        batch: Batch,
        goals: Tensor | None = None,
        goal_mask: Tensor | None = None,
        noise_std: Tensor | None = None,
    ) -> Problem:
        """The inverse problem of one batch: observed history, masks, transforms, goals, the noise σ̂.

        ``extras["history_var"]`` (for ``gauss``) is the diagonal of :meth:`frame_covariance` over the
        history frames, per agent ``(W, N, H)``.
        """
        cov = self.frame_covariance()
        return Problem(
            agent_mask=batch.agent_mask,
            decoder=self.decode,
            history_steps=OBS_LEN,
            history=batch.history,
            history_mask=batch.history_mask,
            goals=goals,
            goal_mask=goal_mask,
            extras={
                "origin": batch.origin,
                "angle": batch.angle,
                "history_var": cov.diagonal()[:OBS_LEN].expand(*batch.agent_mask.shape, -1),
            },
            frame_cov=cov,
            noise_std=noise_std,
            history_operator=AffineMap(*(x.float() for x in self.pca.history_operator())),
            goal_operator=AffineMap(*(x.float() for x in self.pca.frame_operator([self.pca.frames - 1]))),
        )

    def frame_covariance(self) -> Tensor:
        """``(T, T)`` metres² that a unit of every latent coordinate puts on and between frames.

        C = A Aᵀ for the PCA's full-trajectory operator A, x and y averaged (a
        rotation mixes them); what energies read as the prior covariance (ΠGDM).
        """
        op, _ = self.pca.frame_operator(range(self.pca.frames))
        per_axis = op.float().view(self.pca.frames, 2, -1)
        return torch.einsum("fck,gck->fg", per_axis, per_axis) / 2
