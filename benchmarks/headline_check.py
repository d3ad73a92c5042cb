"""``gftd eval`` at its defaults against the benchmark's headline ``pred`` row, on the same windows (issue 21).

    python benchmarks/headline_check.py --split hotel --part val --limit 20

Scores the first ``--limit`` windows of a part twice: with ``gftd eval --method gftd`` at its defaults
(a subprocess, as a user runs it) and with ``paper.py``'s predictor for the Table I ``pred`` row, and
prints ``identical`` when every metric agrees to the digit (exit 1 otherwise). Run it on val: the test
part is scored only by the benchmark's single test run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import _record
from paper import CONDITIONS, make_predictor, parse_args

from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries

METRICS = ("min_jade", "min_jfde", "min_ade", "min_fde", "col_mean", "col_max", "min_col_pred")


def cli_metrics(split: str, part: str, limit: int) -> dict:
    root = _record.data_root()
    env = {**os.environ, **({"GFTD_DATA_ROOT": root} if root else {})}
    command = ["gftd", "eval", "--method", "gftd", "--split", split, "--part", part, "--limit", str(limit), "--json"]
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=True)
    return json.loads(done.stdout[done.stdout.index("{") :])


def benchmark_metrics(split: str, part: str, limit: int) -> dict:
    regs = load_registries()
    args = parse_args(["--part", part, "--name", "unused"])
    source = regs.dataset.create("eth_ucy", root=_record.data_root(), split=split)
    windows = source.windows(part)[:limit]
    return evaluate(make_predictor(CONDITIONS["pred"], split, args, regs), windows, samples=20, seed=0).metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="hotel")
    parser.add_argument("--part", default="val", choices=("train", "val"))
    parser.add_argument("--limit", type=int, default=20)
    args = parser.parse_args()
    cli, bench = cli_metrics(args.split, args.part, args.limit), benchmark_metrics(args.split, args.part, args.limit)
    differ = [k for k in METRICS if cli[k] != bench[k]]
    for key in METRICS:
        print(f"{key:9s} gftd eval {cli[key]:.6f}  pred row {bench[key]:.6f}")
    print("identical" if not differ else f"differ: {', '.join(differ)}")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
