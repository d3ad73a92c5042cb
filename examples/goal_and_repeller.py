"""Goal and repeller guidance on a crossing scene, composed in Python (paper §IV, Table II).

Samples the bundled demo crossing (four walkers, two of them head-on) twice:
with reconstruction guidance only, and with ``rec + goal + rep`` where agent 1
should reach (3.5, 1.0) and agent 3 (1.0, 3.0). Prints the mean distance of
the goal agents' final positions to their goals and the collision rate, and
writes a PNG of the guided samples.

Every term is at its defaults: ``goal`` and ``rep`` are energies with
tolerances in metres (0.1 m around the goal, 0.1 m of intrusion inside the
repeller's 0.5 m), which compose without weights (docs/guidance.md).

Run: ``python examples/goal_and_repeller.py [--checkpoint eth] [--samples 20] [--steps N]``
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from gftd_core.api import Sampler, SampleResult
from gftd_core.eval.metrics import collision_rates
from gftd_guidance.terms import Goal, Reconstruction, Repeller

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))
GOALS = {1: (3.5, 1.0), 3: (1.0, 3.0)}
COLLISION_RADIUS = 0.25  # metres per agent: a collision is closer than 0.5 m


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="eth", help="bundled model name or checkpoint folder")
    parser.add_argument("--samples", type=int, default=20, help="joint samples K")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the model's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("goal_and_repeller.png"), help="PNG to write")
    return parser.parse_args()


def goal_distance(result: SampleResult) -> float:
    """Mean distance (m) of the goal agents' final positions to their goals."""
    index = {int(a): i for i, a in enumerate(result.scene.agent_ids)}
    finals = [result.futures[:, index[a], -1] - np.asarray(g) for a, g in GOALS.items()]
    return float(np.mean([np.linalg.norm(f, axis=-1).mean() for f in finals]))


def collision_rate(result: SampleResult) -> float:
    """Mean over samples of the fraction of agents that collide (gftd_core.eval.metrics definition)."""
    futures = torch.from_numpy(result.futures)[None]
    agents = torch.ones(1, futures.shape[2], dtype=torch.bool)
    return float(collision_rates(futures, agents, COLLISION_RADIUS).mean())


def main() -> None:
    args = parse_args()
    plain = Sampler(args.checkpoint, Reconstruction(), steps=args.steps)
    guided = Sampler(plain.model, Reconstruction() + Goal() + Repeller(), steps=args.steps)
    for name, sampler in (("rec", plain), ("rec + goal + rep", guided)):
        result = sampler.sample(DEMO, samples=args.samples, seed=args.seed, goals=GOALS)
        distance, rate = goal_distance(result), collision_rate(result)
        print(f"{name:>17}: goal distance {distance:.2f} m, collision rate {rate:.2f}")
    png = result.plot(args.out, title="rec + goal + rep: agents 1 and 3 have goals (stars)")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
