"""Matplotlib figures of a scene: one convention for every picture gftd writes.

The convention, stated by each figure's legend: the observed history solid, in the agent's
colour, ending in a filled triangle at the current position that points along the last step;
the K sampled futures faint (their opacity scales as 1/K, so where samples agree the colour is
dark, where they scatter it is pale) with their endpoints as dots; the ground truth dashed in the
agent's colour, only when it is known; a 1 m scale bar. Agent colours are matplotlib's tab10
without its red. Nothing else is drawn by the core: goals, obstacles and any other constraint
are drawn by the guidance terms and condition operators passed as ``guidance``, through their
optional ``draw(ax, view)`` method (a :class:`~gftd_core.data.view.SceneView`; docs/plugins.md),
so a goal appears exactly when a goal term or ``goalpin`` guided the samples. The title is the
caller's, followed by the names of the guidance used.

Every entry (:func:`scene_plot`, :func:`plot_scene`, the animations of
:mod:`gftd_core.predict.animation`, ``SampleResult.plot_input``) takes one :class:`PlotInput`: the
scene, the samples and the guidance travel together, so the callers cannot pass them in a different
order or forget the truth.

Matplotlib is imported inside the functions: the CLI imports this module at startup.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gftd_core.data.view import NEUTRAL, SceneView
from gftd_core.host.errors import PluginError
from gftd_core.predict.export import atomic_write

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
"""Agent colours: matplotlib's tab10 without its red (#d62728), cycled."""

FIGSIZE, DPI = (7.0, 7.0), 110


def agent_colours(agent_ids: Iterable[int]) -> dict[int, str]:
    """``{agent id: colour}``, :data:`PALETTE` in the agents' order."""
    return {int(a): PALETTE[i % len(PALETTE)] for i, a in enumerate(agent_ids)}


def guidance_label(guidance: Iterable[Any]) -> str:
    """``guidance: rec + gauss + goalpin`` from the terms and operators used ('' for none)."""
    names = [str(getattr(g, "name", None) or type(g).__name__) for g in guidance]
    return f"guidance: {' + '.join(names)}" if names else ""


def sample_alpha(samples: int) -> float:
    """The opacity of one sample: K overlapping samples are nearly opaque, a lone one pale."""
    return float(np.clip(3.0 / max(samples, 1), 0.05, 0.6))


def heading_marker(observed: np.ndarray) -> tuple[int, int, float] | str:
    """A triangle marker pointing along the last observed step (a circle without one: standing still)."""
    step = observed[-1] - observed[-2] if len(observed) > 1 else np.zeros(2)
    if float(np.hypot(*step)) < 1e-6:
        return "o"
    return (3, 0, float(np.degrees(np.arctan2(step[1], step[0]))) - 90.0)


@dataclass(frozen=True)
class PlotInput:
    """What a picture of one scene shows: the one argument of every plot and animation entry.

    ``history`` ``(N, H, 2)`` metres with ``mask`` ``(N, H)`` (True where observed), ``futures``
    ``(K, N, F, 2)``, ``agent_ids`` ``(N,)``, ``truth`` ``(N, F, 2)`` or None (an agent with a
    non-finite frame gets no dashed line). ``goals`` ``{agent id: (x, y)}`` reach only the guidance's
    ``draw``, through :meth:`view`: the core draws no goal itself. ``guidance``: every term and
    condition operator that produced the futures; each draws what it enforces, and their names make
    the title's second line under the caller's ``title``.
    """

    history: np.ndarray
    mask: np.ndarray
    futures: np.ndarray
    agent_ids: np.ndarray
    goals: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    truth: np.ndarray | None = None
    title: str = ""
    guidance: Sequence[Any] = ()

    def view(self) -> SceneView:
        """The :class:`~gftd_core.data.view.SceneView` a component's ``draw`` reads (numpy, agent colours)."""
        ids = np.asarray(self.agent_ids)
        history, mask = np.asarray(self.history, dtype=float), np.asarray(self.mask, bool)
        return SceneView(ids, history, mask, dict(self.goals or {}), agent_colours(ids))

    def titled(self, title: str) -> PlotInput:
        """The same input under another first title line."""
        return replace(self, title=title)

    def heading(self) -> str:
        """The title: the caller's line, then the guidance used (:func:`guidance_label`)."""
        return "\n".join(t for t in (self.title, guidance_label(self.guidance)) if t)


