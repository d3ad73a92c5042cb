"""Micro-benchmark of the GAT denoiser (``gftd_core/model/gat.py``), run by hand, not in CI.

Times one denoiser call as the guided sampler makes it (paper Alg. 1: K samples of one window
per call, ``prepare`` once per run): the forward pass alone (no grad) and forward + backward to
``z_t`` (the guidance gradient), for W=1, samples=20 and N = 1, 6, 26, 60 agents, default config,
two threads. Prints a table and writes ``benchmarks/results/denoiser_speed.json``::

    python benchmarks/denoiser_speed.py [--reps 20] [--steps 100]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import torch

from gftd_core.host.denoiser import SceneContext
from gftd_core.model.gat import GATDenoiser, GATParams

AGENTS = (1, 6, 26, 60)
WINDOWS, SAMPLES, THREADS = 1, 20, 2
RESULTS = Path(__file__).resolve().parent / "results" / "denoiser_speed.json"


def time_ms(fn: Callable[[], object], reps: int, warmup: int) -> tuple[float, float]:
    """Median and minimum wall time of ``fn`` in milliseconds after ``warmup`` untimed calls.

    On a shared machine the minimum is the less disturbed figure; the median is the one quoted.
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times), 1e3 * min(times)


def bench_agents(model: GATDenoiser, n: int, reps: int, warmup: int) -> dict[str, float]:
    """Forward and forward+backward (grad wrt ``z_t``) milliseconds per call for ``n`` agents."""
    params = model.params
    ctx = SceneContext(torch.randn(WINDOWS, n, n, params.edge_dim), torch.ones(WINDOWS, n, dtype=torch.bool))
    rows = WINDOWS * SAMPLES
    z = torch.randn(rows, n, params.latent_dim)
    t = torch.full((rows,), params.max_timesteps // 2, dtype=torch.long)
    cotangent = torch.randn_like(z)
    cond = model.prepare(ctx, SAMPLES)

    def forward() -> None:
        with torch.no_grad():
            model(z, t, cond)

    def forward_backward() -> None:
        zg = z.detach().requires_grad_(True)
        torch.autograd.grad((model(zg, t, cond) * cotangent).sum(), zg)

    row: dict[str, float] = {"agents": n}
    for name, fn in (
        ("prepare", lambda: model.prepare(ctx, SAMPLES)),
        ("forward", forward),
        ("forward_backward", forward_backward),
    ):
        row[f"{name}_ms"], row[f"{name}_min_ms"] = time_ms(fn, reps, warmup)
    return row


def machine() -> dict[str, object]:
    """What the numbers were measured on (the machine may be shared: load average included)."""
    cpu = platform.processor()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [
            line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "malloc_env": {k: v for k, v in os.environ.items() if k.startswith("MALLOC_")},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20, help="timed calls per measurement")
    parser.add_argument("--warmup", type=int, default=3, help="untimed calls before each measurement")
    parser.add_argument("--steps", type=int, default=100, help="sampling steps for the per-window estimate")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    model = GATDenoiser(**GATParams().model_dump())
    rows = [bench_agents(model, n, args.reps, args.warmup) for n in AGENTS]
    print(
        f"GAT denoiser, default config, W={WINDOWS}, samples={SAMPLES}, {THREADS} threads, median (min) "
        f"of {args.reps} calls; guided run = {args.steps} x median fwd+bwd"
    )
    print(f"{'N':>4} {'prepare ms':>16} {'fwd ms':>16} {'fwd+bwd ms':>16} {'guided run s':>13}")
    for r in rows:
        r["guided_run_s"] = args.steps * r["forward_backward_ms"] / 1e3
        cells = [f"{r[f'{k}_ms']:.2f} ({r[f'{k}_min_ms']:.2f})" for k in ("prepare", "forward", "forward_backward")]
        print(f"{r['agents']:>4} " + " ".join(f"{c:>16}" for c in cells) + f" {r['guided_run_s']:>13.2f}")
    report = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": machine(),
        "config": {
            **GATParams().model_dump(),
            "windows": WINDOWS,
            "samples": SAMPLES,
            "parameters": sum(p.numel() for p in model.parameters()),
        },
        "reps": args.reps,
        "steps": args.steps,
        "results": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
