"""Few sampling steps with and without x̂0 clamped (issue 23), on val windows spread over a split's part.

    python benchmarks/few_steps.py --split eth --windows 40 --clips none,5,3 --steps 10,25,50
    python benchmarks/few_steps.py --split eth --windows 40 --clips 5 --steps 10,25 --variance ddim

Each (steps, clip) pair samples the same windows with ``gauss:weight=0.05`` under the ``default`` policy
with ``x0_clip`` set (``none``: unset) and the reverse step's ``--variance`` (``beta``, Alg. 1; ``ddim``:
DDIM's deterministic step), and scores minJADE / minJFDE, K = 20. Writes
``benchmarks/results/few_steps_<split>.json`` (``few_steps_<split>_<variance>.json`` for another variance);
never reads a test part.
"""

from __future__ import annotations

import argparse

import _record
import numpy as np
import torch
from stress import CASES, evenly, score

from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.predict.build import build_predictor

GUIDANCE = "gauss:weight=0.05"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="eth")
    parser.add_argument("--windows", type=int, default=40)
    parser.add_argument("--clips", default="none,5,3")
    parser.add_argument("--steps", default="10,25,50")
    parser.add_argument("--variance", default="beta", choices=("beta", "posterior", "ddim"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    regs = load_registries()
    windows = evenly(
        regs.dataset.create("eth_ucy", root=_record.data_root(), split=args.split).windows("val"), args.windows
    )
    scenes = CASES["plain"](windows, np.random.default_rng(0))
    rows = []
    for steps in [int(s) for s in args.steps.split(",")]:
        for clip in [None if c == "none" else float(c) for c in args.clips.split(",")]:
            options = SamplerOptions(x0_clip=clip, variance=args.variance)
            predictor = build_predictor(args.split, GUIDANCE, steps=steps, options=options, registries=regs)
            rows.append({"steps": steps, "x0_clip": clip, "variance": args.variance, **score(predictor, scenes, 0)})
            print(f"{args.split} steps {steps} clip {clip}: {rows[-1]['min_jade']:.4f} / {rows[-1]['min_jfde']:.4f}")
            record = {**_record.header(), "split": args.split, "windows": len(windows), "guidance": GUIDANCE}
            suffix = "" if args.variance == "beta" else f"_{args.variance}"
            _record.write(f"few_steps_{args.split}{suffix}", {**record, "rows": rows})


if __name__ == "__main__":
    main()
