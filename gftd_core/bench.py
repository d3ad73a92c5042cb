"""The paper's tables (I–IV, Fig. 4) as conditions, rows and result records (``gftd bench paper``).

A :class:`Condition` is one table row: a guidance spec and an optional corruption of the observed
history (and, for Table II, goals at the true endpoints). :func:`score_condition` scores a predictor
on a split's windows with K joint samples and, beside it, constant velocity under the same
corruption; :func:`run_tables` runs conditions over splits and writes every row into one JSON
record as it finishes, the record ``benchmarks/report.py`` reads (``paper_<part>*.json``:
command, commit, machine, date, one row per condition and split). ``benchmarks/paper.py`` (the
study script with the extra knobs) and ``gftd bench paper`` (the presets) both run through here, so
the two write the same rows.

Each condition has two guidance specs: ``guidance``, chosen on val for the ``default`` policy, and
``published``, the paper's own terms at their default weights, which the ``paper`` preset samples
(:func:`condition_guidance`): Algorithm 1 as published is the method and its guidance together.

A row run on the ``test`` part records ``test_runs``: how many times this record has scored that
condition on that split (1 on the first run; unknown, None, when an earlier row of the record
did not count).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import platform
import resource
import shlex
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gftd_core.data.batching import Batch
from gftd_core.data.windows import OBS_LEN, Window
from gftd_core.eval.evaluation import evaluate
from gftd_core.eval.journal import Journal
from gftd_core.host.loading import Registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.host.spec import build_corruptions, resolved_guidance
from gftd_core.predict.baselines import ConstantVelocity
from gftd_core.predict.build import build_predictor
from gftd_core.predict.policy import SamplingPolicy
from gftd_core.predict.predictor import DiffusionPredictor

PAPER_POLICY = "paper"
"""The preset whose rows take each condition's ``published`` guidance."""


@dataclass(frozen=True)
class Condition:
    """One table row: its table, guidance (chosen on val for ``default``), corruption, whether goals are
    the true endpoints, a temperature for every window (None: the policy's rules) and the paper's own
    guidance (``published``, sampled under the ``paper`` preset)."""

    table: str
    guidance: str
    corruption: str | None = None
    oracle_goals: bool = False
    temperature: float | None = None
    published: str = "rec"


CONDITIONS: dict[str, Condition] = {
    "pred": Condition("I", "gauss:weight=0.05"),  # chosen on val, as every guidance below
    "repaint": Condition("I", "rec:weight=0.05,repaint", published="rec,repaint"),
    # the soft goal energy at its defaults (paper Table II; the paper's term keeps no clearance); goalpin is a
    # hard projection
    "goal": Condition("II", "rec,goal", oracle_goals=True, published="rec,goal:clearance=0"),
    "goalpin": Condition("II", "rec,goalpin", oracle_goals=True, published="rec,goalpin"),
    "noise0.05": Condition("III", "gauss:weight=0.1", "noise:sigma=0.05"),  # T: the predictor's rules
    "noise0.15": Condition("III", "gauss:weight=0.1", "noise:sigma=0.15"),
    "missing0.25": Condition("IV", "gauss:weight=0.1", "missing:ratio=0.25"),
    "missing0.5": Condition("IV", "gauss:weight=0.1", "missing:ratio=0.5"),
    "missing0.75": Condition("IV", "rec:per_agent=true", "missing:ratio=0.75"),  # chosen on val
}
for _sigma in (0.0, 0.05, 0.1, 0.15, 0.2):
    _noise = f"noise:sigma={_sigma}" if _sigma else None
    CONDITIONS[f"fig4_gftd_{_sigma}"] = Condition("fig4", "gauss:weight=0.1", _noise)
    CONDITIONS[f"fig4_repaint_{_sigma}"] = Condition("fig4", "rec:weight=0.05,repaint", _noise, published="rec,repaint")

TABLES = ("pred", "repaint", "goal", "goalpin", "noise0.05", "noise0.15", "missing0.25", "missing0.5", "missing0.75")
"""The conditions of Tables I–IV, the default of ``gftd bench paper`` and ``benchmarks/paper.py``."""


