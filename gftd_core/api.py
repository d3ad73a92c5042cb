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
import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gftd_core.data.scene import Scene, load_scene
from gftd_core.host.errors import ParameterError, ResourceError, SamplingError
from gftd_core.host.guidance import ConditionOperator, as_terms
from gftd_core.host.loading import Registries
from gftd_core.host.runtime import generator_for
from gftd_core.host.sampler import SampleOutput, SamplerOptions
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.predict.build import Guidance, build_predictor, is_spec
from gftd_core.predict.export import atomic_write
from gftd_core.predict.memory import DEFAULT_MAX_MEMORY_GIB, sampling_memory_bytes
from gftd_core.predict.plotting import PlotInput, plot_scene
from gftd_core.predict.policy import AgentFrame, SamplingPolicy, resolve_policy
from gftd_core.predict.selection import Selector


def _goal_items(goals: dict) -> dict[int, Any]:
    """``{agent id: (x, y)}`` with integer ids; the points are checked by :meth:`Scene.goal_tensors`."""
    items = {}
    for key, value in dict(goals).items():
        if not isinstance(key, (int, np.integer)) or isinstance(key, bool):
            raise ParameterError(f"goals: keys must be agent ids (integers), got {key!r}")
        items[int(key)] = tuple(value) if isinstance(value, (list, tuple, np.ndarray)) else value
    return items


def _refuse(label: str, expected: str, value: Any) -> None:
    raise ParameterError(f"{label}: expected {expected}, got {value!r:.60}")


def _check_sampler_args(options: Any, registries: Any, selector: Any, policy: Any, conditioners: Any) -> None:
    """Refuse arguments of :class:`Sampler` of the wrong kind, naming the argument."""
    if options is not None and not isinstance(options, SamplerOptions):
        _refuse("options", "a SamplerOptions or None", options)
    if registries is not None and not isinstance(registries, Registries):
        _refuse("registries", "a Registries (load_registries()) or None", registries)
    is_selector = callable(selector) and isinstance(getattr(selector, "candidates", None), int)
    if selector is not None and not isinstance(selector, str) and not is_selector:
        _refuse("selector", "a selector (callable, with integer 'candidates'), its spec or None", selector)
    if policy is not None and not isinstance(policy, (str, Path, SamplingPolicy)):
        _refuse("policy", "a SamplingPolicy, a preset name, a TOML file or None", policy)
    if isinstance(conditioners, (str, bytes)) or not isinstance(conditioners, Sequence):
        _refuse("conditioners", "a list of condition operators", conditioners)
    for op in conditioners:
        if not (hasattr(op, "name") and callable(getattr(op, "apply", None))):
            _refuse("conditioners", "condition operators (name and apply(z, ctx))", op)


def _check_sample_args(goals: Any, progress: Any) -> None:
    """Refuse arguments of :meth:`Sampler.sample` of the wrong kind, naming the argument."""
    if goals is not None and not isinstance(goals, dict):
        _refuse("goals", "a dict {agent id: (x, y)} or None", goals)
    if progress is not None and not callable(progress):
        _refuse("progress", "a callable taking the number of steps done, or None", progress)


def _check_weights(guidance: Any) -> None:
    for term in as_terms(guidance):
        weight = term.weight
        ok = isinstance(weight, numbers.Real) and not isinstance(weight, bool)
        if not ok or not math.isfinite(weight) or weight < 0:
            raise ParameterError(f"guidance '{term.name}': weight {weight!r} must be a finite number >= 0")


