"""The core's own plugin: built-in denoisers, scene sources and the ``kmeans`` selector.

Registered through the ``gftd`` entry-point group like any third-party plugin
(``core = "gftd_core.builtins"`` in pyproject.toml).
"""

from __future__ import annotations

from gftd_core.host.hookspecs import hookimpl
from gftd_core.host.registry import Registrar


@hookimpl
def register_datasets(register: Registrar) -> None:
    from gftd_core.data.ethucy import EthUcyDataset, EthUcyParams
    from gftd_core.data.folder import FolderDataset, FolderParams

    register("eth_ucy", EthUcyDataset, EthUcyParams)
    register("folder", FolderDataset, FolderParams, description="a folder of your own .txt / .ndjson tracks")


@hookimpl
def register_denoisers(register: Registrar) -> None:
    from gftd_core.model.gat import GATDenoiser, GATParams

    register("gat", GATDenoiser, GATParams)


@hookimpl
def register_selectors(register: Registrar) -> None:
    from gftd_core.predict.selection import KMeansModes, KMeansParams

    register("kmeans", KMeansModes, KMeansParams)
