"""Frame rate and units of a user's recording: checks, and resampling onto the model's 0.4 s grid.

The model was trained on ETH/UCY: 2.5 rows a second (one every 0.4 s), positions in metres. A
file's rows ``frame ped x y`` are read against that as follows.

Rate. The *frame step* is the most common gap between the file's distinct frame ids
(:func:`~gftd_core.data.windows.frame_step`). The rate of the frame ids is ``--fps`` when given,
else what the file states (a TrajNet++ scene's ``fps`` is the rate of its rows, so the frame ids
run at ``fps × step``), else ETH/UCY's: :data:`ETHUCY_FRAME_RATE` (25) frame ids a second, so a
step of 10 is 2.5 fps, a step of 5 is 5 fps. The file's rate is ``frame-id rate / step``.

- Within 1 % of 2.5 fps: the rows are used as they are.
- From :data:`MIN_FPS` (1.25 fps) up, any other rate is **resampled**: each pedestrian's track
  (split where it skips more than 1.5 steps) is linearly interpolated onto the 0.4 s grid that
  starts at the file's first frame. Down-sampling a faster recording loses nothing the model
  uses; up-sampling is allowed to 2 × (every grid point then has a recorded row within 0.4 s).
- Below 1.25 fps the file is **refused**: interpolation would invent most of each window's
  motion. The message gives the fix (``--fps`` when the frame ids run at another rate).

A resampled file keeps the unit of its frame ids when 0.4 s is a whole number of them (its grid
frames are ``first + k × 0.4 × rate``); otherwise its frames are renumbered ``10 k`` from 0.

Units. Coordinates are multiplied by ``--scale`` (metres per unit, default 1), then a file is
refused as *looking like pixels* when the 90th percentile of its pedestrians' speeds (between
rows one frame step apart) exceeds :data:`PIXEL_SPEED` (8 m/s: walkers move at about 1.3 m/s and
even running pedestrians rarely exceed it, while a walker in image pixels moves tens to hundreds
of units a second), or when its extent (the larger of the 1st-to-99th percentile ranges of x and
y) exceeds :data:`PIXEL_EXTENT` (1000 m: a full-HD image is 1920 units wide, a pedestrian scene a
few tens of metres). A percentile ignores a few tracking glitches and standing agents cannot
hide a pixel recording's walkers; translation (UTM coordinates kilometres from the origin) does
not count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gftd_core.data.windows import frame_step
from gftd_core.host.errors import DataError

TARGET_FPS = 2.5
"""Rows per second the model takes (ETH/UCY)."""
TARGET_DT = 1.0 / TARGET_FPS
ETHUCY_FRAME_RATE = 25.0
"""Frame ids per second assumed when neither ``--fps`` nor the file states a rate (ETH/UCY: step 10 = 2.5 fps)."""
MIN_FPS = 1.25
"""Slowest rate that is resampled (2 × up-sampling); slower files are refused."""
RATE_TOLERANCE = 0.01
PIXEL_SPEED = 8.0
"""Metres per second above which the 90th percentile of step speeds means pixels."""
PIXEL_EXTENT = 1000.0
"""Metres of extent above which a file's coordinates mean pixels."""
STANDING_MOTION = 0.2
"""Metres: an agent whose observed history (8 frames, 2.8 s) moves less than this is standing."""


@dataclass
class RateInfo:
    """How a file's rate was read: frame ``step``, frame ids per second, rows per second and why."""

    step: int
    frame_rate: float
    fps: float
    source: str
    resampled: bool


def read_rate(frames: np.ndarray, name: str, fps: float | None, stated: float | None) -> RateInfo:
    """The rate of a file with distinct sorted ``frames``; raises :class:`DataError` when refused.

    ``fps`` is the user's frame-id rate (``--fps``), ``stated`` the rate of rows the file itself
    gives (TrajNet++ scene lines); see the module doc.
    """
    step = frame_step(frames)
    if step <= 0:
        raise DataError(f"{name}: a single frame id ({int(frames[0])}); a track needs 20 frames")
    if fps is not None:
        frame_rate, source = float(fps), "--fps"
    elif stated is not None:
        frame_rate, source = float(stated) * step, "the file's scene lines"
    else:
        frame_rate, source = ETHUCY_FRAME_RATE, "assumed: ETH/UCY frame ids, 25 a second"
    rate = frame_rate / step
    if abs(rate / TARGET_FPS - 1) <= RATE_TOLERANCE:
        return RateInfo(step, frame_rate, rate, source, resampled=False)
    if rate < MIN_FPS:
        raise DataError(
            f"{name}: frame step {step} at {frame_rate:g} frame ids a second ({source}) is {rate:.3g} fps, "
            f"too coarse to resample to {TARGET_FPS} fps (at least {MIN_FPS}); if its frame ids run at "
            f"another rate, pass --fps RATE (frame ids per second, e.g. --fps {TARGET_FPS * step:g} for "
            f"{TARGET_FPS} fps)"
        )
    return RateInfo(step, frame_rate, rate, source, resampled=True)