@dataclass
class SampleResult:
    """K joint samples of one scene, in metres, with per-term losses and traces."""

    scene: Scene
    world: np.ndarray
    output: SampleOutput
    guidance: list[Any] = dataclasses.field(default_factory=list)
    """The terms and condition operators that produced the samples (what the plot draws)."""

    @property
    def futures(self) -> np.ndarray:
        """``(K, N, 12, 2)`` sampled futures in metres."""
        return self.world[:, :, self.scene.history.shape[1] :]

    @property
    def history_error(self) -> float:
        """Mean distance in metres between the samples' observed frames and the observed history (its
        observed frames only, every agent and sample): how closely the samples keep to what was seen."""
        seen = self.scene.mask.astype(bool)
        gaps = np.linalg.norm(self.world[:, :, : seen.shape[1]] - self.scene.history[None], axis=-1)
        return float(gaps[:, seen].mean())

    @property
    def losses(self) -> dict[str, list[float]]:
        """Each term's final (unweighted) loss per drawn sample (with a selector: per candidate, M of them)."""
        return {k: v.tolist() for k, v in self.output.final_losses.items()}

    @property
    def traces(self) -> dict[str, np.ndarray]:
        """Each term's loss per guided step and sample ``(steps, K)`` (when recorded)."""
        return {k: v.cpu().numpy() for k, v in self.output.traces.items()}

    def to_json(self) -> dict[str, Any]:
        s = self.scene
        agents = []
        for i, agent in enumerate(s.agent_ids):
            hist = [p.tolist() if m else None for p, m in zip(s.history[i], s.mask[i], strict=True)]
            entry = {"id": int(agent), "history": hist, "futures": np.round(self.futures[:, i], 4).tolist()}
            if int(agent) in s.goals:
                entry["goal"] = list(s.goals[int(agent)])
            if s.future is not None:
                entry["truth"] = np.round(s.future[i], 4).tolist()
            agents.append(entry)
        return {
            "scene": s.name,
            "frame": s.frame,
            "samples": int(self.futures.shape[0]),
            "candidates": int(self.output.samples),
            "ignored_agents": [int(a) for a in s.ignored],
            "losses": self.losses,
            "agents": agents,
        }

    def save_json(self, path: Path) -> Path:
        """The JSON document on one line, written atomically (a temporary file renamed into place).

        Unindented, so that json's C encoder writes it: an indented dump of K × N × 12 points goes through
        its pure-Python encoder instead, several times slower.
        """
        text = json.dumps(self.to_json()) + "\n"
        return atomic_write(Path(path), lambda tmp: tmp.write_text(text))

    def plot_input(self, title: str = "") -> PlotInput:
        """What every picture of this result shows: the scene (its truth when known), the samples, the
        guidance that produced them, and ``title`` as the first title line."""
        s = self.scene
        return PlotInput(s.history, s.mask, self.futures, s.agent_ids, s.goals, s.future, title, self.guidance)

    def plot(self, path: Path, title: str = "") -> Path:
        """A PNG of the scene (:func:`~gftd_core.predict.plotting.plot_scene`: the guidance line is added)."""
        return plot_scene(path, self.plot_input(title))

    def animate(self, path: Path, title: str = "") -> Path:
        """A GIF of the history, then the samples unrolling frame by frame (:mod:`gftd_core.predict.animation`)."""
        from gftd_core.predict.animation import animate

        return animate(path, self.plot_input(title))

    def animate_denoising(self, path: Path, title: str = "") -> Path:
        """A GIF of x̂0 of the first samples over the reverse diffusion steps, the guidance of each step in
        its title (:func:`~gftd_core.predict.animation.animate_denoising`).

        Needs x̂0 recorded while sampling: ``Sampler(..., options=SamplerOptions(record_x0=4))``
        (recording changes no sampled value). With a selector the recorded samples are the first
        drawn candidates, not the K returned.
        """
        from gftd_core.predict.animation import animate_denoising

        if self.output.denoising is None:
            raise ParameterError(
                "animate_denoising: x̂0 was not recorded; sample with options=SamplerOptions(record_x0=4)"
            )
        return animate_denoising(path, self.plot_input(title), self.output.denoising)


