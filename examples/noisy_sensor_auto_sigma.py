"""A noisy sensor: the ``gauss`` likelihood with σ estimated from the history itself (paper §V-C).

Adds N(0, σ²) noise (``--sigma``, default 0.10 m) to every observed frame of
the bundled demo scene, as the ``noise`` benchmark corruption does, then
samples twice: with ``rec``, which fits the noise, and with
``GaussianLikelihood()``, whose σ is estimated per scene by
:func:`gftd_guidance.noise.estimate_noise_std` (printed next to the truth).
Reports each result's error against the *clean* history and writes a PNG of
the ``gauss`` samples.

``gauss`` is a likelihood taken with the posterior step β_t/√α_t, tempered by
its default weight 0.1 (chosen on val); at weight 1 its steps must be clipped
(``SamplerOptions(clip=0.3)``) or the first, almost pure-noise steps diverge.

Run: ``python examples/noisy_sensor_auto_sigma.py [--checkpoint eth] [--sigma 0.1] [--samples 20]``
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import numpy as np

from gftd_core.api import Sampler, SampleResult
from gftd_core.data.scene import Scene, load_scene
from gftd_guidance.noise import GaussianLikelihood, estimate_noise_std
from gftd_guidance.terms import Reconstruction

DEMO = Path(str(resources.files("gftd_core") / "assets" / "demo_scene.json"))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="eth", help="bundled model name or checkpoint folder")
    parser.add_argument("--sigma", type=float, default=0.10, help="sensor noise std in metres")
    parser.add_argument("--samples", type=int, default=20, help="joint samples K")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the model's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("noisy_sensor_auto_sigma.png"), help="PNG to write")
    return parser.parse_args()


def noisy_copy(scene: Scene, sigma: float, seed: int) -> Scene:
    """The scene with i.i.d. N(0, σ²) noise on every observed coordinate."""
    noise = np.random.default_rng(seed).normal(0.0, sigma, scene.history.shape) * scene.mask[..., None]
    return Scene(f"{scene.name} + noise {sigma:g} m", scene.frame, scene.agent_ids, scene.history + noise, scene.mask)


def history_error(result: SampleResult, clean: Scene) -> float:
    """Mean distance (m) of the sampled history to the clean (noise-free) history."""
    return float(np.linalg.norm(result.world[:, :, :8] - clean.history[None], axis=-1)[:, clean.mask].mean())


def main() -> None:
    args = parse_args()
    clean = load_scene(DEMO)
    noisy = noisy_copy(clean, args.sigma, args.seed)
    batch = noisy.to_batch()
    sigma_hat = float(estimate_noise_std(batch.history, batch.history_mask)[0])
    print(f"true sigma {args.sigma:.3f} m, estimated {sigma_hat:.3f} m")
    rec = Sampler(args.checkpoint, Reconstruction(weight=0.3), steps=args.steps)
    gauss = Sampler(rec.model, GaussianLikelihood(), steps=args.steps)
    for name, sampler in (("rec", rec), ("gauss (auto sigma)", gauss)):
        result = sampler.sample(noisy, samples=args.samples, seed=args.seed)
        print(f"{name:>18}: error to the clean history {history_error(result, clean):.3f} m")
    png = result.plot(args.out, title=f"gauss with estimated sigma {sigma_hat:.3f} m (true {args.sigma:g} m)")
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
