"""Sampled futures as files other tools read: CSV rows, Social-GAN text, and how far they spread.

``futures`` are ``(K, N, F, 2)`` metres (sample, agent, future frame, xy), as
:attr:`gftd_core.api.SampleResult.futures`; future frame ``j`` (0-based) of a scene whose
current frame is ``frame`` is frame ``frame + (j + 1) * dt_frames`` (10 in ETH/UCY, 0.4 s).

- :func:`to_csv`: one file, header ``sample,agent,frame,x,y``, one row per (sample, agent,
  frame), samples, then agents, then frames in order.
- :func:`to_sgan`: a folder with one Social-GAN text file per sample, ``sample_000.txt``, ...
  (``frame ped x y``, tab separated, ped = the agent id): sample k is one joint future, so each
  file is a scene of its own; merging the K samples into one file would have every reader take
  the K copies of an agent for K interacting pedestrians. Given the history, a file also holds
  the observed frames, so ``gftd sample FILE --frame F`` reads it back with sample k as its
  ground truth.
- :func:`spread_summary`: per agent, the distance between the two farthest sample endpoints.

Every file is written atomically (:func:`atomic_write`): a reader sees the old file or the new
one, never a partial one.
"""

from __future__ import annotations

import csv
import os
import re
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from gftd_core.host.errors import DataError

CSV_COLUMNS = ("sample", "agent", "frame", "x", "y")
SGAN_PATTERN = "sample_{:03d}.txt"
SGAN_NAME = re.compile(r"sample_\d{3,}\.txt")


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a new file beside ``path`` (same suffix), then move it onto ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise DataError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


def future_frames(frame: int, steps: int, dt_frames: int = 10) -> np.ndarray:
    """The frame ids of ``steps`` future frames after ``frame``."""
    return frame + dt_frames * np.arange(1, steps + 1)


def sample_rows(
    futures: np.ndarray, agent_ids: Iterable[int], frame: int, dt_frames: int = 10
) -> Iterator[tuple[int, int, int, float, float]]:
    """``(sample, agent, frame, x, y)`` for every sample, agent and future frame, in that order."""
    ids = [int(a) for a in agent_ids]
    frames = future_frames(frame, futures.shape[2], dt_frames)
    for k, sample in enumerate(futures):
        for agent, track in zip(ids, sample, strict=True):
            for f, (x, y) in zip(frames, track, strict=True):
                yield k, agent, int(f), float(x), float(y)


def _write_csv(tmp: Path, rows: Iterable[tuple[int, int, int, float, float]]) -> None:
    with tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        writer.writerows((k, a, f, f"{x:.4f}", f"{y:.4f}") for k, a, f, x, y in rows)


def to_csv(path: Path, futures: np.ndarray, agent_ids: Iterable[int], frame: int, dt_frames: int = 10) -> Path:
    """Write ``futures`` as CSV, one row ``sample,agent,frame,x,y`` per (sample, agent, frame), metres to 0.1 mm."""
    rows = list(sample_rows(np.asarray(futures), agent_ids, frame, dt_frames))
    return atomic_write(Path(path), lambda tmp: _write_csv(tmp, rows))


def _sgan_text(rows: Iterable[tuple[int, int, float, float]]) -> str:
    """``frame ped x y`` lines, tab separated, sorted by frame then ped, as the ETH/UCY files write them."""
    return "".join(f"{f:.1f}\t{a:.1f}\t{x:.4f}\t{y:.4f}\n" for f, a, x, y in sorted(rows))


def _history_rows(
    history: np.ndarray, mask: np.ndarray, agent_ids: list[int], frame: int, dt_frames: int
) -> list[tuple[int, int, float, float]]:
    """The observed history frames ``(frame, agent, x, y)``, the last one at ``frame``."""
    frames = frame - dt_frames * np.arange(history.shape[1] - 1, -1, -1)
    return [
        (int(f), agent, float(x), float(y))
        for agent, track, seen in zip(agent_ids, history, mask, strict=True)
        for f, (x, y), s in zip(frames, track, seen, strict=True)
        if s
    ]


def to_sgan(
    folder: Path,
    futures: np.ndarray,
    agent_ids: Iterable[int],
    frame: int,
    dt_frames: int = 10,
    history: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> list[Path]:
    """Write sample k to ``folder/sample_{k:03d}.txt`` as Social-GAN text (module doc); returns the files.

    With ``history`` ``(N, H, 2)`` (and ``mask`` ``(N, H)``, default all observed) each file starts
    with the observed frames. Files ``sample_NNN.txt`` left in ``folder`` from a run with more samples
    are removed, so the folder holds exactly this run's K samples.
    """
    folder, futures, ids = Path(folder), np.asarray(futures), [int(a) for a in agent_ids]
    folder.mkdir(parents=True, exist_ok=True)
    past = []
    if history is not None:
        seen = np.ones(np.shape(history)[:2], bool) if mask is None else np.asarray(mask, bool)
        past = _history_rows(np.asarray(history), seen, ids, frame, dt_frames)
    paths = []
    for k in range(futures.shape[0]):
        rows = [(f, a, x, y) for _, a, f, x, y in sample_rows(futures[k : k + 1], ids, frame, dt_frames)]
        text = _sgan_text([*past, *rows])
        paths.append(atomic_write(folder / SGAN_PATTERN.format(k), lambda tmp, text=text: tmp.write_text(text)))
    for stale in {p for p in folder.iterdir() if SGAN_NAME.fullmatch(p.name)} - set(paths):
        stale.unlink()
    return paths


def spread_summary(futures: np.ndarray, agent_ids: Iterable[int]) -> dict[int, float]:
    """``{agent id: metres}``: the largest distance between two of the agent's K sample endpoints."""
    ends = np.asarray(futures)[:, :, -1]  # (K, N, 2)
    gaps = np.linalg.norm(ends[:, None] - ends[None, :], axis=-1)  # (K, K, N)
    return {int(a): float(gaps[:, :, i].max()) for i, a in enumerate(agent_ids)}


def spread_text(spread: dict[int, float]) -> str:
    """``endpoint spread 1: 0.84 m, 2: 1.20 m`` for the printed summary line."""
    return "endpoint spread " + ", ".join(f"{a}: {d:.2f} m" for a, d in spread.items())