class Sampler:
    """A checkpoint plus guidance, ready to sample scenes.

    ``guidance``: a spec string as on the command line (``"rec,goal"``), term objects, or None (no
    guidance; :meth:`from_policy` takes the policy's); ``selector``: a selector or its spec
    (``"kmeans:candidates=60"``), the K made of more drawn samples (None: the samples themselves);
    ``policy``: a :class:`~gftd_core.predict.policy.SamplingPolicy`, a preset name or a TOML file (None:
    the checkpoint's ``sampling.toml``, else ``default``) for every other setting; ``agent_frame``
    overrides the policy's. Built by :func:`~gftd_core.predict.build.build_predictor`, as the CLI and
    the benchmarks build theirs.

    ``device``: where the model samples, ``cpu`` (None, the default), ``cuda``, ``cuda:N``, ``mps`` or
    ``auto`` (:func:`~gftd_core.host.runtime.resolve_device`; a device the machine lacks is a
    :class:`~gftd_core.host.errors.DeviceError`). The noise is drawn from a CPU generator seeded with
    ``seed`` and moved to the device, so a seed gives the same samples on every device up to float
    rounding; the results come back as NumPy arrays on the host. A kept ``Sampler`` answers later
    calls on new scenes with no reloading and no recompiling.

    ``compile``: the denoiser runs through ``torch.compile`` (:mod:`gftd_core.host.compiling`), for a
    sampler kept in a process to answer many calls (a planner's loop): its first calls trace and compile
    a graph per new shape class (a minute or more on a 2-core CPU, less from the per-user cache), later
    ones run faster (docs/choices.md has the figures); the same samples to float rounding.
    """

    def __init__(
        self,
        checkpoint: str | Path | TrajectoryModel = "all",
        guidance: Guidance = None,
        conditioners: Sequence[ConditionOperator] = (),
        steps: int | None = None,
        options: SamplerOptions | None = None,
        registries: Registries | None = None,
        max_memory_gib: float | None = DEFAULT_MAX_MEMORY_GIB,
        agent_frame: AgentFrame | None = None,
        selector: Selector | str | None = None,
        policy: SamplingPolicy | str | Path | None = None,
        device: str | torch.device | None = None,
        compile: bool = False,
    ) -> None:
        if not is_spec(guidance):
            _check_weights(guidance)
        _check_sampler_args(options, registries, selector, policy, conditioners)
        memory_ok = isinstance(max_memory_gib, numbers.Real) and not isinstance(max_memory_gib, bool)
        if max_memory_gib is not None and not (memory_ok and math.isfinite(max_memory_gib) and max_memory_gib > 0):
            raise ParameterError(f"max_memory_gib must be a positive number or None, got {max_memory_gib!r}")
        if not isinstance(compile, bool):
            raise ParameterError(f"compile must be True or False, got {compile!r}")
        self.max_memory_gib = max_memory_gib
        settings = {} if agent_frame is None else {"agent_frame": agent_frame}
        self.predictor = build_predictor(
            checkpoint, guidance, conditioners=conditioners, steps=steps, options=options, select=selector,
            registries=registries, policy=policy, device=device, compile=compile, **settings,
        )  # fmt: skip
        self.model = self.predictor.model
        self.device = self.predictor.device

    @classmethod
    def from_policy(
        cls,
        checkpoint: str | Path = "eth",
        policy: SamplingPolicy | str | Path | None = None,
        overrides: list[str] | dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> Sampler:
        """A sampler with everything from a policy, its guidance and selector included, as ``gftd sample``
        builds it: ``overrides`` are ``key=value`` settings (``["temperature=1", "guidance=rec,goal"]``)."""
        from gftd_core.model.checkpoint import resolve

        folder = resolve(checkpoint)
        if overrides is not None and not isinstance(overrides, (list, tuple, dict)):
            raise ParameterError(f"overrides: expected key=value strings or a dict, got {overrides!r:.60}")
        chosen = resolve_policy(policy, folder).with_overrides(overrides or [])
        return cls(checkpoint, chosen.guidance or None, selector=chosen.select, policy=chosen, **kwargs)

    def sample(
        self,
        scene: Scene | str | Path,
        samples: int = 20,
        seed: int = 0,
        goals: dict[int, tuple[float, float]] | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> SampleResult:
        """Draw ``samples`` joint futures of ``scene`` (a :class:`Scene` or a file path).

        Refuses (:class:`ResourceError`) a scene whose estimated memory per guided step
        (:func:`sampling_memory_bytes`) exceeds ``max_memory_gib``.
        """
        for label, value, low in (("samples", samples, 1), ("seed", seed, None)):
            if not isinstance(value, int) or isinstance(value, bool) or (low is not None and value < low):
                raise ParameterError(f"{label} must be an integer{' >= 1' if low else ''}, got {value!r}")
        if not 0 <= seed < 2**63:
            raise ParameterError(f"seed must be in 0 to 2^63 - 1, got {seed}")
        _check_sample_args(goals, progress)
        scene = scene if isinstance(scene, Scene) else load_scene(scene)
        if goals:
            scene = dataclasses.replace(scene, goals={**scene.goals, **_goal_items(goals)})
        g, gm = scene.goal_tensors()
        selector = self.predictor.selector
        self._check_memory(scene, samples if selector is None else selector.candidates)
        with torch.random.fork_rng(devices=[]):
            world, out = self.predictor.sample(
                scene.to_batch(), samples, generator_for(self.device, seed), g, gm, progress
            )
        world = world.cpu()
        finite = torch.isfinite(world[0]).flatten(1).all(dim=1)
        if not bool(finite.all()):
            raise SamplingError(
                f"{scene.name}: {int((~finite).sum())} of {samples} samples hold NaN or inf positions "
                "(the model's weights or a guidance term or operator produced them)"
            )
        used = [*self.predictor.sampler.terms, *self.predictor.sampler.conditioners]
        return SampleResult(scene, world[0].numpy(), out, used)

    def _check_memory(self, scene: Scene, samples: int) -> None:
        """Refuse a scene whose estimated memory per guided step exceeds the bound, saying how to proceed."""
        if self.max_memory_gib is None:
            return
        n = len(scene.agent_ids)
        params = getattr(self.model.denoiser, "params", None)
        hidden = int(getattr(params, "edge_width", None) or getattr(params, "hidden", 128))
        need = sampling_memory_bytes(n, samples, hidden) / 2**30
        if need <= self.max_memory_gib:
            return
        fit = int(self.max_memory_gib * 2**30 // sampling_memory_bytes(n, 1, hidden))
        advice = f"lower --samples to {fit} or less, " if fit >= 1 else ""
        shown = f"{need:.1f}" if need >= 0.1 else f"{need:.2g}"
        if float(shown) <= self.max_memory_gib:  # 4.04 is not "4.0 GiB, above the 4 GiB bound"
            shown = f"{need:.3g}"
        raise ResourceError(
            f"{scene.name}: {n} agents x {samples} samples need an estimated {shown} GiB per guided step, "
            f"above the {self.max_memory_gib:g} GiB bound; {advice}split the scene into groups of agents, "
            f"or raise the bound (--max-memory-gib {math.ceil(need)}, or Sampler(max_memory_gib={math.ceil(need)}))"
        )
