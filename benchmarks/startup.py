"""Whole-process wall time of the commands a user types, best of ``--repeats`` interleaved runs (issue 24).

Each command runs as a fresh process, so it pays for Python, ``import torch``, loading the model and,
for ``gftd sample``, one guided sampling of a UNIV window (students003 at frame 3590: 26 agents, every
frame observed; K = 20, ``rec``). Beside it, the same window through the plain dense denoiser
(:func:`~gftd_core.testing.gat_reference.dense_batched`: the paper's dense graph, every edge embedding
materialised, all rows at once) under Algorithm 1 with all of the model's trained steps, also as a
whole process: the reference the sampler is measured against. ``gftd plugins`` is timed twice: with
``--refresh`` (every plugin imported, torch with them) and from the listing the previous call stored
(:mod:`gftd_core.host.listing`). The rounds are interleaved (every
command once, then again) so that a change in the machine's load touches all of them alike; the load
average is recorded.

    python benchmarks/startup.py                     # 3 rounds, 2 threads
    python benchmarks/startup.py --repeats 5 --threads 1
    python benchmarks/startup.py --only "python" "gftd plugins" --name startup_plugins

Writes ``benchmarks/results/startup.{json,md}`` (``--name``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import _record

from gftd_core.data.root import resolve_data_root

WINDOW = ("univ/test/students003.txt", 3590)
"""The 26-agent scene (file under the data root, current frame)."""


SAMPLE, DENSE = "gftd sample (26 agents, rec, K = 20)", "dense reference, Alg. 1, all trained steps"


def commands(scene: Path, frame: int, out: Path) -> dict[str, list[str]]:
    """The timed commands by label."""
    sample = ["gftd", "sample", str(scene), "--frame", str(frame), "--checkpoint", "univ", "--guidance", "rec"]
    sample += ["--samples", "20", "--no-progress", "--out", str(out)]
    dense = [sys.executable, __file__, "--dense-child", str(scene), str(frame)]
    return {
        "python -c 'import torch'": [sys.executable, "-c", "import torch"],
        "gftd --help": ["gftd", "--help"],
        "gftd plugins --refresh (every plugin imported)": ["gftd", "plugins", "--refresh"],
        "gftd plugins (the stored listing)": ["gftd", "plugins"],
        SAMPLE: sample,
        DENSE: dense,
    }


def dense_child(scene_path: str, frame: int) -> None:
    """One sampling of the scene through the batched dense denoiser under Alg. 1 with all trained steps
    (run as its own process by :func:`main`)."""
    import torch
    from speed import dense_predictor

    from gftd_core.data.scene import load_scene
    from gftd_core.host.loading import load_registries
    from gftd_core.host.spec import build_guidance
    from gftd_core.model.checkpoint import load_model
    from gftd_core.testing.gat_reference import DenseGAT

    regs = load_registries()
    model, _ = load_model("univ", regs)
    terms, _ = build_guidance("rec", regs)
    predictor = dense_predictor(model, terms, DenseGAT(model.denoiser))
    predictor.predict(load_scene(Path(scene_path), frame=frame).to_batch(), 20, torch.Generator().manual_seed(0))


def run(argv: list[str], threads: int) -> float:
    """Wall seconds of one process (a failure stops the benchmark)."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    start = time.perf_counter()
    subprocess.run(argv, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--name", default="startup")
    parser.add_argument("--only", nargs="+", help="time only the commands whose labels start with these")
    parser.add_argument("--dense-child", nargs=2, metavar=("SCENE", "FRAME"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.dense_child:
        dense_child(args.dense_child[0], int(args.dense_child[1]))
        return
    scene = resolve_data_root(_record.data_root()) / WINDOW[0]
    timed = commands(scene, WINDOW[1], Path("/tmp/gftd_startup_sample.json"))
    if args.only:
        timed = {label: argv for label, argv in timed.items() if label.startswith(tuple(args.only))}
    seconds: dict[str, list[float]] = {label: [] for label in timed}
    for _ in range(args.repeats):
        for label, argv in timed.items():
            seconds[label].append(run(argv, args.threads))
    rows = [{"command": label, "best_s": min(s), "runs_s": s} for label, s in seconds.items()]
    record = {**_record.header(), "threads": args.threads, "window": list(WINDOW), "rows": rows}
    best = {r["command"]: r["best_s"] for r in rows}
    md = [
        "# Whole-process wall time",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}, {args.threads} threads, best of "
        f"{args.repeats} interleaved rounds; load average {record['machine']['load_average_1min']:.2f}.",
        "",
        "| command | best (s) | runs (s) |",
        "|---|---|---|",
        *[f"| {r['command']} | {r['best_s']:.2f} | {', '.join(f'{x:.2f}' for x in r['runs_s'])} |" for r in rows],
    ]
    if SAMPLE in best and DENSE in best:
        ratio = best[DENSE] / best[SAMPLE]
        md += ["", f"`gftd sample` is {ratio:.1f} × faster than the dense reference as a whole process."]
    print(_record.write(args.name, record, "\n".join(md) + "\n"))


if __name__ == "__main__":
    main()