@dataclass
class ScenePlot:
    """A scene's figure, with the futures unrolled up to a chosen frame (:meth:`show`)."""

    figure: Figure
    axes: Axes
    starts: np.ndarray
    futures: np.ndarray
    truth: np.ndarray | None
    samples: list[Any]
    endpoints: list[Any]
    truths: list[Any]

    @property
    def frames(self) -> int:
        """Future frames F."""
        return int(self.futures.shape[2])

    def show(self, frames: int) -> list[Any]:
        """Draw the first ``frames`` future frames of the samples and the truth; returns the changed artists."""
        for i, start in enumerate(self.starts):
            paths = [np.vstack([start, f[:frames]]) for f in self.futures[:, i]]
            self.samples[i].set_segments(paths)
            self.endpoints[i].set_offsets(self.futures[:, i, frames - 1] if frames else np.empty((0, 2)))
        for i, line in enumerate(self.truths):
            if line is not None and self.truth is not None:
                line.set_data(*np.vstack([self.starts[i], self.truth[i, :frames]]).T)
        return [*self.samples, *self.endpoints, *(t for t in self.truths if t is not None)]


def _draw_history(ax: Axes, view: SceneView) -> np.ndarray:
    """History lines, heading markers and id labels; returns the current positions ``(N, 2)``."""
    starts = []
    for i, agent in enumerate(view.agent_ids):
        colour, observed = view.colour(agent), view.history[i][view.mask[i]]
        ax.plot(observed[:, 0], observed[:, 1], "-", color=colour, lw=2, solid_capstyle="round", zorder=3)
        marker = heading_marker(observed)
        ax.plot(*observed[-1], marker=marker, ms=9, color=colour, mec="black", mew=0.6, ls="none", zorder=5)
        label = {"fontsize": 8, "weight": "bold", "color": colour, "zorder": 6}
        ax.annotate(str(agent), observed[-1], xytext=(6, 6), textcoords="offset points", **label)
        starts.append(observed[-1])
    return np.asarray(starts, dtype=float)


def _draw_futures(
    ax: Axes, view: SceneView, starts: np.ndarray, futures: np.ndarray, truth: np.ndarray | None
) -> dict[str, list]:
    """Per agent one faint line collection of its samples, their endpoints, and its dashed truth where known."""
    from matplotlib.collections import LineCollection

    alpha = sample_alpha(futures.shape[0])
    drawn: dict[str, list] = {"samples": [], "endpoints": [], "truths": []}
    for i, (agent, start) in enumerate(zip(view.agent_ids, starts, strict=True)):
        colour = view.colour(agent)
        paths = [np.vstack([start, f]) for f in futures[:, i]]
        drawn["samples"].append(ax.add_collection(LineCollection(paths, colors=colour, alpha=alpha, lw=1.0)))
        ends = futures[:, i, -1]
        drawn["endpoints"].append(ax.scatter(*ends.T, s=7, color=colour, alpha=min(1.0, 2 * alpha), lw=0))
        known = truth is not None and bool(np.isfinite(truth[i]).all())
        line = ax.plot(*np.vstack([start, truth[i]]).T, "--", color=colour, lw=1.4, zorder=4)[0] if known else None
        drawn["truths"].append(line)
    return drawn


