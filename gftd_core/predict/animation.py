"""Animated GIFs of a scene: the samples unrolling in time, and x̂0 evolving over the reverse process.

:func:`animate`: the frames are :func:`~gftd_core.predict.plotting.scene_plot`'s figure (same
convention, same guidance drawings, the limits of the full futures) with the first ``j`` future
frames shown, ``j = 0 .. F``: F + 1 frames, the first the history alone.

:func:`animate_denoising`: one frame per reverse diffusion step, from pure noise to the last step,
showing the Tweedie estimate x̂0 (Alg. 1 line 5) of the first few samples as the sampler recorded it
(``SamplerOptions.record_x0``, :class:`~gftd_core.host.sampler.DenoisingTrace`), then a last frame
with the finished samples: S + 1 frames. x̂0 is the whole window (history frames and future), so the
picture shows how reconstruction guidance pulls its history part onto the observed one and how the
future settles; each frame's title names the step, its SNR and the loss of every term that guided
it (an unguided step says so). History, truth, scale bar and the guidance's own drawings are those of
the plot; the limits are the finished picture's, so early x̂0 (nearly noise) leaves the frame.

Both write a GIF with matplotlib's ``PillowWriter`` (Pillow is a matplotlib dependency), or an MP4
(H.264) with its ``FFMpegWriter`` where an ffmpeg exists: matplotlib's ``animation.ffmpeg_path`` (by
default ``ffmpeg`` on the PATH), else the binary that the optional ``imageio-ffmpeg`` package ships
(``pip install "gftd[mp4]"``). :func:`check_movie_path` refuses any other name before sampling.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from gftd_core.host.errors import ParameterError
from gftd_core.host.sampler import DenoisingTrace
from gftd_core.predict.export import atomic_write
from gftd_core.predict.plotting import (
    PlotInput,
    _draw_history,
    finish_axes,
    new_axes,
    sample_alpha,
    scene_plot,
)

FPS = 2.5
"""Animation frames per second: real time at the data's 0.4 s per frame."""

DENOISING_FPS = 8.0
"""Frames (diffusion steps) per second of :func:`animate_denoising`: 50 steps in about 6 s."""

X0 = r"$\hat{x}_0$"
"""x̂0 as matplotlib mathtext (the combining hat is not in every font)."""


MOVIE_SUFFIXES = (".gif", ".mp4")


def ffmpeg_path() -> str | None:
    """The ffmpeg an MP4 is written with: matplotlib's ``animation.ffmpeg_path`` if it runs, else
    ``imageio-ffmpeg``'s bundled binary, else None."""
    import matplotlib

    found = shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def check_movie_path(flag: str, path: Path) -> None:
    """Refuse a movie name that is neither ``.gif`` nor ``.mp4``, or an ``.mp4`` without an ffmpeg."""
    suffix = Path(path).suffix.lower()
    if suffix not in MOVIE_SUFFIXES:
        raise ParameterError(f"{flag} {path}: give a name ending in .gif or .mp4")
    if suffix == ".mp4" and ffmpeg_path() is None:
        raise ParameterError(
            f"{flag} {path}: an MP4 needs ffmpeg, and none was found (install ffmpeg, or "
            'pip install "gftd[mp4]"); or give a name ending in .gif'
        )


