"""The edge layer's fused kernel against its eager blockwise path, by size: results/edge_kernel.{json,md}.

Times :func:`gftd_core.model.edge_kernels.mish_with_slope` (``Mish(A + c)``, with and without its slope)
on one window of K samples for each edge width and agent count given, both paths on the same inputs,
best of ``--rounds`` passes of ``--calls`` calls after a warm-up (the fused kernel compiled first). The
sizes where the fused kernel wins set :data:`~gftd_core.model.edge_kernels.FUSE_MIN_ELEMENTS`.

    python benchmarks/edge_kernel.py [--widths 32,128] [--agents 3,6,10,13,20,26,36] [--samples 20]
"""

from __future__ import annotations

import argparse
import functools
import os
import time
from collections.abc import Callable

import _record
import torch

from gftd_core.host.runtime import set_threads
from gftd_core.model import edge_kernels


def best_ms(call: Callable[[], object], calls: int, rounds: int) -> float:
    """Best mean milliseconds per call over ``rounds`` passes of ``calls`` calls, after two warm-up calls."""
    call()
    call()
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e3


def time_size(width: int, agents: int, samples: int, calls: int, rounds: int) -> list[dict]:
    """Fused and blockwise milliseconds at one size, without and with the slope."""
    generator = torch.Generator().manual_seed(0)
    edge_pre = torch.randn(1, agents, agents, width, generator=generator)
    node_part = torch.randn(1, samples, agents, 1, width, generator=generator)
    rows = []
    for slope in (False, True):
        ms = {
            path: best_ms(
                functools.partial(edge_kernels.mish_with_slope, edge_pre, node_part, slope, fused=fused), calls, rounds
            )
            for path, fused in (("fused", True), ("blockwise", False))
        }
        rows.append(
            {
                "width": width,
                "agents": agents,
                "elements": samples * agents * agents * width,
                "slope": slope,
                "fused_ms": ms["fused"],
                "blockwise_ms": ms["blockwise"],
                "speedup": ms["blockwise"] / ms["fused"],
            }
        )
        print(
            f"width {width:4d} agents {agents:3d} slope {slope:d}: {ms['fused']:.3f} fused, "
            f"{ms['blockwise']:.3f} ms blockwise",
            flush=True,
        )
    return rows


def markdown(record: dict) -> str:
    lines = [
        "# Edge layer: fused kernel against the eager blockwise path",
        "",
        f"`{record['command']}` at {record['commit']}, {record['date']}, "
        f"{record['machine']['torch_threads']} thread(s). "
        f"One window, K = {record['samples']}; best of {record['rounds']} passes of {record['calls']} calls. "
        f"`FUSE_MIN_ELEMENTS` at this commit: {record['fuse_min_elements']:,}.",
        "",
        "| width | agents | values | slope | fused ms | blockwise ms | blockwise / fused |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['width']} | {r['agents']} | {r['elements']:,} | {'yes' if r['slope'] else 'no'} "
        f"| {r['fused_ms']:.3f} | {r['blockwise_ms']:.3f} | {r['speedup']:.2f} |"
        for r in record["rows"]
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", default="32,128")
    parser.add_argument("--agents", default="3,6,10,13,20,26,36")
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--calls", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--name", default="edge_kernel")
    args = parser.parse_args()
    os.environ[edge_kernels.COMPILE_ENV] = "1"
    set_threads(args.threads)
    rows = [
        row
        for width in map(int, args.widths.split(","))
        for agents in map(int, args.agents.split(","))
        for row in time_size(width, agents, args.samples, args.calls, args.rounds)
    ]
    record = {
        **_record.header(),
        "samples": args.samples,
        "calls": args.calls,
        "rounds": args.rounds,
        "fuse_min_elements": edge_kernels.FUSE_MIN_ELEMENTS,
        "rows": rows,
    }
    path = _record.write(args.name, record, markdown(record))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
