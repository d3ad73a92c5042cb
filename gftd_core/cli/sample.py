"""``gftd sample``: guided joint futures for one scene, as JSON (and a PNG with ``--plot``)."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import Progress

from gftd_core.cli.state import registries
from gftd_core.host.errors import ParameterError
from gftd_core.host.sampler import SamplerOptions
from gftd_core.predict.export import spread_summary, spread_text
from gftd_core.predict.memory import DEFAULT_MAX_MEMORY_GIB
from gftd_core.predict.policy import SamplingPolicy, resolve_policy

DEMO_SCENE = "demo_scene.json"
DENOISING_SAMPLES = 4
"""Samples whose x̂0 ``--animate-denoising`` records and draws (the first ones; fewer if K is smaller)."""

StepsOption = Annotated[
    int | None, typer.Option(min=1, help="Sampling steps (default: 50, or all the model's if fewer).")
]
AgentFrameOption = Annotated[
    str | None,
    typer.Option(
        help="Agent frames: auto (a line or quadratic fit if noisy), observed, fitted, curve (default: policy's)."
    ),
]
TemperatureOption = Annotated[
    float | None,
    typer.Option(
        help="Sampling temperature: 1 is Alg. 1, lower trades diversity for accuracy (default: the policy's)."
    ),
]
JacobianOption = Annotated[
    float | None,
    typer.Option(
        help="SNR from which guidance holds the denoiser's output fixed (a forward pass per step); "
        "inf: through the denoiser at every step, as in Alg. 1 (the default)."
    ),
]
FastJacobianOption = Annotated[
    bool | None,
    typer.Option(
        "--fast-jacobian/--exact-jacobian",
        help="Guidance through the denoiser's cheaper node-path Jacobian, or its exact one (default: fast).",
    ),
]
PolicyOption = Annotated[
    str | None,
    typer.Option(
        "--policy",
        help="Sampling policy: default, paper, fast or a TOML file (default: the checkpoint's, else default).",
    ),
]
SetOption = Annotated[
    list[str] | None, typer.Option("--set", help="Override one policy setting, key=value (repeatable).")
]
SelectOption = Annotated[
    str | None,
    typer.Option(help="Summarise more drawn samples by the K returned, e.g. kmeans:candidates=60 (default: none)."),
]
CompileOption = Annotated[
    bool,
    typer.Option(
        "--compile/--no-compile",
        help="Sample through torch.compile: the same samples to float rounding, faster after a warm-up "
        "(docs/choices.md).",
    ),
]
DeviceOption = Annotated[
    str,
    typer.Option("--device", help="Where the model runs: cpu, cuda, cuda:N, mps or auto (CUDA, else MPS, else CPU)."),
]
ThreadsOption = Annotated[
    int | None,
    typer.Option(
        "--threads", min=1, help="CPU threads for torch (default: usable cores / processes; docs/choices.md)."
    ),
]
"""Options of ``gftd sample`` and ``gftd eval`` (``CompileOption``: ``eval`` and ``bench paper``; ``gftd train``:
the last two)."""


def parse_goal(text: str) -> tuple[int, tuple[float, float]]:
    """``AGENT:X,Y`` -> ``(agent, (x, y))``."""
    try:
        agent, xy = text.split(":")
        x, y = xy.split(",")
        goal = int(agent), (float(x), float(y))
    except ValueError:
        raise ParameterError(f"--goal '{text}' must look like AGENT:X,Y (for example 3:1.5,-2.0)") from None
    if not all(math.isfinite(v) for v in goal[1]):
        raise ParameterError(f"--goal '{text}': X and Y must be finite numbers")
    return goal


def parse_goals(texts: list[str]) -> dict[int, tuple[float, float]]:
    """Every ``--goal AGENT:X,Y``; an agent given two goals is an error, not the last one winning."""
    goals: dict[int, tuple[float, float]] = {}
    for text in texts:
        agent, point = parse_goal(text)
        if agent in goals:
            raise ParameterError(f"--goal: agent {agent} is given two goals ({goals[agent]} and {point})")
        goals[agent] = point
    return goals


def check_outputs(scene: Path, out: Path, plot: Path | None, output_format: str) -> Path | None:
    """Refuse, before any sampling, outputs that would fail or destroy something; the PNG path (None
    without ``--plot``: no picture is drawn, which saves matplotlib's 1-2 s).

    The output may not be the input scene, an existing folder (for JSON and CSV) or under a regular
    file; the plot must be a ``.png`` other than the output. Missing folders are created, as ``eval`` does.
    """
    png = plot
    if str(out) in ("", ".") or out.name == "":
        raise ParameterError("--out: give a file name")
    if out.resolve() == scene.resolve():
        raise ParameterError(f"--out {out} is the input scene; choose another file")
    if output_format != "sgan" and out.is_dir():
        raise ParameterError(f"--out {out} is a folder; give a file name inside it")
    if png is not None and png.suffix.lower() != ".png":
        raise ParameterError(f"--plot {png}: the picture is a PNG; give a name ending in .png")
    if png is not None and png.resolve() == out.resolve():
        raise ParameterError(f"--plot {png} is the same file as --out")
    for folder in {out.parent} | ({png.parent} if png is not None else set()):
        prepare_folder(folder)
    return png


def prepare_folder(folder: Path) -> None:
    """Create ``folder`` (and its parents) for an output; a regular file in the way is a one-line error."""
    blocker = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise ParameterError(f"cannot write under {folder}: {blocker} is a file")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create the folder {folder} ({exc.strerror or exc})") from None


def check_animations(out: Path, png: Path | None, **gifs: Path | None) -> None:
    """Refuse, before sampling, an animation (``--animate``, ``--animate-denoising``) named neither ``.gif``
    nor ``.mp4`` (an MP4 without an ffmpeg too), or named as another output; create its folder."""
    from gftd_core.predict.animation import check_movie_path

    taken: dict[Path, str] = {out.resolve(): "--out", **({png.resolve(): "--plot"} if png is not None else {})}
    for option, gif in gifs.items():
        if gif is None:
            continue
        flag = "--" + option.replace("_", "-")
        check_movie_path(flag, gif)
        if gif.resolve() in taken:
            raise ParameterError(f"{flag} {gif} is the same file as {taken[gif.resolve()]}")
        taken[gif.resolve()] = flag
        blocker = next((p for p in (gif.parent, *gif.parent.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise ParameterError(f"cannot write under {gif.parent}: {blocker} is a file")
        gif.parent.mkdir(parents=True, exist_ok=True)


def reach_notes(terms: list, scene: Any, goals: dict[int, tuple[float, float]]) -> list[str]:
    """One line per goal further from its agent than a goal term's ``max_speed`` reaches in the horizon."""
    from gftd_core.data.scene import HORIZON_S

    notes = []
    index = {int(a): i for i, a in enumerate(scene.agent_ids)}
    for term in terms:
        speed = getattr(term, "max_speed", None) if getattr(term, "uses_goals", False) else None
        if speed is None:
            continue
        for agent, (x, y) in {**scene.goals, **goals}.items():
            if agent not in index:
                continue
            here = scene.history[index[agent], -1]
            distance = math.hypot(x - here[0], y - here[1])
            if distance > speed * HORIZON_S:
                notes.append(
                    f"goal of agent {agent} is {distance:.1f} m away, beyond {speed * HORIZON_S:g} m "
                    f"({term.name}:max_speed={speed:g} m/s for {HORIZON_S:g} s): aiming at the point on the way"
                )
    return notes


def cli_policy(checkpoint: str, policy: str | None, sets: list[str] | None, **shorthand: Any) -> SamplingPolicy:
    """The policy of a command: ``--policy`` (or the checkpoint's, else ``default``), then each ``--set``,
    then the shorthand options given (``--temperature`` is ``--set temperature=...``)."""
    from gftd_core.model.checkpoint import resolve
    from gftd_core.predict.predictor import check_agent_frame

    if shorthand.get("agent_frame") is not None:
        check_agent_frame(shorthand["agent_frame"])
    guidance = shorthand.get("guidance")
    if guidance is not None and not guidance.strip():
        raise ParameterError("--guidance '': name at least one term (e.g. rec), or none for unguided samples")
    if guidance is not None and guidance.strip().lower() == "none":
        shorthand["guidance"] = ""
    chosen = resolve_policy(policy, resolve(checkpoint)).with_overrides(sets or [])
    return chosen.with_overrides({k: v for k, v in shorthand.items() if v is not None})


def sampler_options(
    on_nonfinite: str = "raise",
    clip: float | None = None,
    temperature: float | None = None,
    jacobian_snr: float | None = None,
    fast_jacobian: bool | None = None,
    record_x0: int = 0,
) -> SamplerOptions:
    """``--on-nonfinite``, ``--clip``, ``--temperature``, ``--jacobian-snr`` and ``--fast-jacobian`` as options;
    ``record_x0``: samples per window whose x̂0 is recorded at every step (``--animate-denoising``)."""
    if on_nonfinite not in ("raise", "skip"):
        raise ParameterError(f"--on-nonfinite '{on_nonfinite}': expected raise or skip")
    if clip is not None and not (math.isfinite(clip) and clip > 0):
        raise ParameterError(f"--clip {clip}: expected a positive number")
    if temperature is not None and not (math.isfinite(temperature) and temperature > 0):
        raise ParameterError(f"--temperature {temperature}: expected a positive number")
    if jacobian_snr is not None and not jacobian_snr > 0:
        raise ParameterError(f"--jacobian-snr {jacobian_snr}: expected a positive number or inf")
    return SamplerOptions(
        clip=clip,
        on_nonfinite=on_nonfinite,  # type: ignore[arg-type]
        temperature=temperature,
        jacobian_snr=jacobian_snr,
        fast_jacobian=fast_jacobian,
        record_x0=record_x0,
    )


FORMATS = ("json", "csv", "sgan")


def write_samples(result: Any, out: Path, output_format: str) -> Path:
    """The samples in ``--format``: the JSON document, CSV rows or Social-GAN text files (a folder)."""
    from gftd_core.predict.export import to_csv, to_sgan

    scene = result.scene
    if output_format == "json":
        return result.save_json(out)
    if output_format == "csv":
        return to_csv(out, result.futures, scene.agent_ids, scene.frame)
    if output_format == "sgan":
        return to_sgan(
            out.with_suffix(""), result.futures, scene.agent_ids, scene.frame, history=scene.history, mask=scene.mask
        )
    raise ParameterError(f"--format '{output_format}': expected one of {', '.join(FORMATS)}")


def sample_command(
    ctx: typer.Context,
    scene: Annotated[
        Path | None, typer.Argument(help="Scene: Social-GAN text or JSON (default: bundled demo).")
    ] = None,
    checkpoint: Annotated[
        str | None,
        typer.Option(
            help="Bundled model name (all, eth, hotel, ...) or a folder (default: for a benchmark test "
            "recording the model that never saw it, else all)."
        ),
    ] = None,
    guidance: Annotated[
        str | None, typer.Option(help="Terms, e.g. rec,rep,goal:tolerance=0.2 (default: the policy's).")
    ] = None,
    goal: Annotated[list[str] | None, typer.Option(help="Goal AGENT:X,Y in metres (repeatable).")] = None,
    noise_std: Annotated[float | None, typer.Option(help="Sensor noise σ (m): adds/sets the gauss term.")] = None,
    samples: Annotated[int, typer.Option(min=1, help="Joint samples K.")] = 20,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    steps: StepsOption = None,
    frame: Annotated[int | None, typer.Option(help="Current frame of a text scene (default: its last).")] = None,
    agent_frame: AgentFrameOption = None,
    temperature: TemperatureOption = None,
    jacobian_snr: JacobianOption = None,
    fast_jacobian: FastJacobianOption = None,
    select: SelectOption = None,
    policy: PolicyOption = None,
    set_: SetOption = None,
    out: Annotated[Path, typer.Option(help="Output file (a folder for --format sgan).")] = Path("gftd_sample.json"),
    output_format: Annotated[
        str, typer.Option("--format", help="json (scene, samples, losses), csv (sample,agent,frame,x,y) or sgan.")
    ] = "json",
    animate: Annotated[
        Path | None, typer.Option(help="Also write a GIF (.gif) or MP4 (.mp4) of the samples unrolling.")
    ] = None,
    animate_denoising: Annotated[
        Path | None,
        typer.Option(
            help=f"Also write a GIF or MP4 of x̂0 of the first {DENOISING_SAMPLES} samples over the diffusion steps, "
            "each step's guidance in its title."
        ),
    ] = None,
    plot: Annotated[Path | None, typer.Option(help="Also draw the scene and samples as this PNG.")] = None,
    progress: Annotated[bool, typer.Option(help="Progress bar over diffusion steps.")] = True,
    on_nonfinite: Annotated[
        str, typer.Option(help="Non-finite guidance gradient: raise (an error naming the term) or skip its rows.")
    ] = "raise",
    clip: Annotated[
        float | None, typer.Option(help="Bound on the norm of each row's guidance change per step.")
    ] = None,
    max_memory_gib: Annotated[
        float, typer.Option(help="Refuse scenes whose estimated memory per guided step exceeds this (GiB).")
    ] = DEFAULT_MAX_MEMORY_GIB,
    device: DeviceOption = "cpu",
    threads: ThreadsOption = None,
) -> None:
    """Sample K joint futures of a scene under the chosen guidance."""
    from gftd_core.api import Sampler
    from gftd_core.data.root import model_for
    from gftd_core.data.scene import load_scene
    from gftd_core.host.runtime import resolve_device, set_threads
    from gftd_core.host.spec import build_guidance, merge_entry, parse_spec

    set_threads(threads)
    where = resolve_device(device)  # a device this machine lacks: one line, before any work
    if output_format not in FORMATS:
        raise ParameterError(f"--format '{output_format}': expected one of {', '.join(FORMATS)}")
    if not 0 <= seed < 2**63:
        raise ParameterError(f"--seed {seed}: expected 0 to 2^63 - 1")
    record = 0 if animate_denoising is None else DENOISING_SAMPLES
    options = sampler_options(on_nonfinite, clip, temperature, jacobian_snr, fast_jacobian, record)
    path = scene or Path(str(resources.files("gftd_core") / "assets" / DEMO_SCENE))
    if checkpoint is None:
        checkpoint = model_for(path)
        typer.echo(f"model: {checkpoint} (--checkpoint to choose another)", err=True)
    chosen = cli_policy(
        checkpoint, policy, set_, guidance=guidance, agent_frame=agent_frame, temperature=temperature,
        jacobian_snr=jacobian_snr, fast_jacobian=fast_jacobian, select=select,
    )  # fmt: skip
    regs = registries(ctx)
    spec = parse_spec(chosen.guidance) if chosen.guidance else []
    if noise_std is not None:
        spec = merge_entry(spec, "gauss", noise_std=noise_std)
    terms, conditioners = build_guidance(spec, regs)
    png = check_outputs(path, out, plot, output_format)
    check_animations(out, png, animate=animate, animate_denoising=animate_denoising)
    the_scene = load_scene(path, frame)
    goals = parse_goals(goal or [])
    if the_scene.ignored:
        typer.echo(
            f"ignored agents (absent at frame {the_scene.frame}, or seen only there): {the_scene.ignored}",
            err=True,
        )
    if goals and not any(getattr(c, "uses_goals", False) for c in [*terms, *conditioners]):
        typer.echo("note: --goal has no effect without a goal term (e.g. --guidance rec,goal)", err=True)
    sampler = Sampler(
        checkpoint, terms, conditioners, steps, options, regs, max_memory_gib, selector=chosen.select, policy=chosen,
        device=where,
    )  # fmt: skip
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("sampling", total=sampler.predictor.step_count(the_scene.to_batch()))
        result = sampler.sample(the_scene, samples, seed, goals, lambda n: bar.update(task, advance=n))
    for note in reach_notes(terms, the_scene, goals):  # after sampling: goals beyond any reach were refused there
        typer.echo(f"note: {note}", err=True)
    if result.output.skipped_rows:
        skipped = result.output.skipped_rows
        typer.echo(f"note: skipped {skipped} non-finite guidance steps of a sample (--on-nonfinite skip)", err=True)
    written = write_samples(result, out, output_format)
    drawn = "" if png is None else f" and {result.plot(png, title=path.name)}"
    if animate is not None:
        result.animate(animate, title=path.name)
    if animate_denoising is not None:
        result.animate_denoising(animate_denoising, title=path.name)
    losses = ", ".join(f"{k}={sum(v) / len(v):.3f}" for k, v in result.losses.items())
    fit = f"history error {result.history_error:.3f} m" + (f"; final losses {losses}" if losses else "")
    spread = spread_text(spread_summary(result.futures, the_scene.agent_ids))
    typer.echo(f"wrote {written}{drawn} ({samples} samples, {len(the_scene.agent_ids)} agents; {fit}; {spread})")
