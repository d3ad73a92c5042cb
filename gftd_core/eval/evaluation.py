"""The evaluation path: predictors, best-of-K joint metrics, stored predictions (paper §V-A).

A predictor implements :class:`Predictor`; :func:`evaluate` feeds it padded
batches of windows (grouped by agent count), scores its ``K`` samples with
:class:`~gftd_core.eval.metrics.MetricAccumulator` and optionally keeps the
predictions for :func:`save_predictions` (compressed ``.npz``, no pickle) and
:func:`export_harness` (the folder layout of the public joint-metrics harness
of Weng et al., github.com/ericaweng/joint-metrics-matter).

Determinism: a corruption is applied to each window with its own generator
seeded from ``(seed, window index)``, so the corrupted observation does not
depend on the batch size or on the method; the predictor gets one generator
per batch, seeded from ``(seed, batch index)``, so sharding batches across
processes gives the same samples as one process. That generator is a CPU one
(:func:`~gftd_core.host.runtime.generator_for`) whatever device the predictor
samples on, and predictions are scored on the host: a seed gives the same
metrics on every device, up to float rounding.

Speed: batches hold at most :data:`EVAL_MAX_AGENTS` padded agents. A guided step keeps
``(B, N, N, H)`` edge tensors alive; past a few tens of MB each they no longer stay in cache
and every step faults in fresh pages, so small batches are faster per window.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from gftd_core.data.batching import Batch, Corruption, bucket_batches, collate
from gftd_core.data.windows import OBS_LEN, PRED_LEN, Window
from gftd_core.eval.journal import Journal
from gftd_core.eval.metrics import COLLISION_RADIUS, JOINT, MetricAccumulator, marginal_errors
from gftd_core.host.errors import DataError, SamplingError
from gftd_core.host.runtime import generator_for

EVAL_MAX_AGENTS = 64
"""Padded agent slots per evaluation batch (``len(batch) × largest N``; a lone window always fits): larger
batches amortise per-call overhead, smaller ones keep a batch's edge layer in cache (docs/choices.md,
"Evaluation batches")."""


class Predictor(Protocol):
    """Anything that predicts ``K`` joint futures for a batch of windows."""

    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> Tensor:
        """``(W, K, N, 12, 2)`` future positions in world metres (padding ignored)."""
        ...


@dataclass
class EvalResult:
    """Metrics of one evaluation, per-window values and (optionally) the predictions.

    Lists are in the order of the evaluated windows: ``predictions[i]``
    ``(K, N_i, 12, 2)``, ``histories[i]`` ``(N_i, 8, 2)`` the observation the
    predictor saw, ``history_masks[i]`` ``(N_i, 8)``.
    """

    metrics: dict[str, float]
    windows: list[Window]
    samples: int
    seed: int
    per_window: dict[str, np.ndarray]
    predictions: list[np.ndarray] | None = None
    histories: list[np.ndarray] | None = None
    history_masks: list[np.ndarray] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    resumed_batches: int = 0


def corruption_seeds(seed: int, count: int) -> list[int]:
    """One independent 64-bit seed per window index, derived from ``seed``."""
    children = np.random.SeedSequence(int(seed)).spawn(count)
    return [int(child.generate_state(1, dtype=np.uint64)[0]) for child in children]


def _check_prediction(pred: Tensor, batch: Batch, samples: int) -> Tensor:
    expected = (batch.size, samples, batch.max_agents, PRED_LEN, 2)
    if tuple(pred.shape) != expected:
        raise ValueError(f"predictor returned shape {tuple(pred.shape)}, expected {expected}")
    pred = pred.detach().cpu()  # scored on the host, whatever device the predictor sampled on
    if not torch.isfinite(pred[batch.agent_mask.unsqueeze(1).expand(pred.shape[:3])]).all():
        raise SamplingError(f"predictor returned non-finite positions for a batch of {batch.size} windows")
    return pred


PER_WINDOW = (*JOINT, "ade_sum", "fde_sum", "agents")


def _score(pred: Tensor, batch: Batch, radius: float) -> dict[str, Tensor]:
    """Per-window values of one batch: joint metrics, collisions, marginal sums, agent count."""
    values = MetricAccumulator(radius=radius).update(pred, batch.future, batch.agent_mask)
    ade, fde = marginal_errors(pred.double(), batch.future.double(), batch.agent_mask)
    values.update(ade_sum=ade.sum(-1), fde_sum=fde.sum(-1), agents=batch.agent_mask.sum(-1).double())
    return values


def _metrics(per_window: dict[str, np.ndarray]) -> dict[str, float]:
    """Unweighted means over windows (joint), agent-weighted means (marginal); see :mod:`~gftd_core.eval.metrics`."""
    agents = float(per_window["agents"].sum())
    out = {k: float(per_window[k].mean()) for k in JOINT}
    out.update(
        min_ade=float(per_window["ade_sum"].sum()) / agents,
        min_fde=float(per_window["fde_sum"].sum()) / agents,
    )
    out.update(windows=float(len(per_window["agents"])), agents=agents)
    return out


def _gather(per_window: dict[str, np.ndarray]) -> bool:
    """Sum the per-window arrays of all ranks in place (each rank filled its own windows); False when
    there is no process group to sum over."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
        return False
    nccl = dist.get_backend() == "nccl"  # NCCL reduces GPU tensors only
    for key, value in per_window.items():
        tensor = torch.from_numpy(value)
        tensor = tensor.cuda() if nccl else tensor
        dist.all_reduce(tensor)
        per_window[key] = tensor.cpu().numpy()
    return True


