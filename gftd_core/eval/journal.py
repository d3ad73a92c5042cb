"""A folder of per-batch evaluation results, so that a stopped evaluation resumes where it stopped.

:func:`~gftd_core.eval.evaluation.evaluate` seeds every batch from ``(seed, batch index)``, so a batch's
per-window values do not depend on which process computed it, or when. A :class:`Journal` keeps them:
one ``batch_NNNNN.npz`` per finished batch (written to a temporary file and renamed, so a killed
process leaves either the whole batch or nothing) beside ``key.json``, the description of the run.
A later evaluation with the same key loads the finished batches instead of sampling them again;
one with another key is refused, naming the field that differs, so results of two runs never mix.
Independent processes given ``shard = (i, n)`` fill one journal between them; a run with
``shard = (0, 1)`` then finds every batch there and only composes the metrics.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from gftd_core.host.errors import DataError


class Journal:
    """The finished batches of one evaluation, in ``folder`` (created by :meth:`open`), for the run that
    ``key`` describes (the caller's part: model, policy, condition, commit)."""

    def __init__(self, folder: str | os.PathLike[str], key: dict[str, Any]) -> None:
        self.folder = Path(folder)
        self.key = dict(key)

    def open(self, evaluation: dict[str, Any]) -> None:
        """Add the evaluation's own settings (windows, seed, batches) to the key, then write ``key.json``
        or check that the one there describes this run."""
        self.key = json.loads(json.dumps({**self.key, **evaluation}, sort_keys=True, default=str))
        path = self.folder / "key.json"
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            if not path.exists():
                _replace(path, json.dumps(self.key, indent=1, sort_keys=True).encode())
                return
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: cannot use the journal ({exc})") from None
        differ = sorted(k for k in set(stored) | set(self.key) if stored.get(k) != self.key.get(k))
        if differ:
            raise DataError(f"{self.folder}: journal of another run (differs in {', '.join(differ)}); remove it")

    def _batch(self, index: int) -> Path:
        return self.folder / f"batch_{index:05d}.npz"

    def load(self, index: int, chunk: list[int]) -> tuple[dict[str, np.ndarray], float] | None:
        """Batch ``index``'s per-window values and compute seconds, or None when it has not finished.

        A stored batch over other windows than ``chunk`` is a :class:`DataError` (the key should have
        caught it)."""
        path = self._batch(index)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as stored:
                arrays = {k: stored[k] for k in stored.files}
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: unreadable journal entry ({exc}); remove it") from None
        if arrays.pop("chunk").tolist() != list(chunk):
            raise DataError(f"{path}: journal entry of other windows; remove {self.folder}")
        return arrays, float(arrays.pop("seconds"))

    def save(self, index: int, chunk: list[int], values: dict[str, np.ndarray], seconds: float) -> None:
        """Keep batch ``index``: its windows ``chunk``, their values and the seconds it took."""
        arrays = {**values, "chunk": np.asarray(chunk, dtype=np.int64), "seconds": np.asarray(seconds)}
        path = self._batch(index)
        try:
            tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
            with tmp.open("wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, path)
        except OSError as exc:
            raise DataError(f"{path}: cannot write the journal entry ({exc.strerror or exc})") from None

    def remove(self) -> None:
        """Delete the journal (once its result is written elsewhere)."""
        shutil.rmtree(self.folder, ignore_errors=True)


def _replace(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)
