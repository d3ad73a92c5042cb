"""Missing history frames: masked reconstruction and RePaint projection (paper §V-D, Alg. 1 lines 8–12).

Removes a fraction (``--ratio``, default 0.5) of every agent's 8 observed
frames of the bundled demo scene with the registered ``missing`` corruption
(the current frame is always kept), then samples with ``rec`` (missing frames
get no gradient) and with the ``repaint`` condition operator (an exact
projection onto the observed frames after every step). Prints the error on
observed frames and the error of the reconstructed missing frames against the
true positions, and writes a PNG of the RePaint samples (dots: the frames
that remain).

Run: ``python examples/missing_frames.py [--checkpoint eth] [--ratio 0.5] [--samples 20]``
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from gftd_core.api import Sampler, SampleResult
from gftd_core.data.scene import Scene, load_scene
from gftd_core.host.loading import load_registries
from gftd_guidance.repaint import Repaint
from gftd_guidance.terms import Reconstruction

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="eth", help="bundled model name or checkpoint folder")
    parser.add_argument("--ratio", type=float, default=0.5, help="fraction of the 8 frames removed")
    parser.add_argument("--samples", type=int, default=20, help="joint samples K")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the model's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("missing_frames.png"), help="PNG to write")
    return parser.parse_args()


def drop_frames(scene: Scene, ratio: float, seed: int) -> Scene:
    """The scene after the benchmark's ``missing`` corruption (removed frames are masked and zeroed)."""
    corruption = load_registries().corruption.create("missing", ratio=ratio)
    history = torch.from_numpy(scene.history)[None]
    mask = torch.from_numpy(scene.mask)[None]
    history, mask = corruption(history, mask, torch.Generator().manual_seed(seed))
    return Scene(
        f"{scene.name}, {ratio:.0%} missing",
        scene.frame,
        scene.agent_ids,
        history[0].numpy(),
        mask[0].numpy(),
    )


def errors(result: SampleResult, truth: Scene) -> tuple[float, float]:
    """Mean error (m) of the sampled history on observed frames and on missing frames."""
    err = np.linalg.norm(result.world[:, :, :8] - truth.history[None], axis=-1)
    observed = result.scene.mask
    return float(err[:, observed].mean()), float(err[:, ~observed].mean())


def main() -> None:
    args = parse_args()
    truth = load_scene(DEMO)
    scene = drop_frames(truth, args.ratio, args.seed)
    print(f"observed frames per agent: {scene.mask.sum(-1).tolist()} of 8")
    rec = Sampler(args.checkpoint, Reconstruction(weight=0.3), steps=args.steps)
    repaint = Sampler(rec.model, conditioners=[Repaint()], steps=args.steps)
    for name, sampler in (("rec", rec), ("repaint", repaint)):
        result = sampler.sample(scene, samples=args.samples, seed=args.seed)
        seen, missing = errors(result, truth)
        print(f"{name:>8}: error on observed frames {seen:.3f} m, on missing frames {missing:.3f} m")
    png = result.plot(args.out, title=f"repaint with {args.ratio:.0%} of the history missing")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
