"""Reader of TrajNet++ ``.ndjson`` files: one JSON object a line (trajnetplusplustools' format).

Two kinds of line are read::

    {"scene": {"id": 266, "p": 254, "s": 10238, "e": 10358, "fps": 2.5, "tag": 2}}
    {"track": {"f": 10238, "p": 248, "x": 13.2, "y": 5.85}}

A track line is one observation (frame ``f``, pedestrian ``p``, position ``x``, ``y``); it becomes
a row ``frame ped x y`` as a Social-GAN file would give it, and the same checks apply (integer ids,
finite values, no duplicate ``(frame, ped)``). Track lines that carry ``prediction_number`` (or
``pred_number``) are a model's predictions, not observations, and are skipped. Scene lines only
contribute their ``fps`` (TrajNet++ writes the rate of the rows there, 2.5): the scenes themselves
are not used, windows are cut from the tracks like any file's (:mod:`~gftd_core.data.windows`).
Blank lines are skipped. Bad input raises :class:`~gftd_core.host.errors.DataError` with one line
``<file>:<line>: <what is wrong>``.
"""

from __future__ import annotations

import json
import math
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from gftd_core.data.sgan import _check_values, read_text
from gftd_core.host.errors import DataError

TRACK_FIELDS = ("f", "p", "x", "y")
PREDICTION_KEYS = ("prediction_number", "pred_number")


def read_ndjson_file(path: str | PathLike[str]) -> tuple[np.ndarray, float | None]:
    """Read one TrajNet++ file: ``(M, 4)`` float64 rows ``frame, ped, x, y`` and the scenes' fps.

    The fps is None when no scene line gives one; scene lines that disagree are an error.
    """
    path = Path(path)
    return parse_ndjson_text(read_text(path), source=str(path))


def _number(value: Any, name: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(f"{where}: track field '{name}' is {json.dumps(value)}, not a number")
    return float(value)


def parse_ndjson_text(text: str, source: str = "<text>") -> tuple[np.ndarray, float | None]:
    """Parse TrajNet++ ndjson text (see :func:`read_ndjson_file`); ``source`` names it in errors."""
    rows: list[tuple[float, float, float, float]] = []
    numbers: list[int] = []
    fps: float | None = None
    fps_line = 0
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{source}:{number}"
        try:
            item = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from None
        if not isinstance(item, dict) or not ({"scene", "track"} & set(item)):
            raise DataError(f'{where}: expected {{"scene": {{...}}}} or {{"track": {{"f", "p", "x", "y"}}}}')
        if "scene" in item:
            scene = item["scene"]
            if not isinstance(scene, dict):
                raise DataError(f"{where}: 'scene' must be an object")
            if "fps" in scene:
                rate = scene["fps"]
                if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
                    raise DataError(f"{where}: scene fps {json.dumps(rate)} is not a positive number")
                if fps is not None and not math.isclose(fps, rate, rel_tol=1e-6):
                    raise DataError(f"{where}: scene fps {rate:g} differs from {fps:g} (line {fps_line})")
                fps, fps_line = float(rate), fps_line or number
            continue
        track = item["track"]
        if not isinstance(track, dict):
            raise DataError(f"{where}: 'track' must be an object")
        if any(key in track for key in PREDICTION_KEYS):
            continue
        missing = [name for name in TRACK_FIELDS if name not in track]
        if missing:
            raise DataError(f"{where}: track lacks {', '.join(repr(m) for m in missing)}")
        rows.append(tuple(_number(track[name], name, where) for name in TRACK_FIELDS))  # type: ignore[arg-type]
        numbers.append(number)
    if not rows:
        raise DataError(f'{source}: no track lines, expected lines {{"track": {{"f": F, "p": P, "x": X, "y": Y}}}}')
    values = np.asarray(rows, dtype=np.float64)
    _check_values(values, np.asarray(numbers, dtype=np.int64), source)
    return values, fps
