"""Per-call latency of a kept :class:`~gftd_core.api.Sampler` on new scenes (online use).

One ``Sampler`` per policy is built once and kept; each timed call samples K joint futures of a scene
it has not seen (new random walkers each call, so nothing is cached per scene), as a planner calling
gftd in a loop would. Reported per agent count N, thread count and policy: the best and the median
of ``--repeats`` calls after ``--warmup`` untimed ones (the warm-up also absorbs a compilation of the
fused edge kernel where ``GFTD_COMPILE=1`` asks for one). ``--compile`` times ``Sampler(compile=True)`` too,
call by call beside the eager sampler on the same scenes; its warm-up calls trace and compile each new
shape class, and ``seconds_with_warmup`` (both samplers' calls at that N) shows what that cost;
``max_distance_to_eager_m`` is how far its samples lie from the eager sampler's (same scenes and seeds).
The machine's load average is recorded: on a shared machine read the numbers as indicative.

    python benchmarks/latency.py                       # N = 1, 6, 26, 60; K = 20; 1 and 2 threads
    python benchmarks/latency.py --repeats 3 --agents 1,6,26 --note "machine busy"
    python benchmarks/latency.py --compile --threads 2 # and Sampler(compile=True), interleaved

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


def time_calls(
    samplers: dict[bool, Sampler], n: int, samples: int, repeats: int, warmup: int, seed: int
) -> tuple[dict[bool, list[float]], float]:
    """Wall seconds of ``repeats`` calls of each sampler, each on a new ``n``-agent scene, after ``warmup``
    calls; the samplers take turns call by call, so a slow stretch of the machine falls on all of them.
    Also the largest distance in metres between two samplers' samples of one scene and seed (0 for one)."""
    times: dict[bool, list[float]] = {key: [] for key in samplers}
    apart = 0.0
    for call in range(warmup + repeats):
        scene = new_scene(n, seed * 1000 + call)
        drawn = []
        for key, sampler in samplers.items():
            start = time.perf_counter()
            drawn.append(sampler.sample(scene, samples=samples, seed=call).world)
            if call >= warmup:
                times[key].append(time.perf_counter() - start)
        apart = max(apart, float(np.abs(drawn[-1] - drawn[0]).max()))
    return times, apart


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
    parser.add_argument(
        "--compile", action="store_true", help="also time Sampler(compile=True), call by call beside the eager one"
    )
    parser.add_argument("--note", default="", help="a remark stored in the record (machine busy, ...)")
    parser.add_argument("--name", default="latency")
    args = parser.parse_args()
    agents = [int(a) for a in args.agents.split(",")]
    threads = [int(t) for t in args.threads.split(",")]
    rows = []
    for policy in args.policies.split(","):
        samplers = {  # kept for every call below
            compiled: Sampler.from_policy(args.checkpoint, policy, device=args.device, compile=compiled)
            for compiled in ([False, True] if args.compile else [False])
        }
        for count in threads:
            set_threads(count)
            for n in agents:
                started = time.perf_counter()
                timed, apart = time_calls(samplers, n, args.samples, args.repeats, args.warmup, seed=n)
                spent = time.perf_counter() - started
                for compiled, times in timed.items():
                    row = {
                        "policy": policy,
                        "compile": compiled,
                        "threads": count,
                        "agents": n,
                        "samples": args.samples,
                        "best_s": min(times),
                        "median_s": statistics.median(times),
                        "calls": len(times),
                        "load_average_1min": os.getloadavg()[0],
                        "seconds_with_warmup": spent,
                        **({"max_distance_to_eager_m": apart} if compiled else {}),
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
