"""ETH/UCY data pipeline (paper §IV "Data Representation", §V-A "Datasets").

Reading Social-GAN files (:mod:`.sgan`), resolving the data root (:mod:`.root`),
cutting 20-frame windows (:mod:`.windows`), the ``eth_ucy`` dataset
(:mod:`.ethucy`), per-agent normalisation (:mod:`.transforms`), edge features
(:mod:`.edges`), the PCA latent (:mod:`.pca`), padded batches
(:mod:`.batching`), data verification / download (:mod:`.fetch`) and a user's own recordings
(:mod:`.folder`: folders of Social-GAN and TrajNet++ :mod:`.ndjson` files, rate and units checked by
:mod:`.tracks`).

The names below are imported from their modules on first access (PEP 562), so that importing one
torch-free module of the package (``root``, ``fetch``, ``sgan``, ``windows``) does not import torch:
``gftd data verify`` and ``gftd data stats`` stay quick.
"""

from __future__ import annotations

import importlib
from typing import Any

_HOMES = {
    "batching": ("Batch", "bucket_batches", "collate"),
    "edges": ("EDGE_DIM", "edge_features"),
    "ethucy": ("EthUcyDataset", "EthUcyParams"),
    "pca": ("TrajectoryPCA", "local_trajectories"),
    "root": ("ENV_VAR", "PARTS", "SPLITS", "default_data_root", "resolve_data_root"),
    "sgan": ("read_sgan_file",),
    "transforms": ("heading_from_history", "to_local", "to_world"),
    "windows": ("CURRENT", "OBS_LEN", "PRED_LEN", "SEQ_LEN", "Window", "load_file", "load_part"),
}
_HOME_OF = {name: module for module, names in _HOMES.items() for name in names}


def __getattr__(name: str) -> Any:
    """``gftd_core.data.NAME``: imported from its module on first access, then kept."""
    if name not in _HOME_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME_OF[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOME_OF])


__all__ = [
    "CURRENT",
    "EDGE_DIM",
    "ENV_VAR",
    "OBS_LEN",
    "PARTS",
    "PRED_LEN",
    "SEQ_LEN",
    "SPLITS",
    "Batch",
    "EthUcyDataset",
    "EthUcyParams",
    "TrajectoryPCA",
    "Window",
    "bucket_batches",
    "collate",
    "default_data_root",
    "edge_features",
    "heading_from_history",
    "load_file",
    "load_part",
    "local_trajectories",
    "read_sgan_file",
    "resolve_data_root",
    "to_local",
    "to_world",
]
