"""A user's own recordings: every track file of a folder, read, checked and cut into windows.

``gftd eval --data DIR``, ``gftd data stats DIR`` and ``gftd train --data DIR`` read a folder (or
one file) of

- ``*.txt``: Social-GAN text, ``frame ped x y`` separated by tabs or spaces (:mod:`.sgan`);
- ``*.ndjson``: TrajNet++ scene and track lines (:mod:`.ndjson`).

The folder is searched **recursively** (a TrajNet++ release keeps its files in sub-folders); files
are taken in the order of their paths relative to it, and a window's ``scene`` is that relative
path (``sub/walk.txt``). Hidden files and documentation (``*.md``, ``*.rst``, ``*.pdf``,
``README*``, ``LICENSE*``, ``SHA256SUMS``, ``*.sha256``) are skipped; any other extension is an
error naming the file, as is a folder without track files. Each file's rate and units are checked
and resampled or refused as :mod:`.tracks` describes, then cut into 20-frame windows as ETH/UCY
files are (:func:`~gftd_core.data.windows.windows_from_array`).

:func:`draw_even` is ``--limit N`` for such a folder: the windows drawn evenly across files under
a seed, so that one long file does not fill the sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gftd_core.data.ndjson import read_ndjson_file
from gftd_core.data.sgan import read_sgan_file
from gftd_core.data.tracks import (
    STANDING_MOTION,
    TARGET_FPS,
    RateInfo,
    check_units,
    read_rate,
    resample,
)
from gftd_core.data.windows import CURRENT, Window, windows_from_array
from gftd_core.host.errors import DataError, ParameterError
from gftd_core.host.registry import format_validation_error

FORMATS = {".txt": "Social-GAN text", ".ndjson": "TrajNet++ ndjson"}
"""Extensions read, and what they are read as."""
SKIPPED_SUFFIXES = (".md", ".rst", ".pdf", ".sha256", ".html")
SKIPPED_PREFIXES = ("readme", "license", "sha256sums")


@dataclass
class TrackFile:
    """One file of a folder as read: its windows and how its rate and units were taken."""

    name: str
    path: Path
    format: str
    rows: int
    pedestrians: int
    rate: RateInfo
    speed_p90: float
    extent: float
    windows: list[Window] = field(default_factory=list)

    @property
    def note(self) -> str | None:
        """A one-line note when the file was resampled, else None."""
        if not self.rate.resampled:
            return None
        return (
            f"{self.name}: frame step {self.rate.step} read as {self.rate.fps:.3g} fps ({self.rate.source}); "
            f"resampled to {TARGET_FPS} fps (pass --fps if its frame ids run at another rate)"
        )


@dataclass
class TrackFolder:
    """Every track file of a folder (:func:`load_folder`), in path order."""

    root: Path
    files: list[TrackFile]

    @property
    def windows(self) -> list[Window]:
        """Every window, file by file, in frame order within a file."""
        return [w for f in self.files for w in f.windows]

    @property
    def notes(self) -> list[str]:
        """The resampling notes of its files."""
        return [n for n in (f.note for f in self.files) if n]


def _skipped(path: Path) -> bool:
    name = path.name.lower()
    return name.startswith(".") or name.endswith(SKIPPED_SUFFIXES) or name.startswith(SKIPPED_PREFIXES)


def track_files(root: str | PathLike[str]) -> list[Path]:
    """The track files of ``root`` (a folder, searched recursively, or one file), in path order.

    Raises :class:`DataError` for a missing path, an unknown extension or a folder without track files.
    """
    root = Path(root)
    if root.is_file():
        if root.suffix.lower() not in FORMATS:
            raise DataError(f"{root}: unknown extension '{root.suffix}'; expected {_expected()}")
        return [root]
    if not root.is_dir():
        raise DataError(f"{root}: no such folder or file")
    found: list[Path] = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or _skipped(path):
            continue
        if path.suffix.lower() not in FORMATS:
            raise DataError(f"{path}: unknown extension '{path.suffix}'; expected {_expected()}")
        found.append(path)
    if not found:
        raise DataError(f"{root}: no track files; expected {_expected()}")
    return found


def _expected() -> str:
    return " or ".join(f"{suffix} ({what})" for suffix, what in FORMATS.items())


def load_track_file(
    path: str | PathLike[str], name: str | None = None, fps: float | None = None, scale: float | None = None
) -> TrackFile:
    """Read one file, check and resample its rate, scale and check its units, cut its windows."""
    path = Path(path)
    name = name or path.name
    if path.suffix.lower() == ".ndjson":
        rows, stated = read_ndjson_file(path)
    else:
        rows, stated = read_sgan_file(path), None
    frames = np.unique(np.round(rows[:, 0]).astype(np.int64))
    rate = read_rate(frames, str(path), fps, stated)
    if scale is not None:
        rows = rows.copy()
        rows[:, 2:4] *= scale
    speed, size = check_units(rows, str(path), rate, scale)
    table = resample(rows, rate) if rate.resampled else rows
    windows = windows_from_array(table, name) if len(table) else []
    return TrackFile(
        name=name,
        path=path,
        format=FORMATS.get(path.suffix.lower(), FORMATS[".txt"]),
        rows=len(rows),
        pedestrians=int(np.unique(rows[:, 1]).size),
        rate=rate,
        speed_p90=speed,
        extent=size,
        windows=windows,
    )


def _check_options(fps: float | None, scale: float | None) -> None:
    if fps is not None and not fps > 0:
        raise ParameterError(f"--fps {fps:g}: must be a positive number of frame ids a second")
    if scale is not None and not scale > 0:
        raise ParameterError(f"--scale {scale:g}: must be a positive number of metres per unit")


def load_folder(root: str | PathLike[str], fps: float | None = None, scale: float | None = None) -> TrackFolder:
    """Every track file of ``root`` (:func:`track_files`) read by :func:`load_track_file`."""
    _check_options(fps, scale)
    root = Path(root)
    paths = track_files(root)
    base = root if root.is_dir() else root.parent
    files = [load_track_file(p, p.relative_to(base).as_posix(), fps, scale) for p in paths]
    return TrackFolder(root, files)


def require_windows(folder: TrackFolder) -> list[Window]:
    """The folder's windows; a :class:`DataError` when it has none."""
    windows = folder.windows
    if not windows:
        raise DataError(
            f"{folder.root}: its {len(folder.files)} track file(s) hold no window (a pedestrian seen in "
            f"20 consecutive frames at {TARGET_FPS} fps, 7.6 s)"
        )
    return windows


