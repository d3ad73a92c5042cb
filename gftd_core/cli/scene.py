"""``gftd scene ...``: write a scene file to start from (the bundled demo, or one cut from Social-GAN text).

Mounted by :mod:`gftd_core.cli.app` as ``app.add_typer(scene_app, name="scene")``. Both commands
print a JSON scene (docs/scene-format.md) to stdout::

    gftd scene demo > my_scene.json
    gftd scene from-sgan biwi_eth.txt --frame 3000 > my_scene.json

Errors are :class:`~gftd_core.host.errors.GftdError` subclasses; the main CLI prints them as one line.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer

from gftd_core.cli.sample import DEMO_SCENE
from gftd_core.data.scene import Scene, scene_from_sgan

scene_app = typer.Typer(
    help="Write a JSON scene to stdout: the bundled demo, or one from Social-GAN text.", no_args_is_help=True
)


def scene_json(scene: Scene, description: str) -> dict[str, Any]:
    """``scene`` in the JSON scene format: ids, 8-entry histories (``null`` where missing) and goals."""
    agents = []
    for agent, track, seen in zip(scene.agent_ids, scene.history, scene.mask, strict=True):
        history = [p.tolist() if s else None for p, s in zip(track, seen, strict=True)]
        entry: dict[str, Any] = {"id": int(agent), "history": history}
        if int(agent) in scene.goals:
            entry["goal"] = list(scene.goals[int(agent)])
        agents.append(entry)
    return {"description": description, "agents": agents}


@scene_app.command("demo")
def demo_command() -> None:
    """Print the bundled demo scene (what 'gftd sample' reads without a scene argument)."""
    typer.echo((resources.files("gftd_core") / "assets" / DEMO_SCENE).read_text().rstrip("\n"))


@scene_app.command("from-sgan")
def from_sgan_command(
    file: Annotated[Path, typer.Argument(help="Social-GAN text file: 'frame ped x y' per line.")],
    frame: Annotated[int | None, typer.Option(help="Current frame (default: the file's last).")] = None,
) -> None:
    """Print the JSON scene of FILE at --frame: each present agent's 8 observed frames ending there."""
    scene = scene_from_sgan(file, frame)
    if scene.ignored:
        typer.echo(f"ignored agents (absent at frame {scene.frame}, or seen only there): {scene.ignored}", err=True)
    if scene.future is not None:
        typer.echo("note: the ground truth after the frame is not part of a JSON scene; sample FILE for it", err=True)
    typer.echo(json.dumps(scene_json(scene, f"{file.name} at frame {scene.frame} (gftd scene from-sgan)"), indent=1))
