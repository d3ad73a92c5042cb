"""Seed spread of the Table I row on one scene: the same evaluation with seeds 0, 1 and 2.

Writes ``benchmarks/results/<name>.json`` and ``<name>.md`` (default ``seeds``) (mean, spread and each seed's
minJADE / minJFDE), so that a table difference can be read against sampling noise.

    python benchmarks/seeds.py [--split hotel] [--seeds 0 1 2] [--name seeds]
"""

from __future__ import annotations

import argparse

import _record
import numpy as np
import torch
from paper import CONDITIONS, parse_args, run_condition

from gftd_core.host.loading import load_registries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="hotel")
    parser.add_argument("--condition", default="pred")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--select", default=None, help="a selector, as paper.py --select (default: none)")
    parser.add_argument("--name", default="seeds", help="results/<name>.{json,md}")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    rows = []
    for seed in args.seeds:
        select = ["--select", args.select] if args.select else []
        run = parse_args(["--part", "test", "--seed", str(seed), "--name", "seeds", *select])
        row = run_condition(args.condition, CONDITIONS[args.condition], args.split, run, regs)
        rows.append({"seed": seed, **row})
        print(seed, row["metrics"]["min_jade"], row["metrics"]["min_jfde"], flush=True)
    jade = np.array([r["metrics"]["min_jade"] for r in rows])
    jfde = np.array([r["metrics"]["min_jfde"] for r in rows])
    record = {**_record.header(), "split": args.split, "condition": args.condition, "rows": rows}
    lines = [
        f"# Seed spread: {args.condition}{f' @select={args.select}' if args.select else ''} on {args.split} test",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}; K = 20, default steps.",
        "",
        "| seed | minJADE | minJFDE |",
        "|---|---|---|",
        *[f"| {r['seed']} | {r['metrics']['min_jade']:.4f} | {r['metrics']['min_jfde']:.4f} |" for r in rows],
        f"| mean ± std | {jade.mean():.4f} ± {jade.std(ddof=1):.4f} | {jfde.mean():.4f} ± {jfde.std(ddof=1):.4f} |",
        f"| max - min | {np.ptp(jade):.4f} | {np.ptp(jfde):.4f} |",
    ]
    _record.write(args.name, record, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
