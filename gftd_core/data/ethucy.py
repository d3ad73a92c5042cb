"""The ``eth_ucy`` scene source: Social-GAN leave-one-out ETH/UCY (paper §V-A).

For held-out scene ``split``: train on ``split/train``, select on
``split/val``, report on ``split/test``. Split ``all`` (the model for users outside the benchmark)
trains on every recording's train part and selects on every val part; it has no test part.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from gftd_core.data.root import PARTS, resolve_data_root
from gftd_core.data.windows import Window, load_part
from gftd_core.host.errors import DataError, ParameterError
from gftd_core.host.registry import format_validation_error

Split = Literal["eth", "hotel", "univ", "zara1", "zara2", "all"]


class EthUcyParams(BaseModel):
    """Parameters of the ``eth_ucy`` dataset: data root (None: resolved) and held-out scene."""

    model_config = ConfigDict(extra="forbid")

    root: str | None = None
    split: Split = "eth"


class EthUcyDataset:
    """ETH/UCY windows of one leave-one-out split; ``windows(part)`` loads and caches a part."""

    def __init__(self, root: str | None = None, split: Split = "eth") -> None:
        try:
            params = EthUcyParams(root=root, split=split)
        except ValidationError as exc:
            raise ParameterError(f"dataset 'eth_ucy': {format_validation_error(exc)}") from None
        self.split: str = params.split
        self._root_arg = params.root
        self._cache: dict[str, list[Window]] = {}

    @property
    def root(self) -> Path:
        """The resolved data root (explicit > ``GFTD_DATA_ROOT`` > per-user default)."""
        return resolve_data_root(self._root_arg)

    def windows(self, part: str) -> list[Window]:
        """The windows of ``part`` (``train``, ``val`` or ``test``), in file then frame order."""
        if part not in PARTS:
            raise DataError(f"unknown part '{part}'; expected one of {', '.join(PARTS)}")
        if part not in self._cache:
            self._cache[part] = load_part(self.root, self.split, part)
        return self._cache[part]

    def __repr__(self) -> str:
        return f"EthUcyDataset(root={self._root_arg!r}, split={self.split!r})"
