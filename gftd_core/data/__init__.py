"""ETH/UCY data pipeline (paper §IV "Data Representation", §V-A "Datasets").

Reading Social-GAN files (:mod:`.sgan`), resolving the data root (:mod:`.root`),
cutting 20-frame windows (:mod:`.windows`), the ``eth_ucy`` dataset
(:mod:`.ethucy`), per-agent normalisation (:mod:`.transforms`), edge features
(:mod:`.edges`), the PCA latent (:mod:`.pca`), padded batches
(:mod:`.batching`) and data verification / download (:mod:`.fetch`).
"""

from gftd_core.data.batching import Batch, bucket_batches, collate
from gftd_core.data.edges import EDGE_DIM, edge_features
from gftd_core.data.ethucy import EthUcyDataset, EthUcyParams
from gftd_core.data.pca import TrajectoryPCA, local_trajectories
from gftd_core.data.root import ENV_VAR, PARTS, SPLITS, default_data_root, resolve_data_root
from gftd_core.data.sgan import read_sgan_file
from gftd_core.data.transforms import heading_from_history, to_local, to_world
from gftd_core.data.windows import CURRENT, OBS_LEN, PRED_LEN, SEQ_LEN, Window, load_file, load_part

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