def condition_guidance(cond: Condition, policy_name: str | None) -> Condition:
    """The condition as sampled under a policy: with the paper's own guidance (``published``) under the
    ``paper`` preset, else with the val-chosen one."""
    return replace(cond, guidance=cond.published) if policy_name == PAPER_POLICY else cond


class OracleGoals:
    """Goal guidance towards each agent's true final position (paper Table II): the goals handed to
    the predictor are the last frame of each window's ground truth, which only the goal terms read."""

    def __init__(self, predictor: DiffusionPredictor) -> None:
        self.predictor = predictor

    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> torch.Tensor:
        """``(W, K, N, 12, 2)`` futures sampled with the goals at the true endpoints."""
        world, _ = self.predictor.sample(batch, samples, generator, batch.world[:, :, -1], batch.agent_mask)
        return world[:, :, :, OBS_LEN:]


def subset(windows: list[Window], limit: int | None, seed: int = 0) -> list[Window]:
    """A fixed random subset of ``limit`` windows (all when None), in the original order: the same
    windows for every condition, policy and run with the same ``seed``."""
    if limit is None or limit >= len(windows):
        return windows
    keep = np.sort(np.random.default_rng(seed).choice(len(windows), limit, replace=False))
    return [windows[i] for i in keep]


def split_windows(
    regs: Registries, split: str, part: str, limit: int | None, min_agents: int = 1, root: str | None = None
) -> list[Window]:
    """The ``part`` windows of a split with at least ``min_agents`` agents, subset to ``limit`` (:func:`subset`);
    ``root``: the data root (None: ``GFTD_DATA_ROOT`` or the default)."""
    source = regs.dataset.create("eth_ucy", root=root, split=split)
    windows = [w for w in source.windows(part) if w.n_agents >= min_agents]
    return subset(windows, limit)


def make_predictor(
    cond: Condition,
    split: str,
    policy: SamplingPolicy,
    regs: Registries,
    *,
    checkpoint: str = "{split}",
    steps: int | None = None,
    options: SamplerOptions | None = None,
    select: str | None = None,
    dense: bool = False,
    compile: bool = False,
    **fields: Any,
) -> DiffusionPredictor:
    """The split's model (``checkpoint`` with ``{split}`` filled in) under ``policy`` with the condition's
    guidance (:func:`condition_guidance` picks it per policy), a temperature for every window where the
    condition sets one (``options`` can too), and ``fields`` overriding single policy settings.
    ``dense``: the paper's graph, every pair of agents, whatever the model's interaction radius;
    ``compile``: the denoiser called through ``torch.compile``."""
    if cond.temperature is not None:
        options = SamplerOptions(temperature=cond.temperature) if options is None else options
    predictor = build_predictor(
        checkpoint.format(split=split), cond.guidance, steps=steps, options=options, select=select,
        registries=regs, policy=policy, compile=compile, **fields,
    )  # fmt: skip
    if dense:
        denoiser = predictor.model.denoiser
        denoiser.params = denoiser.params.model_copy(update={"radius": None})
    return predictor


def score_condition(
    label: str,
    cond: Condition,
    split: str,
    predictor: DiffusionPredictor,
    windows: Sequence[Window],
    regs: Registries,
    *,
    samples: int = 20,
    seed: int = 0,
    select: str | None = None,
    shard: tuple[int, int] = (0, 1),
    journal: Journal | None = None,
) -> dict[str, Any]:
    """One result row: the predictor's metrics on ``windows`` (K = ``samples``) and constant velocity's
    (one sample), both under the condition's corruption, the compute seconds and the settings sampled
    with. ``journal`` keeps and resumes the predictor's batches (:mod:`~gftd_core.eval.journal`)."""
    chosen, corruption = _sampled(cond, predictor, regs)
    ours = evaluate(chosen, windows, samples=samples, seed=seed, corruption=corruption, shard=shard, journal=journal)
    cv = evaluate(ConstantVelocity(), windows, samples=1, seed=seed, corruption=corruption, shard=shard)
    options, policy = predictor.sampler.options, predictor.policy
    return {
        "condition": label,
        "table": cond.table,
        "split": split,
        "guidance": cond.guidance,
        "guidance_params": resolved_guidance(cond.guidance, regs),
        "corruption": cond.corruption,
        "seconds": ours.seconds,
        "resumed_batches": ours.resumed_batches,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "processes": shard[1],
        "step_counts": predictor.step_counts,
        "temperature": options.tau,
        "noisy_temperature": policy.noisy_temperature,
        "solo_temperature": policy.solo_temperature,
        "curve_std": policy.curve_std,
        "noisy_std": policy.noisy_std,
        "jacobian_snr": options.jacobian_snr,
        "min_snr": options.min_snr,
        "fast_jacobian": options.fast_jacobian,
        "agent_frame": policy.agent_frame,
        "select": select,
        "compile": predictor.compiled,
        "metrics": ours.metrics,
        "cv": cv.metrics,
    }


