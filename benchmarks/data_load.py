"""Time loading all five ETH/UCY splits (train + val + test) into windows.

Usage: ``python benchmarks/data_load.py [--data-root DIR] [--repeats 3]``; writes
``benchmarks/results/data_load.json`` (command, machine, date, seconds, counts).
The requirement is < 30 s in total on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time
from pathlib import Path

from gftd_core.data.root import PARTS, SPLITS, resolve_data_root
from gftd_core.data.windows import load_part

HERE = Path(__file__).resolve().parent
DEFAULT_ROOT = HERE.parent.parent / "shared" / "data" / "eth_ucy"


def load_all(root: Path) -> dict[str, dict[str, int]]:
    return {s: {p: len(load_part(root, s, p)) for p in PARTS} for s in SPLITS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=str(HERE / "results" / "data_load.json"))
    args = parser.parse_args()
    explicit = args.data_root or (None if os.environ.get("GFTD_DATA_ROOT") else DEFAULT_ROOT)
    root = resolve_data_root(explicit)
    times, counts = [], {}
    for _ in range(args.repeats):
        start = time.perf_counter()
        counts = load_all(root)
        times.append(time.perf_counter() - start)
    record = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
        },
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "what": "load_part for 5 splits x train/val/test (read + window), wall-clock seconds",
        "seconds": {"min": min(times), "max": max(times), "all": times},
        "windows": counts,
        "limit_seconds": 30,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(f"all 15 parts loaded in {min(times):.2f} s (best of {args.repeats}); wrote {args.out}")


if __name__ == "__main__":
    main()