def _draw_guidance(ax: Axes, view: SceneView, guidance: Sequence[Any]) -> None:
    """Call ``draw(ax, view)`` of every term and operator that has one; a failure names it."""
    for component in guidance:
        draw = getattr(component, "draw", None)
        if not callable(draw):
            continue
        try:
            draw(ax, view)
        except Exception as exc:
            name = getattr(component, "name", type(component).__name__)
            raise PluginError(f"guidance '{name}': draw(ax, view) failed: {type(exc).__name__}: {exc}") from exc


def _legend(ax: Axes, entries: list[tuple[str, dict]], truth_shown: bool) -> None:
    """The convention (grey proxies: history, now, the caller's ``entries``, truth) then what the guidance
    drew, one entry per label."""
    from matplotlib.lines import Line2D

    proxies = [
        Line2D([], [], color=NEUTRAL, lw=2, label="history (observed)"),
        Line2D([], [], color=NEUTRAL, marker=(3, 0, -90), ms=8, mec="black", ls="none", label="now, heading"),
        *(Line2D([], [], color=NEUTRAL, label=label, **style) for label, style in entries),
    ]
    if truth_shown:
        proxies.append(Line2D([], [], color=NEUTRAL, ls="--", lw=1.4, label="ground truth"))
    handles, labels = ax.get_legend_handles_labels()
    drawn = {label: handle for handle, label in zip(handles, labels, strict=True) if not label.startswith("_")}
    labels = [p.get_label() for p in proxies] + list(drawn)
    ax.legend([*proxies, *drawn.values()], labels, fontsize=7, title="colour: agent (id beside it)", title_fontsize=7)


def _scale_bar(ax: Axes) -> None:
    """A 1 m bar in the lower right corner."""
    from matplotlib.font_manager import FontProperties
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    font = FontProperties(size=8)
    ax.add_artist(AnchoredSizeBar(ax.transData, 1.0, "1 m", "lower right", frameon=False, fontproperties=font))


def new_axes() -> tuple[Figure, Axes]:
    """A figure of :data:`FIGSIZE` on the Agg canvas (no display, no pyplot state) and its one axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(figure)
    return figure, figure.add_subplot()


def finish_axes(ax: Axes, data: PlotInput, view: SceneView, legend: list[tuple[str, dict]], truth_shown: bool) -> None:
    """What every picture ends with: the guidance's drawings, limits, labels, title, scale bar, legend.

    ``legend``: the entries of what the caller drew between the history and the truth, as
    ``(label, Line2D keywords)`` (the samples, their endpoints).
    """
    _draw_guidance(ax, view, data.guidance)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(data.heading(), fontsize=9)
    _scale_bar(ax)
    _legend(ax, legend, truth_shown)
    ax.figure.tight_layout()


def sample_legend(samples: int, what: str = "samples (dark: agree)") -> list[tuple[str, dict]]:
    """The legend entries of ``samples`` faint sample lines and their endpoint dots."""
    line = {"lw": 1, "alpha": max(sample_alpha(samples), 0.3)}
    return [(f"{samples} {what}", line), ("sample endpoints", {"marker": ".", "ls": "none"})]


def scene_plot(data: PlotInput) -> ScenePlot:
    """The figure of ``data``: its history, its futures in full, its truth and the guidance's drawings."""
    figure, ax = new_axes()
    view = data.view()
    starts = _draw_history(ax, view)
    futures, truth = np.asarray(data.futures), None if data.truth is None else np.asarray(data.truth)
    drawn = _draw_futures(ax, view, starts, futures, truth)
    plot = ScenePlot(figure, ax, starts, futures, truth, **drawn)
    finish_axes(ax, data, view, sample_legend(int(futures.shape[0])), any(t is not None for t in drawn["truths"]))
    return plot


def plot_scene(path: Path, data: PlotInput) -> Path:
    """Write :func:`scene_plot`'s figure of ``data`` to ``path`` (PNG, or the format its suffix names), atomically."""
    figure = scene_plot(data).figure
    return atomic_write(Path(path), lambda tmp: figure.savefig(tmp, format=Path(path).suffix[1:] or "png"))
