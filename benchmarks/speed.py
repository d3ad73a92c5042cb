"""Sampling speed of guided prediction (issue 6), written to benchmarks/results/speed.{json,md}.

Measures, in one run on this machine: time per window for K=20 with ``rec``
guidance at N = 1, 6, 26, 60 agents; guided and unguided cost per step; the
denoiser's achieved FLOP/s (counted by torch's FlopCounterMode on one guided
step) against the fp32 matrix-multiply rate measured here; the default against the full
Jacobian (the previous default), the exact guidance gradient at every step (Alg. 1) and the
default through ``torch.compile`` (``Sampler(compile=True)``); scaling
in K and N; with ``--dense``, the plain dense per-edge denoiser under Alg. 1 on the model's
full schedule ("before"); and, with ``--full``, wall time and peak memory of a five-scene K=20
test evaluation of the ``default`` policy (:func:`full_evaluation`).

    python benchmarks/speed.py [--checkpoint eth] [--steps 50] [--full] [--processes 2] [--threads 1] [--reps 3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import _record
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from gftd_core.data.batching import collate
from gftd_core.data.windows import Window
from gftd_core.eval.evaluation import EVAL_MAX_AGENTS
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.model.checkpoint import load_model
from gftd_core.model.edge_kernels import COMPILE_ENV
from gftd_core.predict.policy import SamplingPolicy
from gftd_core.predict.predictor import DiffusionPredictor


def synthetic_window(n: int, seed: int = 0) -> Window:
    """``n`` walkers on random straight lines at ~1.2 m/s (timing does not depend on values)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-8, 8, (n, 1, 2))
    heading = rng.uniform(0, 2 * np.pi, (n, 1))
    vel = 1.2 * np.stack([np.cos(heading), np.sin(heading)], -1) * 0.4
    traj = start + vel * np.arange(20)[None, :, None]
    return Window("synthetic", 70, np.arange(n), traj, np.arange(20) * 10)


def matmul_rate(size: int = 1024, reps: int = 20) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * size**3 * reps / (time.perf_counter() - start)


def time_window(
    predictor: DiffusionPredictor, n: int, k: int, reps: int = 2, env: dict | None = None, windows: int = 1
) -> float:
    """:func:`time_interleaved` for one predictor, with the environment variables ``env`` set meanwhile."""
    with mock.patch.dict(os.environ, env or {}):
        return time_interleaved([predictor], n, k, reps, windows)[0]


def time_interleaved(predictors: list[DiffusionPredictor], n: int, k: int, reps: int, windows: int = 1) -> list[float]:
    """Best of ``reps`` wall times per window of each predictor on a batch of ``windows`` ``n``-agent windows,
    ``k`` samples, their calls taking turns (so a drift of the machine's speed reaches all alike); one untimed
    call each first (first-call allocations; a compiled predictor traces there)."""
    batch = collate([synthetic_window(n, seed) for seed in range(windows)])
    for predictor in predictors:
        predictor.predict(batch, k, torch.Generator().manual_seed(reps))
    best = [float("inf")] * len(predictors)
    for r in range(reps):
        for i, predictor in enumerate(predictors):
            start = time.perf_counter()
            predictor.predict(batch, k, torch.Generator().manual_seed(r))
            best[i] = min(best[i], (time.perf_counter() - start) / windows)
    return best


def guided_step_flops(predictor: DiffusionPredictor, n: int, k: int) -> float:
    """FLOPs of one guided step: 2 x the forward's matmul FLOPs (counted by torch).

    The backward to z_t costs about the forward's matmul FLOPs again (gftd_core/model/gat.py
    docstring; the fast Jacobian's a little less, no edge read-outs); torch's counter cannot follow
    the custom backward, so it counts the forward.
    """
    model = predictor.model
    batch = collate([synthetic_window(n)])
    cond = model.denoiser.prepare(model.context(batch), k)
    z = torch.randn(k, n, model.pca.k)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model.denoiser(z, torch.full((k,), 50), cond)
    return 2.0 * float(counter.get_total_flops())


def dense_predictor(model, terms, denoiser=None) -> DiffusionPredictor:
    """The same weights evaluated by the plain per-edge dense reference under Alg. 1, all trained steps ("before");
    ``denoiser`` in place of the row-by-row reference (``startup.py``: the batched one)."""
    from gftd_core.host.denoiser import Denoiser
    from gftd_core.testing.gat_reference import dense_reference

    class Dense(Denoiser):
        latent_dim = model.denoiser.latent_dim

        def prepare(self, context, samples):
            return context.edges.repeat_interleave(samples, 0)

        def forward(self, z, t, edges):
            return torch.stack([dense_reference(model.denoiser, z[b], t[b], edges[b]) for b in range(z.shape[0])])

    dense = type(model)(denoiser or Dense(), model.pca, model.schedule)
    return DiffusionPredictor(dense, terms, steps=model.schedule.steps, options=ALGORITHM_1)


GFTD = (sys.executable, "-c", "from gftd_core.cli.app import main; main()")
"""The ``gftd`` command line, run by this interpreter."""


