"""Shared bookkeeping of benchmark scripts: machine, commit, date, result files."""

from __future__ import annotations

import datetime as dt
import json
import os
import sys
from pathlib import Path
from typing import Any

from gftd_core import bench

RESULTS = Path(__file__).resolve().parent / "results"
DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "eth_ucy"


def machine() -> dict[str, Any]:
    return bench.machine()


def commit() -> str:
    return bench.commit()


def header() -> dict[str, Any]:
    """Command, commit, machine and date of this run (:func:`gftd_core.bench.header`); the commit and date
    are the script's start's, so that a record written at the end of a long run names the code it ran."""
    return {**bench.header(["python", *sys.argv]), **STARTED}


STARTED = {"commit": bench.commit(), "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
"""The commit and date when the script started (this module is imported first thing)."""


def data_root() -> str | None:
    """``GFTD_DATA_ROOT`` if set, else the shared copy beside the repository (if present)."""
    if os.environ.get("GFTD_DATA_ROOT"):
        return None
    return str(DEFAULT_ROOT) if DEFAULT_ROOT.is_dir() else None


def write(name: str, record: dict[str, Any], markdown: str | None = None) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(record, indent=1))
    if markdown is not None:
        (RESULTS / f"{name}.md").write_text(markdown)
    return path