def evaluate(
    predictor: Predictor,
    windows: Sequence[Window],
    samples: int = 20,
    seed: int = 0,
    batch_size: int = 64,
    corruption: Corruption | Sequence[Corruption] | None = None,
    max_agents: int | None = EVAL_MAX_AGENTS,
    keep_predictions: bool = False,
    radius: float = COLLISION_RADIUS,
    shard: tuple[int, int] = (0, 1),
    journal: Journal | None = None,
) -> EvalResult:
    """Score ``predictor`` on ``windows`` with best-of-``samples`` metrics (see module doc).

    ``shard = (rank, world)`` evaluates every ``world``-th batch; under
    ``torch.distributed`` the per-window values are then summed across ranks,
    so every rank returns the metrics of the whole set, identical to one
    process (each batch has its own generator, seeded from ``(seed, batch)``); without a process group
    a shard's result has no metrics (its batches are in ``per_window`` and, given one, the journal).
    ``journal`` keeps each finished batch and loads the ones an earlier run finished
    (:mod:`~gftd_core.eval.journal`).
    """
    windows = list(windows)
    if not windows:
        raise DataError("evaluate: no windows to evaluate")
    if any(w.n_agents == 0 for w in windows):
        raise DataError("evaluate: a window has no agents")
    rank, world = shard
    if keep_predictions and (world > 1 or journal is not None):
        raise DataError("evaluate: keeping predictions is not supported with sharding or a journal")
    seeds = corruption_seeds(seed, len(windows)) if corruption is not None else None
    per_window = {k: np.zeros(len(windows)) for k in PER_WINDOW}
    kept: dict[str, list[Any]] = {
        "pred": [None] * len(windows),
        "hist": [None] * len(windows),
        "mask": [None] * len(windows),
    }
    chunks = bucket_batches(windows, batch_size, max_agents=max_agents)
    batch_seeds = corruption_seeds(seed + 1, len(chunks))
    if journal is not None:
        journal.open(_journal_fields(windows, chunks, samples, seed, radius))
    seconds, resumed = 0.0, 0
    for b, chunk in enumerate(chunks):
        if b % world != rank:
            continue
        done = None if journal is None else journal.load(b, chunk)
        if done is None:
            start = time.perf_counter()
            batch = collate(
                [windows[i] for i in chunk],
                corruption,
                seeds=None if seeds is None else [seeds[i] for i in chunk],
            )
            pred = _predict(predictor, batch, samples, batch_seeds[b])
            values = {key: value.numpy() for key, value in _score(pred, batch, radius).items()}
            done = values, time.perf_counter() - start
            if journal is not None:
                journal.save(b, chunk, *done)
            if keep_predictions:
                _keep(kept, pred, batch, [windows[i].n_agents for i in chunk], chunk)
        else:
            resumed += 1
        for key, value in done[0].items():
            per_window[key][chunk] = value
        seconds += done[1]
    whole = _gather(per_window) or world == 1
    metrics = _metrics(per_window) if whole else {}
    result = EvalResult(metrics, windows, samples, int(seed), per_window, seconds=seconds, resumed_batches=resumed)
    if keep_predictions:
        result.predictions, result.histories, result.history_masks = kept["pred"], kept["hist"], kept["mask"]
    return result