def full_evaluation(processes: int, name: str) -> dict:
    """Five test splits, K=20, the ``default`` policy's ``pred`` row, as ``benchmarks/headline.sh`` runs it.

    ``processes`` one-thread ``gftd bench paper --shard I/P`` processes sample alternate batches into a
    scratch journal, then the composing run writes the record (``results/NAME.json``; the default name is
    outside the report's ``paper_test*`` tables, whose rows stay those of ``headline.sh``). Returns the
    wall time of the whole, the per-split compute seconds and metrics, and the largest peak RSS of one
    process.
    """
    with tempfile.TemporaryDirectory() as scratch:
        command = [*GFTD, "bench", "paper", "--policy", "default", "--part", "test", "--conditions", "pred",
                   "--threads", "1", "--out", scratch, "--name", name]  # fmt: skip
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        start = time.perf_counter()
        shards = [subprocess.Popen([*command, "--shard", f"{i}/{processes}"], env=env) for i in range(processes)]
        if any(shard.wait() for shard in shards):
            raise SystemExit("speed.py: a shard of the full evaluation failed")
        subprocess.run(command, check=True, env=env)
        out: dict = {"total_seconds": time.perf_counter() - start, "processes": processes, "policy": "default"}
        record = json.loads((Path(scratch) / f"{name}.json").read_text())
    (_record.RESULTS / f"{name}.json").write_text(json.dumps(record, indent=1) + "\n")
    out.update(_record.STARTED)
    out["command"] = " ".join(["gftd", *command[len(GFTD) :]]).replace(scratch, "SCRATCH")
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    for row in record["rows"]:
        out[row["split"]] = {"seconds": row["seconds"], **{k: row["metrics"][k] for k in ("min_jade", "min_jfde")}}
    return out


ALGORITHM_1 = SamplerOptions(jacobian_snr=math.inf, fast_jacobian=False)
"""The exact guidance gradient through the denoiser at every guided step."""

PREVIOUS_DEFAULT = SamplerOptions(jacobian_snr=4.0, fast_jacobian=False)
"""The default before the fast Jacobian: the exact Jacobian, ε held fixed from SNR 4."""


def _jacobian_words(rec: dict) -> str:
    """How the default guidance differentiates through the denoiser, in words."""
    which = "node-path (fast) Jacobian" if rec.get("fast_jacobian") else "exact Jacobian"
    snr = rec["jacobian_snr"]
    return which if math.isinf(snr) else f"{which} below SNR {snr:g}, with ε held fixed from there"


def _dense_words(rec: dict) -> str:
    """What the dense column holds, where the run timed it (``--dense``)."""
    if not rec.get("dense_steps"):
        return " Dense (before): not timed in this run (`--dense`)."
    return f" Dense (before): the plain per-edge denoiser under Alg. 1 with all {rec['dense_steps']} trained steps."


