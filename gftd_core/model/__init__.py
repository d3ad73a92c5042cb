"""The trajectory model: the PCA latent with its denoiser (``trajectory``), checkpoints on disk
(``checkpoint``), the GAT denoiser (``gat``) and its fused edge kernels (``edge_kernels``)."""

from gftd_core.model.trajectory import TrajectoryModel

__all__ = ["TrajectoryModel"]