def _predict(predictor: Predictor, batch: Batch, samples: int, seed: int) -> Tensor:
    """The predictor's checked ``(W, K, N, 12, 2)`` futures of one batch, its generator seeded from ``seed``."""
    generator = generator_for(getattr(predictor, "device", None), seed % 2**63)
    return _check_prediction(predictor.predict(batch, samples, generator), batch, samples)


def _journal_fields(
    windows: list[Window], chunks: list[list[int]], samples: int, seed: int, radius: float
) -> dict[str, Any]:
    """What of an evaluation a journal's key must match: the windows (scene, frame, agents), their batches,
    K, the seed and the collision radius."""
    digest = hashlib.sha256()
    for w in windows:
        digest.update(f"{w.scene}|{w.frame}|{','.join(map(str, w.agent_ids.tolist()))};".encode())
    return {
        "windows": len(windows),
        "windows_sha256": digest.hexdigest(),
        "batches": [len(c) for c in chunks],
        "samples": samples,
        "seed": int(seed),
        "radius": radius,
    }


def _keep(kept: dict[str, list[Any]], pred: Tensor, batch: Batch, agents: list[int], chunk: list[int]) -> None:
    """Store one batch's predictions and observed histories under their window indices."""
    for row, (index, n) in enumerate(zip(chunk, agents, strict=True)):
        kept["pred"][index] = pred[row, :, :n].to(torch.float32).numpy()
        kept["hist"][index] = batch.history[row, :n].double().numpy()
        kept["mask"][index] = batch.history_mask[row, :n].numpy()


def _require_predictions(result: EvalResult) -> None:
    if result.predictions is None or result.histories is None or result.history_masks is None:
        raise DataError("no stored predictions: evaluate with keep_predictions=True")


