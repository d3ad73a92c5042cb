"""Per-call latency of a kept :class:`~gftd_core.api.Sampler` on new scenes (online use).

One ``Sampler`` per policy is built once and kept; each timed call samples K joint futures of a scene
it has not seen (new random walkers each call, so nothing is cached per scene), as a planner calling
gftd in a loop would. Reported per agent count N, thread count and policy: the best and the median
of ``--repeats`` calls after ``--warmup`` untimed ones (the warm-up also absorbs a compilation of the
fused edge kernel where ``GFTD_COMPILE=1`` asks for one). The machine's load average is recorded:
on a shared machine read the numbers as indicative.

    python benchmarks/latency.py                       # N = 1, 6, 26, 60; K = 20; 1 and 2 threads
    python benchmarks/latency.py --repeats 3 --agents 1,6,26 --note "machine busy"

Writes ``benchmarks/results/latency.json`` (``--name``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _record import header, write  # noqa: E402

from gftd_core.api import Sampler  # noqa: E402
from gftd_core.data.scene import Scene  # noqa: E402
from gftd_core.host.runtime import set_threads  # noqa: E402


def new_scene(n: int, seed: int) -> Scene:
    """``n`` walkers on random straight lines at about 1.2 m/s, 8 observed frames (0.4 s apart)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-8, 8, (n, 1, 2))
    heading = rng.uniform(0, 2 * np.pi, (n, 1))
    step = 1.2 * 0.4 * np.stack([np.cos(heading), np.sin(heading)], -1)
    history = start + step * np.arange(8)[None, :, None]
    return Scene(f"walkers{n}_{seed}", 70, np.arange(n), history, np.ones((n, 8), dtype=bool))


def time_calls(sampler: Sampler, n: int, samples: int, repeats: int, warmup: int, seed: int) -> list[float]:
    """Wall seconds of ``repeats`` calls, each on a new ``n``-agent scene, after ``warmup`` calls."""
    times = []
    for call in range(warmup + repeats):
        scene = new_scene(n, seed * 1000 + call)
        start = time.perf_counter()
        sampler.sample(scene, samples=samples, seed=call)
        if call >= warmup:
            times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="univ")
    parser.add_argument("--agents", default="1,6,26,60")
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--policies", default="default,fast")
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--note", default="", help="a remark stored in the record (machine busy, ...)")
    parser.add_argument("--name", default="latency")
    args = parser.parse_args()
    agents = [int(a) for a in args.agents.split(",")]
    threads = [int(t) for t in args.threads.split(",")]
    rows = []
    for policy in args.policies.split(","):
        sampler = Sampler.from_policy(args.checkpoint, policy, device=args.device)  # kept for every call below
        for count in threads:
            set_threads(count)
            for n in agents:
                times = time_calls(sampler, n, args.samples, args.repeats, args.warmup, seed=n)
                row = {
                    "policy": policy,
                    "threads": count,
                    "agents": n,
                    "samples": args.samples,
                    "best_s": min(times),
                    "median_s": statistics.median(times),
                    "calls": len(times),
                    "load_average_1min": os.getloadavg()[0],
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
    record = {
        **header(),
        "checkpoint": args.checkpoint,
        "device": args.device,
        "compile_env": os.environ.get("GFTD_COMPILE", "unset (auto)"),
        "note": args.note,
        "rows": rows,
    }
    print(f"wrote {write(args.name, record)}")


if __name__ == "__main__":
    main()