def _sampled(cond: Condition, predictor: DiffusionPredictor, regs: Registries) -> tuple[Any, list[Any] | None]:
    """What a condition evaluates: the predictor (with the true endpoints as goals for Table II) and the
    corruption of the observed history (None: none)."""
    chosen = OracleGoals(predictor) if cond.oracle_goals else predictor
    return chosen, build_corruptions(cond.corruption, regs) or None


def row_journal(root: Path, label: str, cond: Condition, split: str, predictor: DiffusionPredictor) -> Journal:
    """The journal of one row under ``root``: its folder named by row and split, its key the row's
    condition (guidance included), the predictor's policy, sampler options and compilation (compiled and
    eager batches agree to float rounding only), and the code: its commit (which fixes the bundled
    checkpoints) and, in a tree with uncommitted changes, a hash of them."""
    key = {
        "row": label,
        "split": split,
        "condition": asdict(cond),
        "policy": predictor.policy.model_dump(mode="json"),
        "options": repr(predictor.sampler.options),
        "compile": predictor.compiled,
        "commit": commit(),
        "changes": uncommitted_changes(),
    }
    return Journal(root / f"{label}@{split}", key)


def machine() -> dict[str, Any]:
    """The machine a record was made on (platform, CPU, Python and torch versions, threads, load) and how
    fast it ran then (:func:`speed_probe`)."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "load_average_1min": os.getloadavg()[0],
        "speed_probe": speed_probe(),
    }


def speed_probe(seconds: float = 0.1) -> dict[str, float]:
    """This machine's speed now at the sampler's two kinds of work, on one thread, ``seconds`` each.

    ``matmul_gflops``: a ``(720, 128) @ (128, 128)`` product, a node layer of a 36-agent window at K = 20;
    ``sigmoid_gvalues``: ``sigmoid`` over 2²⁰ float32 values (billions a second), the edge layer's
    elementwise kind. A shared VM's speed drifts by tens of percent within hours, so timings of two records
    compare only as far as their probes agree.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a, b, x = torch.randn(720, 128), torch.randn(128, 128), torch.randn(1 << 20)
        rates = {
            "matmul_gflops": _rate(lambda: a @ b, 2 * 720 * 128 * 128, seconds) / 1e9,
            "sigmoid_gvalues": _rate(lambda: torch.sigmoid(x), x.numel(), seconds) / 1e9,
        }
    finally:
        torch.set_num_threads(threads)
    return {key: round(value, 2) for key, value in rates.items()}


def _rate(work: Callable[[], Any], units: float, seconds: float) -> float:
    """Units a second of ``work``: calls repeated for about ``seconds`` after one untimed call."""
    work()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        work()
        calls += 1
    return units * calls / elapsed


CODE_PATHS = (":/", ":(top,exclude)benchmarks/results")
"""What ``+dirty`` and a journal's key look at: every tracked file but the result records, which the runs
themselves write (a record written earlier in a session does not make the code of the next one dirty)."""


