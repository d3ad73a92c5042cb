"""Training configuration: a pydantic model loadable from TOML or YAML.

Precedence: defaults < config file < ``--set key=value`` overrides on the
CLI. The resolved configuration is saved inside every checkpoint.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from gftd_core.host.errors import GftdError
from gftd_core.host.registry import format_validation_error

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ConfigError(GftdError):
    """A configuration file or override is invalid."""


class DenoiserConfig(BaseModel):
    """Which registered denoiser to build, and its parameters (validated by the plugin)."""

    model_config = ConfigDict(extra="forbid")
    name: str = "gat"
    params: dict[str, Any] = Field(default_factory=dict)


class TrainConfig(BaseModel):
    """Everything that defines a training run (paper §V Implementation Details)."""

    model_config = ConfigDict(extra="forbid")
    split: Literal["eth", "hotel", "univ", "zara1", "zara2", "all"] = "eth"
    dataset: str = "eth_ucy"
    data_root: str | None = None
    dataset_params: dict[str, Any] = Field(default_factory=dict)
    """More parameters of the dataset (``folder``: ``fps``, ``scale``; ``gftd train --data DIR --fps F``)."""
    pca_k: int = Field(8, ge=1, le=40)
    diffusion_steps: int = Field(100, ge=2)
    schedule: Literal["linear", "cosine"] = "cosine"
    min_snr_gamma: float | None = Field(5.0, gt=0)
    epochs: int = Field(60, ge=1)
    batch_size: int = Field(32, ge=1)
    max_agents_per_batch: int | None = Field(1024, ge=1)
    lr: float = Field(1e-3, gt=0)
    lr_final_fraction: float = Field(0.1, gt=0, le=1)
    weight_decay: float = Field(0.0, ge=0)
    grad_clip: float | None = Field(1.0, gt=0)
    ema_decay: float = Field(0.999, ge=0, lt=1)
    val_every: int = Field(5, ge=1)
    speed_scale: tuple[float, float] | None = None
    """Augmentation: each training window's trajectories scaled about their mean position by a
    factor drawn log-uniformly from ``[low, high]`` (speeds and distances alike); None: off."""
    speed_ramp: float | None = Field(None, gt=0, lt=1)
    """Augmentation: each training window re-timed so that its speed changes at a constant rate,
    the last frame's speed ``1 + r`` times the current frame's with ``r`` uniform in
    ``[-speed_ramp, speed_ramp]`` (the current position stays put); None: off."""
    seed: int = 0
    threads: int | None = Field(None, ge=1)
    compile: bool = False
    """Train through ``torch.compile`` (:mod:`gftd_core.host.compiling`): faster steps once each new batch
    shape class is traced and compiled at the start of the run; eager, with a warning, when the compiler
    fails. Same loss to float rounding; evidence in docs/choices.md (*Training's edge-layer gradient*)."""
    denoiser: DenoiserConfig = Field(default_factory=DenoiserConfig)

    @field_validator("speed_scale")
    @classmethod
    def _positive_range(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is not None and not 0 < value[0] <= value[1]:
            raise ValueError("must be [low, high] with 0 < low <= high")
        return value


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"config {path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config {path}: not a UTF-8 text file (byte {exc.start})") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else yaml.safe_load(text)
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(f"config {path}: not valid {path.suffix[1:] or 'YAML'} ({first})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config {path}: the top level must be a table of settings")
    return data


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, leaf = key.split(".")
    node = data
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {key}: '{part}' is not a table")
    node[leaf] = value


def parse_override(text: str) -> tuple[str, Any]:
    """``key=value`` with the value parsed as YAML (numbers, booleans, null, lists)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like key=value")
    key, raw = text.split("=", 1)
    try:
        return key.strip(), yaml.safe_load(raw)
    except yaml.YAMLError:
        return key.strip(), raw


def load_config(path: Path | None = None, overrides: list[str] = (), **fields: Any) -> TrainConfig:
    """Defaults, then ``path`` (TOML or YAML), then ``fields``, then dotted overrides."""
    data = _read(path) if path is not None else {}
    data.update({k: v for k, v in fields.items() if v is not None})
    for item in overrides:
        _set_dotted(data, *parse_override(item))
    try:
        return TrainConfig.model_validate(data)
    except ValidationError as exc:
        where = f"config {path}" if path else "config"
        raise ConfigError(f"{where}: {format_validation_error(exc)}") from None
