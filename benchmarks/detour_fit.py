"""Can a model's PCA latent hold the detour the keep-out scenario asks for? (issue 19)

The composition benchmark's hardest case is an agent standing still whose goal lies 1 m away behind a
disc of radius 0.2 m half-way (with `keepout`'s 0.2 m margin, 0.8 m of the straight way is kept out).
This script writes the detour a walker would take, a smooth start and stop with a sideways bulge of
``b`` metres (a sine over the way), encodes it in each bundled model's PCA latent (paper §III-E),
decodes it back, and reports the decoded path's final error, its closest approach to the disc's
centre, and the largest latent coordinate (in prior standard deviations). A final error well under
the goal's 0.1 m tolerance with the clearance kept says the representation is not what stops the
sampler; a coordinate of several σ says how much the prior resists.

    python benchmarks/detour_fit.py                 # every bundled model, bulges 0.45, 0.55, 0.7 m

Writes ``benchmarks/results/detour_fit.{json,md}`` (``--name``).
"""

from __future__ import annotations

import argparse
import math

import _record
import torch

from gftd_core.data.windows import OBS_LEN, SEQ_LEN
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import load_model

GOAL = 1.0
"""The goal's distance from the standing agent, metres (straight ahead in the agent's frame)."""


def detour(bulge: float) -> torch.Tensor:
    """``(20, 2)`` local trajectory: 8 frames standing at the origin, then 12 frames to ``(GOAL, 0)`` with a
    smooth start and stop and a sideways bulge of ``bulge`` metres."""
    s = torch.linspace(0, 1, SEQ_LEN - OBS_LEN + 1, dtype=torch.float64)[1:]
    along = (1 - torch.cos(math.pi * s)) / 2
    future = torch.stack([GOAL * along, bulge * torch.sin(math.pi * along)], -1)
    return torch.cat([torch.zeros(OBS_LEN, 2, dtype=torch.float64), future])


def fit(model_name: str, bulge: float, regs) -> dict:
    model, _ = load_model(model_name, regs)
    path = detour(bulge)
    latent = model.pca.encode(path[None])
    decoded = model.pca.decode(latent)[0]
    centre = torch.tensor([GOAL / 2, 0.0], dtype=torch.float64)
    return {
        "model": model_name,
        "bulge_m": bulge,
        "final_error_m": float((decoded[-1] - path[-1]).norm()),
        "history_error_m": float((decoded[:OBS_LEN] - path[:OBS_LEN]).norm(dim=-1).max()),
        "closest_to_centre_m": float((decoded[OBS_LEN:] - centre).norm(dim=-1).min()),
        "closest_to_centre_written_m": float((path[OBS_LEN:] - centre).norm(dim=-1).min()),
        "largest_latent_sigma": float(latent.abs().max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default="eth,hotel,univ,zara1,zara2")
    parser.add_argument("--bulges", default="0.45,0.55,0.7")
    parser.add_argument("--name", default="detour_fit")
    args = parser.parse_args()
    regs = load_registries()
    rows = [fit(m, float(b), regs) for m in args.models.split(",") for b in args.bulges.split(",")]
    record = {**_record.header(), "goal_m": GOAL, "kept_out_m": 0.4, "rows": rows}
    md = [
        "# A keep-out detour in each model's PCA latent",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}. A standing agent, its goal {GOAL} m "
        "ahead, 0.4 m kept out round the half-way point (disc 0.2 m + margin 0.2 m).",
        "",
        "| model | bulge (m) | final error (m) | history error (m) | closest to the centre, decoded / written (m) "
        "| largest latent coordinate (σ) |",
        "|---|---|---|---|---|---|",
        *[
            f"| `{r['model']}` | {r['bulge_m']:.2f} | {r['final_error_m']:.3f} | {r['history_error_m']:.3f} | "
            f"{r['closest_to_centre_m']:.2f} / {r['closest_to_centre_written_m']:.2f} | "
            f"{r['largest_latent_sigma']:.1f} |"
            for r in rows
        ],
    ]
    print(_record.write(args.name, record, "\n".join(md) + "\n"))


if __name__ == "__main__":
    main()