def _step_pairs(rows: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(a, b)`` of consecutive observations of one pedestrian exactly ``step`` apart."""
    order = np.lexsort((rows[:, 0], rows[:, 1]))
    ped, frame = rows[order, 1], rows[order, 0]
    same = (ped[1:] == ped[:-1]) & (frame[1:] - frame[:-1] == step)
    return order[:-1][same], order[1:][same]


def speed_percentile(rows: np.ndarray, step: int, fps: float, q: float = 90.0) -> float:
    """The ``q``-th percentile of step speeds (units a second) over every pedestrian; 0 without steps."""
    a, b = _step_pairs(rows, step)
    if a.size == 0:
        return 0.0
    return float(np.percentile(np.linalg.norm(rows[b, 2:4] - rows[a, 2:4], axis=1) * fps, q))


def extent(rows: np.ndarray) -> float:
    """The larger of the 1st-to-99th percentile ranges of x and y (units)."""
    low, high = np.percentile(rows[:, 2:4], [1.0, 99.0], axis=0)
    return float(np.max(high - low))


def check_units(rows: np.ndarray, name: str, rate: RateInfo, scale: float | None) -> tuple[float, float]:
    """Refuse coordinates that look like pixels (module doc); returns (p90 speed m/s, extent m)."""
    speed = speed_percentile(rows, rate.step, rate.fps)
    size = extent(rows)
    if speed <= PIXEL_SPEED and size <= PIXEL_EXTENT:
        return speed, size
    what = (
        f"its pedestrians move at {speed:.3g} units/s (90th percentile; walking is about 1.3 m/s)"
        if speed > PIXEL_SPEED
        else f"it spans {size:.4g} units (a pedestrian scene spans tens of metres)"
    )
    if scale is None:
        fix = "pass --scale METRES_PER_UNIT (e.g. --scale 0.05 for 20 pixels a metre)"
    else:
        fix = f"after --scale {scale:g}; check --scale (metres per unit) and --fps"
    raise DataError(f"{name}: coordinates look like pixels, not metres: {what}; {fix}")


def resample(rows: np.ndarray, rate: RateInfo) -> np.ndarray:
    """Each pedestrian's track linearly interpolated onto the 0.4 s grid (module doc); rows ``frame ped x y``."""
    times = rows[:, 0] / rate.frame_rate
    start = float(times.min())
    per_step = TARGET_DT * rate.frame_rate
    whole = math.isclose(per_step, round(per_step), abs_tol=1e-6) and round(per_step) > 0
    order = np.lexsort((rows[:, 0], rows[:, 1]))
    ped, frame, t, xy = rows[order, 1], rows[order, 0], times[order], rows[order, 2:4]
    breaks = (ped[1:] != ped[:-1]) | (frame[1:] - frame[:-1] > 1.5 * rate.step)
    bounds = np.concatenate([[0], np.flatnonzero(breaks) + 1, [order.size]])
    out: list[np.ndarray] = []
    eps = 1e-6 * TARGET_DT
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        if b - a < 2:
            continue
        first = math.ceil((t[a] - start) / TARGET_DT - 1e-6)
        last = math.floor((t[b - 1] - start) / TARGET_DT + 1e-6)
        if last < first:
            continue
        k = np.arange(first, last + 1)
        grid = np.clip(start + k * TARGET_DT, t[a] - eps, t[b - 1] + eps)
        x = np.interp(grid, t[a:b], xy[a:b, 0])
        y = np.interp(grid, t[a:b], xy[a:b, 1])
        ids = (round(start * rate.frame_rate) + k * round(per_step)) if whole else 10 * k
        out.append(np.stack([ids.astype(np.float64), np.full(k.size, ped[a]), x, y], axis=1))
    if not out:
        return np.zeros((0, 4))
    return np.concatenate(out)