def commit() -> str:
    """The git commit of the working directory (``+dirty`` with uncommitted changes to tracked files of
    :data:`CODE_PATHS`; ``unknown`` outside a repository)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip() + ("+dirty" if uncommitted_changes() is not None else "")


def uncommitted_changes() -> str | None:
    """A SHA-256 of ``git diff HEAD`` over :data:`CODE_PATHS` (the tracked code's uncommitted changes); None for
    a clean tree or outside a repository."""
    try:
        out = subprocess.run(["git", "diff", "HEAD", "--", *CODE_PATHS], capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return hashlib.sha256(out.stdout).hexdigest() if out.stdout else None


def header(command: Sequence[str]) -> dict[str, Any]:
    """Command, commit, machine and date of a run, the keys every result record starts with."""
    return {
        "command": shlex.join(command),  # quoted where needed, so that it can be pasted back
        "commit": commit(),
        "machine": machine(),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }


def load_record(path: Path) -> dict[str, Any]:
    """The record at ``path``, or an empty one (``rows: []``): a record gathers the rows of several runs."""
    return json.loads(path.read_text()) if path.exists() else {"rows": []}


def add_row(record: dict[str, Any], row: dict[str, Any], part: str) -> dict[str, Any]:
    """``row`` in ``record`` in place of the row of the same condition and split; on the test part it
    counts ``test_runs`` on from the row it replaces. Returns the row as stored."""
    key = (row["condition"], row["split"])
    previous = next((r for r in record["rows"] if (r["condition"], r["split"]) == key), None)
    if part == "test":
        before = None if previous is None else previous.get("test_runs")
        row = {**row, "test_runs": 1 if previous is None else (before + 1 if isinstance(before, int) else None)}
    record["rows"] = [r for r in record["rows"] if (r["condition"], r["split"]) != key] + [row]
    return row


def write_record(path: Path, record: dict[str, Any]) -> Path:
    """Write ``record`` as JSON to ``path`` (its folder created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1))
    return path


def row_line(name: str, row: dict[str, Any]) -> str:
    """One printed line of a finished row: condition, split, guidance, minJADE/minJFDE, constant velocity's,
    the time."""
    m, c = row["metrics"], row["cv"]
    return (
        f"{name:>14} {row['split']:>6} {row['guidance']:<28} {m['min_jade']:.3f}/{m['min_jfde']:.3f} "
        f"(cv {c['min_jade']:.3f}/{c['min_jfde']:.3f}) {row['seconds']:.0f}s"
    )


def run_tables(
    rows: Sequence[tuple[str, str, Condition]],
    splits: Sequence[str],
    predictor_for: Callable[[Condition, str], DiffusionPredictor],
    windows_for: Callable[[str], list[Window]],
    path: Path,
    record: dict[str, Any],
    regs: Registries,
    *,
    part: str,
    samples: int = 20,
    seed: int = 0,
    select: str | None = None,
    shard: tuple[int, int] = (0, 1),
    journal: Path | None = None,
    extra: dict[str, Any] | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Score each ``(name, label, condition)`` of ``rows`` on each split and write ``record`` to ``path``
    after every row (a stopped run keeps what finished).

    ``label`` is the row's name in the record (``name`` with the tags of its settings, and ``@select=...`` added
    here for a ``select`` run, so that its rows never stand in for the plain ones); ``extra`` is
    added to each row (``policy``, say). Only the lead process (``shard[0] == 0``) writes and prints;
    under ``torchrun`` the others score their share of the batches. ``journal``: a folder where each
    row keeps its finished batches (:func:`row_journal`), so that a stopped run resumes within the row;
    a row's journal is removed once the row is written. An independent process given ``shard`` (no
    process group) only fills the journals: a later run with ``shard = (0, 1)`` writes the rows. Returns
    the record.
    """
    lead = shard[0] == 0
    for name, label, cond in rows:
        label += f"@select={select}" if select else ""
        for split in splits:
            predictor = predictor_for(cond, split)
            windows = windows_for(split)
            kept = None if journal is None else row_journal(journal, label, cond, split, predictor)
            row = score_condition(
                label, cond, split, predictor, windows, regs,
                samples=samples, seed=seed, select=select, shard=shard, journal=kept,
            )  # fmt: skip
            if not lead or not row["metrics"]:  # a shard of its own (no process group) has no metrics to write
                continue
            row = add_row(record, {**row, **(extra or {}), "command": record["command"]}, part)
            write_record(path, record)
            if kept is not None:
                kept.remove()
            echo(row_line(name, row))
    return record