def save_predictions(result: EvalResult, path: str | PathLike[str]) -> Path:
    """Write every window's observation, ground truth and K predictions to a compressed ``.npz``.

    Agents of all windows are stacked; window ``i`` owns rows
    ``agent_offsets[i]:agent_offsets[i+1]``. Arrays: ``scene`` (file names),
    ``frame`` (current frame ids), ``frame_ids`` ``(W, 20)``, ``agent_offsets``,
    ``agent_ids``, ``history`` ``(A, 8, 2)`` as observed, ``history_mask``,
    ``history_gt`` ``(A, 8, 2)``, ``future_gt`` ``(A, 12, 2)``, ``pred``
    ``(A, K, 12, 2)`` float32, ``meta`` (JSON string). Loads with ``allow_pickle=False``.
    """
    _require_predictions(result)
    ws = result.windows
    offsets = np.concatenate([[0], np.cumsum([w.n_agents for w in ws])]).astype(np.int64)
    meta = {"samples": result.samples, "seed": result.seed, "metrics": result.metrics, **result.info}
    arrays = {
        "scene": np.array([w.scene for w in ws], dtype=np.str_),
        "frame": np.array([w.frame for w in ws], dtype=np.int64),
        "frame_ids": np.stack([w.frames for w in ws]).astype(np.int64),
        "agent_offsets": offsets,
        "agent_ids": np.concatenate([w.agent_ids for w in ws]).astype(np.int64),
        "history": np.concatenate(result.histories).astype(np.float64),
        "history_mask": np.concatenate(result.history_masks).astype(bool),
        "history_gt": np.concatenate([w.history for w in ws]).astype(np.float64),
        "future_gt": np.concatenate([w.future for w in ws]).astype(np.float64),
        "pred": np.concatenate([p.transpose(1, 0, 2, 3) for p in result.predictions]).astype(np.float32),
        "meta": np.array(json.dumps(meta, sort_keys=True), dtype=np.str_),
    }
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")

    def write() -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tmp.open("wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)

    return _written(path, write, lambda: tmp.unlink(missing_ok=True))


def _written(path: Path, write: Callable[[], None], clean: Callable[[], None]) -> Path:
    """``write()`` (which renames a temporary file or folder onto ``path``); an OSError is a one-line
    :class:`DataError` naming ``path``; ``clean()`` removes what is left of the temporary either way."""
    try:
        write()
    except OSError as exc:
        raise DataError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        clean()
    return path


def _write_rows(path: Path, frames: np.ndarray, ids: np.ndarray, xy: np.ndarray, mask: np.ndarray) -> None:
    """Lines ``frame_id agent_id x y``, frame-major, for ``xy`` ``(N, T, 2)`` where ``mask`` ``(N, T)``."""
    lines = [
        f"{int(frames[t])} {int(ids[n])} {xy[n, t, 0]:.6f} {xy[n, t, 1]:.6f}"
        for t in range(xy.shape[1])
        for n in range(xy.shape[0])
        if mask[n, t]
    ]
    path.write_text("\n".join(lines) + "\n")


def export_harness(result: EvalResult, folder: str | PathLike[str], method: str) -> Path:
    """Write ``folder/method/{seq}/frame_{ffffff}/{obs,gt,sample_XXX}.txt`` for the public harness.

    ``seq`` is the scene file stem, ``ffffff`` the last observed (current) frame
    id; ``obs.txt`` holds the observed frames as the predictor saw them. The ``method`` folder is written
    beside itself and swapped in whole: a reader sees the previous export or the new one, never a mix.
    """
    _require_predictions(result)
    base = Path(folder) / method
    tmp = base.with_name(f".{method}.tmp-{os.getpid()}")
    old = base.with_name(f".{method}.old-{os.getpid()}")

    def write() -> None:
        shutil.rmtree(tmp, ignore_errors=True)
        _write_harness(result, tmp)
        if base.exists():
            base.rename(old)
        try:
            tmp.rename(base)
        except OSError:
            if old.exists():
                old.rename(base)  # the previous export stays
            raise

    def clean() -> None:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)

    return _written(base, write, clean)


def _write_harness(result: EvalResult, base: Path) -> None:
    """The harness layout of :func:`export_harness` under ``base``."""
    assert result.predictions is not None and result.histories is not None and result.history_masks is not None
    for i, w in enumerate(result.windows):
        out = base / w.seq / f"frame_{w.frame:06d}"
        out.mkdir(parents=True, exist_ok=True)
        obs_frames, fut_frames = w.frames[:OBS_LEN], w.frames[OBS_LEN:]
        _write_rows(out / "obs.txt", obs_frames, w.agent_ids, result.histories[i], result.history_masks[i])
        everyone = np.ones((w.n_agents, PRED_LEN), dtype=bool)
        _write_rows(out / "gt.txt", fut_frames, w.agent_ids, w.future, everyone)
        for k, sample in enumerate(result.predictions[i]):
            _write_rows(out / f"sample_{k:03d}.txt", fut_frames, w.agent_ids, sample, everyone)