def _save(movie: Any, path: Path, fps: float) -> Path:
    """Write ``movie`` (a ``FuncAnimation``) atomically as a GIF or, for ``.mp4``, an H.264 MP4."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter

    check_movie_path("animation", path)
    if Path(path).suffix.lower() == ".gif":
        return atomic_write(Path(path), lambda tmp: movie.save(tmp, writer=PillowWriter(fps=fps)))
    even = ["-vf", "scale=trunc(iw/2)*2:trunc(ih/2)*2", "-pix_fmt", "yuv420p"]  # what players accept
    writer = FFMpegWriter(fps=fps, codec="h264", extra_args=even)
    with matplotlib.rc_context({"animation.ffmpeg_path": ffmpeg_path()}):
        return atomic_write(Path(path), lambda tmp: movie.save(tmp, writer=writer))


def animate(path: Path, data: PlotInput, fps: float = FPS) -> Path:
    """Write the GIF or MP4 of ``data.futures`` (K, N, F, 2) unrolling after its history to ``path``: F + 1 frames."""
    from matplotlib.animation import FuncAnimation

    plot = scene_plot(data)
    movie = FuncAnimation(plot.figure, plot.show, frames=range(plot.frames + 1), blit=False, repeat=False)
    return _save(movie, Path(path), fps)


def step_caption(trace: DenoisingTrace, j: int, window: int = 0) -> str:
    """The title line of frame ``j``: the step, its SNR and each guiding term's mean loss over the shown samples.

    ``"x̂0 at step 31/50 (t = 380, SNR 0.52): guided by rec 0.45, goal 1.2"``; an unguided step
    (below ``min_snr``, or no term active there) says ``no guidance``; operators applied after every
    step follow (``then goalpin``); the last frame is ``"the samples after 50 steps"``.
    """
    then = f"; then {' + '.join(trace.conditioners)}" if trace.conditioners else ""
    if j >= trace.steps:
        return f"the samples after {trace.steps} steps"
    losses = trace.losses[j]
    guided = ", ".join(f"{name} {float(value[window].mean()):.3g}" for name, value in losses.items())
    what = f"guided by {guided}" if guided else "no guidance"
    return f"{X0} at step {j + 1}/{trace.steps} (t = {trace.timesteps[j]}, SNR {trace.snr[j]:.2g}): {what}{then}"


def animate_denoising(
    path: Path, data: PlotInput, trace: DenoisingTrace, window: int = 0, fps: float = DENOISING_FPS
) -> Path:
    """Write the GIF or MP4 of x̂0 of ``trace``'s recorded samples over the reverse process to ``path``: S + 1 frames.

    ``data`` gives the scene (history, truth, guidance drawn as in the plot; its ``futures`` are not
    drawn), ``window`` the trace's window that is this scene. Each frame redraws one line per
    recorded sample and agent through all T frames of its x̂0 (history part included), and its
    endpoint; the title's last line is :func:`step_caption`.
    """
    from matplotlib.animation import FuncAnimation
    from matplotlib.collections import LineCollection

    worlds = trace.worlds[:, window].numpy()  # (S + 1, R, N, T, 2)
    agents = len(data.agent_ids)
    if worlds.ndim != 5 or worlds.shape[-1] != 2 or worlds.shape[2] != agents:
        raise ParameterError(
            f"denoising trace of shape {tuple(worlds.shape)}: expected (steps + 1, samples, {agents} agents, "
            "frames, 2) metres (a problem without a decoder records latents, which cannot be drawn)"
        )
    figure, ax = new_axes()
    view = data.view()
    starts = _draw_history(ax, view)
    samples, alpha = worlds.shape[1], sample_alpha(worlds.shape[1])
    lines, ends, truth_shown = [], [], False
    for i, agent in enumerate(view.agent_ids):
        colour = view.colour(agent)
        lines.append(ax.add_collection(LineCollection(list(worlds[-1, :, i]), colors=colour, alpha=alpha, lw=1.2)))
        ends.append(ax.scatter(*worlds[-1, :, i, -1].T, s=9, color=colour, alpha=min(1.0, 2 * alpha), lw=0))
        truth = None if data.truth is None else np.asarray(data.truth)[i]
        if truth is not None and bool(np.isfinite(truth).all()):
            ax.plot(*np.vstack([starts[i], truth]).T, "--", color=colour, lw=1.4, zorder=4)
            truth_shown = True
    style = {"lw": 1.2, "alpha": max(alpha, 0.3)}
    legend = [(f"{X0} of {samples} samples (all frames)", style), (f"{X0} endpoints", {"marker": ".", "ls": "none"})]
    finish_axes(ax, data, view, legend, truth_shown)
    # The finished picture's limits for every frame: the equal aspect is applied once to the data
    # limits, which are then fixed (the box keeps the aspect; redrawn segments never rescale).
    ax.apply_aspect()
    ax.set_xlim(ax.get_xlim())
    ax.set_ylim(ax.get_ylim())
    ax.set_aspect("equal", adjustable="box")
    heading = data.heading()

    def show(j: int) -> list:
        for i in range(agents):
            lines[i].set_segments(list(worlds[j, :, i]))
            ends[i].set_offsets(worlds[j, :, i, -1])
        ax.set_title("\n".join(t for t in (heading, step_caption(trace, j, window)) if t), fontsize=9)
        return [*lines, *ends]

    show(trace.steps)
    figure.tight_layout()  # room for the caption line
    movie = FuncAnimation(figure, show, frames=range(trace.steps + 1), blit=False, repeat=False)
    return _save(movie, Path(path), fps)
