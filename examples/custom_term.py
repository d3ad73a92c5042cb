"""A custom guidance term written inline: keep everyone inside a corridor (no plugin needed).

A guidance term is any :class:`gftd_core.host.guidance.Term` subclass whose
``raw_loss(ctx)`` returns one loss per (window, sample) row, computed from
``ctx.world``: the predicted clean trajectories in world metres ``(B, N, 20, 2)``,
differentiable back to the latent. Here the loss is the distance by which
future positions leave the band ``y_min <= y <= y_max`` (a corridor between
two walls); it composes with the built-in terms like any other, and a plain
function ``ctx -> Tensor[B]`` would work too.

Samples the bundled demo scene with ``rec`` and with ``rec + corridor``,
prints the share of future points outside the corridor and writes a PNG.

Run: ``python examples/custom_term.py [--checkpoint eth] [--y-max 1.5] [--samples 20]``
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from gftd_core.api import Sampler, SampleResult
from gftd_core.plugin import StepContext, Term
from gftd_guidance.terms import Reconstruction

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))


class Corridor(Term):
    """Σ over agents and future frames of how far (m) each position lies outside ``y_min..y_max``."""

    name = "corridor"

    def __init__(self, y_min: float, y_max: float, **window: float) -> None:
        super().__init__(**window)
        self.y_min, self.y_max = y_min, y_max

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        y = ctx.world[:, :, ctx.problem.history_steps :, 1]  # (B, N, 12) future y in metres
        outside = torch.relu(y - self.y_max) + torch.relu(self.y_min - y)
        return (outside * ctx.problem.agent_mask.unsqueeze(-1)).sum((1, 2))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="eth", help="bundled model name or checkpoint folder")
    parser.add_argument("--y-min", type=float, default=-2.5, help="corridor wall (m)")
    parser.add_argument("--y-max", type=float, default=1.5, help="corridor wall (m)")
    parser.add_argument("--samples", type=int, default=20, help="joint samples K")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the model's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("custom_term.png"), help="PNG to write")
    return parser.parse_args()


def outside_share(result: SampleResult, y_min: float, y_max: float) -> float:
    """Fraction of sampled future points outside the corridor."""
    y = result.futures[..., 1]
    return float(np.mean((y < y_min) | (y > y_max)))


def main() -> None:
    args = parse_args()
    plain = Sampler(args.checkpoint, Reconstruction(weight=0.3), steps=args.steps)
    walled = Sampler(
        plain.model,
        Reconstruction(weight=0.3) + Corridor(args.y_min, args.y_max, weight=0.1),
        steps=args.steps,
    )
    for name, sampler in (("rec", plain), ("rec + corridor", walled)):
        result = sampler.sample(DEMO, samples=args.samples, seed=args.seed)
        share = outside_share(result, args.y_min, args.y_max)
        print(f"{name:>14}: {share:.1%} of future points outside y in [{args.y_min}, {args.y_max}]")
    png = result.plot(args.out, title=f"rec + corridor {args.y_min} <= y <= {args.y_max} m")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