def draw_even(groups: Sequence[Sequence[Window]], limit: int | None, seed: int = 0) -> list[Window]:
    """``limit`` windows drawn evenly across ``groups`` (one a file) under ``seed``; all when None.

    Every group gets an equal share (a group with fewer windows gives its rest to the others);
    the shares left over by rounding go to groups drawn at random. Within a group the windows are
    a random subset. The draw keeps group, then frame order.
    """
    sizes = np.array([len(g) for g in groups], dtype=np.int64)
    total = int(sizes.sum())
    if limit is None or limit >= total:
        return [w for g in groups for w in g]
    rng = np.random.default_rng([int(seed), 0x6674_6464])
    quota = np.zeros_like(sizes)
    left = int(limit)
    while left > 0:
        open_ = np.flatnonzero(quota < sizes)
        share = left // open_.size
        if share == 0:
            chosen = rng.choice(open_, size=left, replace=False)
            quota[chosen] += 1
            break
        add = np.minimum(share, sizes[open_] - quota[open_])
        quota[open_] += add
        left -= int(add.sum())
    out: list[Window] = []
    for group, count in zip(groups, quota.tolist(), strict=True):
        if count:
            keep = np.sort(rng.choice(len(group), size=count, replace=False))
            out.extend(group[i] for i in keep.tolist())
    return out


def window_stats(windows: Sequence[Window]) -> dict[str, float]:
    """Windows, mean agents, median extent (widest distance between two agents at the current
    frame, metres) and the share of standing agents (history moving under 0.2 m) of ``windows``."""
    if not windows:
        return {"windows": 0.0, "mean_agents": 0.0, "max_agents": 0.0, "extent_median": 0.0, "standing": 0.0}
    agents = np.array([w.n_agents for w in windows], dtype=np.float64)
    widest = []
    standing = 0
    for w in windows:
        now = w.traj[:, CURRENT]
        widest.append(float(np.max(np.linalg.norm(now[:, None] - now[None], axis=-1))) if w.n_agents > 1 else 0.0)
        standing += int((np.linalg.norm(w.traj[:, CURRENT] - w.traj[:, 0], axis=-1) < STANDING_MOTION).sum())
    return {
        "windows": float(len(windows)),
        "mean_agents": float(agents.mean()),
        "max_agents": float(agents.max()),
        "extent_median": float(np.median(widest)),
        "standing": standing / float(agents.sum()),
    }


class FolderParams(BaseModel):
    """Parameters of the ``folder`` dataset: a folder with ``train/`` and ``val/`` (and maybe ``test/``)."""

    model_config = ConfigDict(extra="forbid")

    root: str
    fps: float | None = Field(None, gt=0)
    scale: float | None = Field(None, gt=0)
    split: str | None = None
    """Unused (the folder's own parts are the split); accepted so that a training configuration fits."""


class FolderDataset:
    """A user's own data: ``windows(part)`` reads ``root/part`` with :func:`load_folder` (cached)."""

    def __init__(
        self, root: str, fps: float | None = None, scale: float | None = None, split: str | None = None
    ) -> None:
        try:
            params = FolderParams(root=root, fps=fps, scale=scale, split=split)
        except ValidationError as exc:
            raise ParameterError(f"dataset 'folder': {format_validation_error(exc)}") from None
        self.root = Path(params.root)
        self.fps, self.scale = params.fps, params.scale
        self._cache: dict[str, list[Window]] = {}

    def windows(self, part: str) -> list[Window]:
        """The windows of ``root/part`` (``train``, ``val`` or ``test``), file then frame order."""
        if part not in self._cache:
            folder = self.root / part
            if not folder.is_dir():
                raise DataError(
                    f"{folder}: no such folder; a data folder for training holds train/ and val/ "
                    "(each any number of .txt or .ndjson files)"
                )
            self._cache[part] = require_windows(load_folder(folder, self.fps, self.scale))
        return self._cache[part]

    def __repr__(self) -> str:
        return f"FolderDataset(root={str(self.root)!r}, fps={self.fps!r}, scale={self.scale!r})"
