"""Where the ETH/UCY data lives: resolution of the data root (paper §V-A data).

Order: an explicit path (the CLI's ``--data-root``) > the environment variable
``GFTD_DATA_ROOT`` > the per-user default ``$XDG_DATA_HOME/gftd/eth_ucy`` when
``XDG_DATA_HOME`` is set > ``~/.local/share/gftd/eth_ucy``. The root holds one
folder per held-out scene (``eth``, ``hotel``, ``univ``, ``zara1``, ``zara2``),
each with ``train``, ``val`` and ``test`` folders, and usually ``SHA256SUMS``.
"""

from __future__ import annotations

import os
from os import PathLike
from pathlib import Path

from gftd_core.host.errors import DataError

ENV_VAR = "GFTD_DATA_ROOT"
SPLITS = ("eth", "hotel", "univ", "zara1", "zara2")
PARTS = ("train", "val", "test")
EVERY_SCENE = "all"
"""The split of the model for everyone else: the train and val parts of every recording, no test."""
TEST_RECORDINGS = {
    "biwi_eth": "eth",
    "biwi_hotel": "hotel",
    "students001": "univ",
    "students003": "univ",
    "crowds_zara01": "zara1",
    "crowds_zara02": "zara2",
}
"""Each benchmark test recording (file stem) and the split that holds it out."""


def model_for(scene: str | PathLike[str]) -> str:
    """The bundled model for a scene file: the split that never saw it if it is a benchmark test
    recording (``crowds_zara01.txt`` -> ``zara1``), else :data:`EVERY_SCENE`."""
    return TEST_RECORDINGS.get(Path(scene).stem, EVERY_SCENE)


def default_data_root() -> Path:
    """The documented per-user default (XDG data folder, else ``~/.local/share``)."""
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg) if xdg else Path.home() / ".local" / "share"
    return base / "gftd" / "eth_ucy"


def resolve_data_root(explicit: str | PathLike[str] | None = None, origin: str = "--data-root") -> Path:
    """Pick the data root (explicit > ``GFTD_DATA_ROOT`` > default) and check it is a folder.

    Raises :class:`DataError` with a one-line hint when the chosen folder is missing or a file;
    ``origin`` names where an explicit root came from.
    """
    if explicit is not None and str(explicit) != "":
        root = Path(explicit).expanduser()
    elif os.environ.get(ENV_VAR):
        root, origin = Path(os.environ[ENV_VAR]).expanduser(), ENV_VAR
    else:
        root, origin = default_data_root(), "the default location"
    if not root.is_dir():
        what = "is not a folder" if root.exists() else "does not exist"
        raise DataError(
            f"ETH/UCY data root {root} (from {origin}) {what}; "
            f"pass --data-root DIR or set {ENV_VAR}=DIR (or run 'gftd data fetch')"
        )
    return root


def part_folder(root: str | PathLike[str], split: str, part: str) -> Path:
    """The folder ``root/split/part``, checked; unknown split or part names are errors."""
    if split not in SPLITS:
        raise DataError(f"unknown split '{split}'; expected one of {', '.join(SPLITS)}")
    if part not in PARTS:
        raise DataError(f"unknown part '{part}'; expected one of {', '.join(PARTS)}")
    folder = Path(root) / split / part
    if not folder.is_dir():
        raise DataError(f"data folder {folder} does not exist (is {root} an ETH/UCY data root?)")
    return folder


def part_files(root: str | PathLike[str], split: str, part: str) -> list[Path]:
    """The ``.txt`` files of ``root/split/part``, in name order.

    ``split`` :data:`EVERY_SCENE` is the union of the five splits' ``part`` folders, one file per
    name (a recording's train or val file is the same file in every split that holds it); it has no
    ``test`` part, since every recording is some split's test scene.
    """
    if split == EVERY_SCENE:
        if part == "test":
            raise DataError(f"split '{EVERY_SCENE}' has no test part: its train and val parts hold every recording")
        folders = [part_folder(root, name, part) for name in SPLITS]
    else:
        folders = [part_folder(root, split, part)]
    unique = {p.name: p for folder in reversed(folders) for p in folder.iterdir() if p.suffix == ".txt" and p.is_file()}
    if not unique:
        raise DataError(f"data folder {folders[0]} holds no .txt files")
    return [unique[name] for name in sorted(unique)]
