"""The Python API: compose constraints in code and sample a scene::

from gftd_core.api import Sampler
from gftd_guidance.terms import Goal, Reconstruction, Repeller

guidance = Reconstruction() + 0.1 * Repeller(radius=0.5) + Goal(weight=0.2)
result = Sampler("eth", guidance).sample("scene.json", samples=20, seed=0, goals={1: (3.0, 4.0)})
result.futures            # (K, N, 12, 2) metres
result.plot("scene.png")
result.to_json()
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gftd_core.checkpoint import load_model
from gftd_core.guidance import ConditionOperator, Term
from gftd_core.model import TrajectoryModel
from gftd_core.plotting import plot_scene
from gftd_core.plugins import Registries, load_registries
from gftd_core.predictor import DiffusionPredictor
from gftd_core.sampler import SampleOutput, SamplerOptions
from gftd_core.scene import Scene, load_scene


@dataclass
class SampleResult:
    """K joint samples of one scene, in metres, with per-term losses and traces."""

    scene: Scene
    world: np.ndarray
    output: SampleOutput

    @property
    def futures(self) -> np.ndarray:
        """``(K, N, 12, 2)`` sampled futures in metres."""
        return self.world[:, :, self.scene.history.shape[1] :]

    @property
    def losses(self) -> dict[str, list[float]]:
        """Each term's final (unweighted) loss per sample."""
        return {k: v.tolist() for k, v in self.output.final_losses.items()}

    @property
    def traces(self) -> dict[str, np.ndarray]:
        """Each term's loss per guided step and sample ``(steps, K)`` (when recorded)."""
        return {k: v.numpy() for k, v in self.output.traces.items()}

    def to_json(self) -> dict[str, Any]:
        s = self.scene
        agents = []
        for i, agent in enumerate(s.agent_ids):
            hist = [p.tolist() if m else None for p, m in zip(s.history[i], s.mask[i], strict=True)]
            entry = {"id": int(agent), "history": hist, "futures": np.round(self.futures[:, i], 4).tolist()}
            if int(agent) in s.goals:
                entry["goal"] = list(s.goals[int(agent)])
            agents.append(entry)
        return {
            "scene": s.name,
            "frame": s.frame,
            "samples": int(self.futures.shape[0]),
            "ignored_agents": [int(a) for a in s.ignored],
            "losses": self.losses,
            "agents": agents,
        }

    def save_json(self, path: Path) -> Path:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))
        return Path(path)

    def plot(self, path: Path, title: str = "") -> Path:
        s = self.scene
        return plot_scene(path, s.history, s.mask, self.futures, s.agent_ids, s.goals, s.future, title)


class Sampler:
    """A checkpoint plus guidance, ready to sample scenes."""

    def __init__(
        self,
        checkpoint: str | Path | TrajectoryModel = "eth",
        guidance: Term | Callable | Sequence[Any] | None = None,
        conditioners: Sequence[ConditionOperator] = (),
        steps: int | None = None,
        options: SamplerOptions | None = None,
        registries: Registries | None = None,
    ) -> None:
        if isinstance(checkpoint, TrajectoryModel):
            self.model = checkpoint
        else:
            self.model, _ = load_model(checkpoint, registries or load_registries())
        self.predictor = DiffusionPredictor(self.model, guidance, conditioners, steps, options)

    def sample(
        self,
        scene: Scene | str | Path,
        samples: int = 20,
        seed: int = 0,
        goals: dict[int, tuple[float, float]] | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> SampleResult:
        """Draw ``samples`` joint futures of ``scene`` (a :class:`Scene` or a file path)."""
        scene = scene if isinstance(scene, Scene) else load_scene(Path(scene))
        if goals:
            scene = dataclasses.replace(
                scene, goals={**scene.goals, **{int(k): tuple(v) for k, v in goals.items()}}
            )
        g, gm = scene.goal_tensors()
        with torch.random.fork_rng(devices=[]):
            world, out = self.predictor.sample(
                scene.to_batch(), samples, torch.Generator().manual_seed(seed), g, gm, progress
            )
        return SampleResult(scene, world[0].numpy(), out)