def markdown(rec: dict) -> str:
    lines = [
        f"# Sampling speed\n\n`{rec['command']}` at {rec['commit']} on {rec['date']}; "
        f"{rec['machine']['cpu_count']} cores, torch threads {rec['machine']['torch_threads']}, "
        f"{rec['steps']} steps, K=20, `rec` guidance.\n",
        f"fp32 matmul rate: {rec['matmul_gflops']:.1f} GFLOP/s\n",
        f"Guided: the default: guidance through the denoiser's {_jacobian_words(rec)}. Previous default: the "
        "exact Jacobian, with ε held fixed from SNR 4. Exact: the exact Jacobian at every step (Alg. 1)."
        + _dense_words(rec)
        + " × FLOP floor: the guided time against its FLOPs at the matmul rate above. Compiled: the default"
        " through `torch.compile` (`Sampler(compile=True)`), timed after one untimed call that traces it, its calls"
        " and the guided default's taking turns.\n",
        "| N | guided s/window | unguided s/window | guided/unguided | previous default s/window | exact s/window | "
        "exact/unguided | guided, eager edge layer | dense (before) s/window | GFLOP/s | × FLOP floor | "
        "guided, compiled s/window | compiled × FLOP floor |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rec["per_n"]:
        cells = [f"{row[k]:.3f}" if row.get(k) is not None else "-" for k in ("previous_default_s", "guided_exact_s")]
        dense = f"{row['dense_s']:.2f}" if row.get("dense_s") is not None else "-"
        ratio = f"{row['guided_exact_s'] / row['unguided_s']:.2f}" if "guided_exact_s" in row else "-"
        floor = rec["matmul_gflops"] / row["gflops"]
        compiled = (
            f"{row['guided_compiled_s']:.3f} | {rec['matmul_gflops'] / row['compiled_gflops']:.2f}"
            if "compiled_gflops" in row
            else "- | -"
        )
        lines.append(
            f"| {row['n']} | {row['guided_s']:.3f} | {row['unguided_s']:.3f} | "
            f"{row['guided_s'] / row['unguided_s']:.2f} | {cells[0]} | {cells[1]} | {ratio} | "
            f"{row['guided_eager_s']:.3f} | {dense} | {row['gflops']:.1f} | {floor:.2f} | {compiled} |"
        )
    batched = [row for row in rec["per_n"] if "batched_guided_s" in row]
    if batched:
        lines += [
            "",
            f"In evaluation batches (as `evaluate` forms them: up to {EVAL_MAX_AGENTS} padded agents):",
            "",
            "| N | windows a batch | guided s/window | unguided s/window | guided/unguided |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['n']} | {r['batch_windows']} | {r['batched_guided_s']:.4f} | {r['batched_unguided_s']:.4f} | "
            f"{r['batched_guided_s'] / r['batched_unguided_s']:.2f} |"
            for r in batched
        ]
    lines += ["", "| K (N=6) | guided s/window |", "|---|---|"]
    lines += [f"| {k} | {s:.3f} |" for k, s in rec["per_k"].items()]
    if "full" in rec:
        f = rec["full"]
        lines += [
            "",
            f"Full five-scene test evaluation ({f['processes']} processes x 1 thread, the `default` policy's "
            f"`pred` row, `gftd bench paper --shard`; run {f.get('date', rec['date'])} "
            f"at {f.get('commit', rec['commit'])}): "
            f"{f['total_seconds']:.0f} s wall, peak RSS {f['peak_rss_mib']:.0f} MiB per process",
            "",
            "| split | seconds | minJADE | minJFDE |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {s} | {f[s]['seconds']:.0f} | {f[s]['min_jade']:.3f} | {f[s]['min_jfde']:.3f} |"
            for s in ("eth", "hotel", "univ", "zara1", "zara2")
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="eth")
    parser.add_argument("--steps", type=int, default=None, help="of the timed calls (--full: the policy's)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dense", action="store_true", help="also time the dense per-edge reference")
    parser.add_argument("--full", action="store_true", help="also run the five-scene test evaluation")
    parser.add_argument("--processes", type=int, default=2, help="shard processes of the full evaluation")
    parser.add_argument("--full-name", default="speed_full_test_pred", help="result file of the full evaluation")
    parser.add_argument("--name", default="speed")
    parser.add_argument("--reps", type=int, default=3, help="calls of the guided default, eager and compiled, in turn")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    model, _ = load_model(args.checkpoint, regs)
    steps = args.steps or min(SamplingPolicy.preset("default").steps, model.schedule.steps)
    rec_term = [regs.guidance.create("rec")]
    guided = DiffusionPredictor(model, rec_term, steps=steps)
    exact = DiffusionPredictor(model, rec_term, steps=steps, options=ALGORITHM_1)
    before = DiffusionPredictor(model, rec_term, steps=steps, options=PREVIOUS_DEFAULT)
    unguided = DiffusionPredictor(model, None, steps=steps)
    compiled = DiffusionPredictor(model, rec_term, steps=steps, compile=True)
    record = {
        **_record.header(),
        "steps": steps,
        "jacobian_snr": guided.sampler.options.jacobian_snr,
        "fast_jacobian": guided.sampler.options.fast_jacobian,
        "dense_steps": model.schedule.steps if args.dense else None,
        "checkpoint": args.checkpoint,
        "matmul_gflops": matmul_rate() / 1e9,
    }
    record["per_n"] = []
    for n in (1, 6, 26, 60):
        row = {"n": n, "unguided_s": time_window(unguided, n, 20)}
        row["guided_s"], row["guided_compiled_s"] = time_interleaved([guided, compiled], n, 20, args.reps)
        row["guided_exact_s"] = time_window(exact, n, 20)
        row["previous_default_s"] = time_window(before, n, 20)
        row["batch_windows"] = max(1, EVAL_MAX_AGENTS // n)  # as evaluate() batches them
        row["batched_guided_s"] = time_window(guided, n, 20, windows=row["batch_windows"])
        row["batched_unguided_s"] = time_window(unguided, n, 20, windows=row["batch_windows"])
        row["guided_eager_s"] = time_window(guided, n, 20, env={COMPILE_ENV: "0"})
        if args.dense and n <= 26:
            row["dense_s"] = time_window(dense_predictor(model, rec_term), n, 20, reps=1)
        record["per_n"].append(row)
        print(row, flush=True)
    record["per_k"] = {k: time_window(guided, 6, k) for k in (1, 5, 10, 20, 40)}
    for row in record["per_n"]:  # last: compiled kernels run slower after FlopCounterMode has seen them
        flops = guided_step_flops(guided, row["n"], 20) * steps
        row["gflops"] = flops / row["guided_s"] / 1e9
        row["compiled_gflops"] = flops / row["guided_compiled_s"] / 1e9
    previous = _record.RESULTS / f"{args.name}.json"
    if args.full:
        record["full"] = full_evaluation(args.processes, args.full_name)
    elif previous.exists() and "full" in json.loads(previous.read_text()):
        last = json.loads(previous.read_text())  # the full evaluation is kept from the last --full run
        record["full"] = {"date": last["date"], "commit": last["commit"], **last["full"]}
    path = _record.write(args.name, record, markdown(record))
    print(markdown(record))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
