"""Bad input across the CLI and the Python API: each case is answered by one line naming what is wrong.

:data:`CASES` is the table. A CLI case is ``gftd ARGS`` run in-process through
:func:`gftd_core.cli.app.main`: exit code 2, nothing on stdout, exactly one stderr line
``error: ...`` matching the case's pattern, no traceback. An API case is a call that must
raise the case's :class:`~gftd_core.host.errors.GftdError` subclass with a one-line message
matching the pattern. A few CLI cases also run through ``python -m gftd_core.cli.app``.

``docs/reliability.md`` lists every case with the message it gets; refresh that table with
``GFTD_UPDATE_DOCS=1 python -m pytest tests/test_bad_inputs.py`` after changing a case or a message.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import TINY_CONFIG, TINY_EPOCHS, run_cli
from safetensors.torch import load_file, save_file

from gftd_core.api import Sampler
from gftd_core.cli.app import main
from gftd_core.data.scene import Scene, load_scene
from gftd_core.data.sgan import read_sgan_file
from gftd_core.host.errors import (
    DataError,
    GftdError,
    ParameterError,
    PluginError,
    ResourceError,
    SamplingError,
    UnknownComponentError,
)
from gftd_core.host.guidance import FunctionTerm
from gftd_core.host.loading import load_registries
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.model.checkpoint import CheckpointError, load_model, sha256_file
from gftd_core.model.edge_kernels import check_compile_env
from gftd_core.plugin import gaussian_energy, to_local
from gftd_core.train.config import ConfigError, load_config
from gftd_guidance.corruptions import Noise
from gftd_guidance.repaint import Repaint
from gftd_guidance.terms import Goal, Reconstruction, Repeller

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "reliability.md"
TABLE_START, TABLE_END = "<!-- bad-inputs:start -->", "<!-- bad-inputs:end -->"


# -- the environment a case builds its input in -----------------------------------------------------


def _walk(start: tuple[float, float], velocity: tuple[float, float]) -> list[list[float]]:
    return [[start[0] + velocity[0] * 0.4 * f, start[1] + velocity[1] * 0.4 * f] for f in range(8)]


GOOD_AGENTS = [{"id": 1, "history": _walk((0, 0), (1, 0))}, {"id": 2, "history": _walk((0, 2), (0.5, -0.5))}]


def _rows_text(rows: list[tuple[float, float, float, float]]) -> str:
    return "".join(f"{f:g} {p:g} {x:g} {y:g}\n" for f, p, x, y in rows)


GOOD_ROWS = [(f, p, 0.04 * f, float(p)) for f in range(0, 200, 10) for p in (1, 2)]
"""Two agents walking along x for frames 0, 10, ..., 190: a good Social-GAN scene."""

NAN_TERM = """
from gftd_core.host.guidance import Term, TermParams
from gftd_core.host.hookspecs import hookimpl


class NanTerm(Term):
    '''A broken term: its loss is NaN.'''

    name = "nanterm"

    def raw_loss(self, ctx):
        return ctx.world.sum((1, 2, 3)) * float("nan")


@hookimpl
def register_guidance(register):
    register("nanterm", NanTerm, TermParams)
"""


@dataclass
class Env:
    """Temporary files, the tiny checkpoint and data root a case builds its input from."""

    tmp: Path
    checkpoint: Path
    data_root: Path
    install: Callable[..., Path]

    def file(self, name: str, content: str | bytes) -> Path:
        path = self.tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
        return path

    def scene(self, name: str, doc: Any) -> Path:
        return self.file(name, doc if isinstance(doc, str) else json.dumps(doc))

    def good_scene(self) -> Path:
        return self.scene("good.json", {"agents": GOOD_AGENTS})

    def sample(self, *extra: str, scene: Path | None = None) -> list[str]:
        """``gftd sample`` on the tiny checkpoint, 2 samples, into ``tmp/out.json``."""
        args = ["sample", str(scene or self.good_scene()), "--checkpoint", str(self.checkpoint)]
        return [*args, "--samples", "2", "--no-progress", "--out", str(self.tmp / "out.json"), *extra]

    def checkpoint_copy(
        self, meta: Callable[[dict], Any] | None = None, files: Callable[[Path], Any] | None = None
    ) -> Path:
        """A copy of the tiny checkpoint, ``model.json`` edited by ``meta``, the folder by ``files``."""
        folder = self.tmp / "ckpt"
        shutil.copytree(self.checkpoint, folder)
        if meta is not None:
            doc = json.loads((folder / "model.json").read_text())
            meta(doc)
            (folder / "model.json").write_text(json.dumps(doc))
        if files is not None:
            files(folder)
        return folder

    def plugin_dir(self, source: str, name: str = "local_plugin") -> Path:
        folder = self.tmp / "plugins"
        self.file(f"plugins/{name}.py", source)
        return folder

    def run_folder(self) -> Path:
        """A copy of the tiny checkpoint's training run (``best/`` and ``last/`` with train state)."""
        out = self.tmp / "run"
        shutil.copytree(self.checkpoint.parent, out)
        return out

    def config(self, name: str, text: str) -> Path:
        return self.file(name, text)


@dataclass(frozen=True)
class Case:
    """One bad input: ``build(env)`` gives CLI args (``where="cli"``) or a call (``"api"``)."""

    id: str
    where: str
    what: str
    build: Callable[[Env], Any]
    match: str
    error: type[GftdError] = GftdError


def _edit(path: Path, old: str, new: str) -> None:
    path.write_text(path.read_text().replace(old, new))


def _truncate(path: Path, size: int = 100) -> None:
    path.write_bytes(path.read_bytes()[:size])


def _drop_sha(doc: dict) -> None:
    doc.pop("files_sha256")


def _nan_weights(folder: Path) -> None:
    state = load_file(str(folder / "model.safetensors"))
    first = sorted(state)[0]
    state[first] = torch.full_like(state[first], math.nan)
    save_file(state, str(folder / "model.safetensors"))
    meta = json.loads((folder / "model.json").read_text())
    meta["files_sha256"]["model.safetensors"] = sha256_file(folder / "model.safetensors")
    (folder / "model.json").write_text(json.dumps(meta))


def _fewer_components(doc: dict) -> None:
    doc["pca"].update(k=3, components=doc["pca"]["components"][:3], std=doc["pca"]["std"][:3])
    doc["pca"]["explained_variance_ratio"] = doc["pca"]["explained_variance_ratio"][:3]


def _crowd(n: int) -> dict:
    rng = np.random.default_rng(0)
    starts = rng.uniform(-30, 30, (n, 2))
    return {"agents": [{"id": i + 1, "history": _walk(tuple(starts[i]), (1.0, 0.0))} for i in range(n)]}


def _train(env: Env, *extra: str) -> list[str]:
    return ["train", "--data-root", str(env.data_root), "--out", str(env.tmp / "train_out"), "--no-progress", *extra]


QUITTING_PLUGIN = (
    "import sys\nfrom gftd_core.plugin import hookimpl\n@hookimpl\ndef register_guidance(register):\n    sys.exit(0)\n"
)


MISBEHAVING_TERMS = """
import sys
import time

from gftd_core.plugin import Term, TermParams, hookimpl


class Quits(Term):
    def raw_loss(self, ctx):
        sys.exit(0)


class Divides(Term):
    def raw_loss(self, ctx):
        return 1 / 0


class Hangs(Term):
    def raw_loss(self, ctx):
        time.sleep(600)


@hookimpl
def register_guidance(register):
    register("quits", Quits, TermParams)
    register("divides", Divides, TermParams)
    register("hangs", Hangs, TermParams)
"""

HANGING_IMPORT = "import time\ntime.sleep(600)\n"
QUITTING_IMPORT = "import sys\nsys.exit(3)\n"


def _with_env(name: str, value: str, call: Callable[[], Any]) -> Any:
    """``call()`` with the environment variable ``name`` set to ``value``, restored afterwards."""
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        return call()
    finally:
        if before is None:
            del os.environ[name]
        else:
            os.environ[name] = before


def _train_into(env: Env, out: Path) -> list[str]:
    return ["train", "--data-root", str(env.data_root), "--out", str(out), "--no-progress", "--set", "epochs=1"]


_BAD_NDJSON = '{"track": {"f": 0, "p": 1, "x": 0, "y": 0}}\n{"track"\n'


def _walker_text(step: int, unit: float = 1.0) -> str:
    """Social-GAN text of one walker at 1.3 m/s, ``step`` frame ids (25 a second) apart, ``unit`` per metre."""
    return "".join(f"{k * step} 1 {1.3 * k * step / 25 * unit:.3f} 0.0\n" for k in range(30))


def _eval(env: Env, *extra: str) -> list[str]:
    return ["eval", "--data-root", str(env.data_root), "--samples", "2", *extra]


def _sampler(env: Env, guidance: Any = None, **kw: Any) -> Sampler:
    return Sampler(env.checkpoint, guidance if guidance is not None else Reconstruction(), **kw)


RUN_SETTINGS = ("--set", f"epochs={TINY_EPOCHS}", "--set", "lr=0.01")
"""What the tiny checkpoint's run was trained with beyond TINY_CONFIG (tests/conftest.py)."""


def _resume(env: Env, *extra: str, out: Path | None = None) -> list[str]:
    """``gftd train --resume`` on a copy of the tiny run with its own configuration, then ``extra``."""
    config = env.config("run.toml", TINY_CONFIG)
    run = out or env.run_folder()
    return [*_train_into(env, run)[:-2], "--resume", "--config", str(config), *RUN_SETTINGS, *extra]


def _edit_train_json(env: Env, change: Callable[[dict], Any]) -> Path:
    """A copy of the tiny run whose ``last/train.json`` is edited by ``change``."""
    run = env.run_folder()
    path = run / "last" / "train.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    return run


def _int32(state: dict[str, torch.Tensor], prefix: str = "") -> dict[str, torch.Tensor]:
    return {k: v.to(torch.int32) if k.startswith(prefix) and v.is_floating_point() else v for k, v in state.items()}


def _retyped(folder: Path, weights: str, meta: str, prefix: str = "") -> None:
    """``folder/weights`` with its float tensors (those under ``prefix``) made int32, the hash in ``meta`` updated."""
    save_file(_int32(load_file(str(folder / weights)), prefix), str(folder / weights))
    doc = json.loads((folder / meta).read_text())
    doc["files_sha256"][weights] = sha256_file(folder / weights)
    (folder / meta).write_text(json.dumps(doc))


def _int32_run(env: Env) -> Path:
    run = env.run_folder()
    _retyped(run / "last", "train.safetensors", "train.json", "model.")
    return run


def _loop(path: Path) -> None:
    """``path`` replaced by a symbolic link to itself."""
    path.unlink() if path.is_file() else shutil.rmtree(path)
    path.symlink_to(path.name)


def _folder_in_place(path: Path) -> None:
    path.unlink()
    path.mkdir()


# -- the table ---------------------------------------------------------------------------------------

CASES = [
    # Social-GAN text scenes
    Case(
        "sgan-empty-file",
        "cli",
        "an empty scene file",
        lambda e: e.sample(scene=e.file("empty.txt", "")),
        r"empty\.txt: empty file",
    ),
    Case(
        "sgan-blank-lines-only",
        "cli",
        "a scene file of blank lines",
        lambda e: e.sample(scene=e.file("blank.txt", "\n  \n\n")),
        r"blank\.txt: empty file",
    ),
    Case(
        "sgan-wrong-columns",
        "cli",
        "a line with 3 columns",
        lambda e: e.sample(scene=e.file("cols.txt", "0 1 0 0\n10 1 0.4\n")),
        r"cols\.txt:2: expected 4 columns 'frame ped x y', found 3",
    ),
    Case(
        "sgan-non-numeric",
        "cli",
        "a non-numeric x field",
        lambda e: e.sample(scene=e.file("word.txt", "0 1 0 0\n10 1 abc 0\n")),
        r"word\.txt:2: x field 'abc' is not a number",
    ),
    Case(
        "sgan-nan-coordinate",
        "cli",
        "a NaN coordinate",
        lambda e: e.sample(scene=e.file("nan.txt", "0 1 0 0\n10 1 0.4 nan\n")),
        r"nan\.txt:2: y is nan, not finite",
    ),
    Case(
        "sgan-inf-coordinate",
        "cli",
        "an infinite coordinate",
        lambda e: e.sample(scene=e.file("inf.txt", "0 1 0 0\n10 1 inf 0\n")),
        r"inf\.txt:2: x is inf, not finite",
    ),
    Case(
        "sgan-fractional-id",
        "cli",
        "a fractional pedestrian id",
        lambda e: e.sample(scene=e.file("frac.txt", "0 1.5 0 0\n")),
        r"frac\.txt:1: ped id 1\.5 is not integer-valued",
    ),
    Case(
        "sgan-duplicate-row",
        "cli",
        "two rows for one (frame, ped)",
        lambda e: e.sample(scene=e.file("dup.txt", _rows_text(GOOD_ROWS[:4]) + "0 1 9 9\n")),
        r"dup\.txt:5: duplicate row for frame 0, ped 1 \(first at line 1\)",
    ),
    Case(
        "sgan-uneven-frame-steps",
        "cli",
        "a frame off the 10-frame grid inside the window",
        lambda e: e.sample(scene=e.file("uneven.txt", _rows_text(GOOD_ROWS) + "175 1 7 1\n")),
        r"uneven\.txt: frame 175 \(ped 1\) is off the 10-frame grid of the window ending at frame 190",
    ),
    Case(
        "sgan-one-frame",
        "cli",
        "a file with a single frame",
        lambda e: e.sample(scene=e.file("single.txt", "0 1 0 0\n0 2 1 1\n")),
        r"single\.txt: needs at least two distinct frames",
    ),
    Case(
        "sgan-frame-not-in-file",
        "cli",
        "--frame that the file does not hold",
        lambda e: [*e.sample(scene=e.file("walk.txt", _rows_text(GOOD_ROWS))), "--frame", "15"],
        r"walk\.txt: frame 15 does not occur in the file",
    ),
    Case(
        "sgan-one-observation",
        "cli",
        "every agent at the current frame was seen only there",
        lambda e: e.sample(scene=e.file("enter.txt", "0 1 0 0\n10 1 0.4 0\n20 2 5 5\n20 3 6 6\n")),
        r"enter\.txt: no agent at frame 20 has another observation among the 8 frames",
    ),
    Case(
        "sgan-huge-coordinate",
        "cli",
        "a coordinate beyond ±1e6 m",
        lambda e: e.sample(scene=e.file("far.txt", _rows_text(GOOD_ROWS).replace("190 1 7.6", "190 1 7e9"))),
        r"far\.txt: agent 1 history\[7\] .* holds coordinates beyond ±1e\+06 m",
    ),
    Case(
        "sgan-not-utf8",
        "cli",
        "a binary file as a scene",
        lambda e: e.sample(scene=e.file("bin.txt", b"\xff\xfe\x00\x01")),
        r"bin\.txt: not a UTF-8 text file",
    ),
    Case(
        "scene-missing-file",
        "cli",
        "a scene path that does not exist",
        lambda e: e.sample(scene=e.tmp / "nowhere.txt"),
        r"nowhere\.txt: no such file",
    ),
    Case(
        "scene-is-a-folder",
        "cli",
        "a folder as the scene",
        lambda e: e.sample(scene=e.tmp),
        r"is a folder, expected a 'frame ped x y' text file",
    ),
    # JSON scenes
    Case(
        "json-malformed",
        "cli",
        "invalid JSON",
        lambda e: e.sample(scene=e.scene("broken.json", "{not json")),
        r"broken\.json: not a readable JSON scene",
    ),
    Case(
        "json-empty-file",
        "cli",
        "an empty JSON file",
        lambda e: e.sample(scene=e.scene("empty.json", "")),
        r"empty\.json: not a readable JSON scene",
    ),
    Case(
        "json-top-level-list",
        "cli",
        "a list instead of an object",
        lambda e: e.sample(scene=e.scene("list.json", [])),
        r"list\.json: expected an object with an 'agents' list",
    ),
    Case(
        "json-zero-agents",
        "cli",
        "an empty agents list",
        lambda e: e.sample(scene=e.scene("zero.json", {"agents": []})),
        r"zero\.json: no agent is present at the current frame",
    ),
    Case(
        "json-agent-not-object",
        "cli",
        "an agent that is a number",
        lambda e: e.sample(scene=e.scene("num.json", {"agents": [3]})),
        r"agents\[0\]: needs an integer 'id', got null",
    ),
    Case(
        "json-string-id",
        "cli",
        "a string id",
        lambda e: e.sample(scene=e.scene("sid.json", {"agents": [{**GOOD_AGENTS[0], "id": "1"}]})),
        r"sid\.json: agents\[0\]: needs an integer 'id', got \"1\"",
    ),
    Case(
        "json-boolean-id",
        "cli",
        "true as an id",
        lambda e: e.sample(scene=e.scene("bid.json", {"agents": [{**GOOD_AGENTS[0], "id": True}, GOOD_AGENTS[1]]})),
        r"bid\.json: agents\[0\]: needs an integer 'id', got true",
    ),
    Case(
        "json-float-id",
        "cli",
        "1.0 as an id",
        lambda e: e.sample(scene=e.scene("fid.json", {"agents": [{**GOOD_AGENTS[0], "id": 1.0}]})),
        r"fid\.json: agents\[0\]: needs an integer 'id', got 1\.0",
    ),
    Case(
        "json-boolean-coordinate",
        "cli",
        "[true, false] as a position",
        lambda e: e.sample(
            scene=e.scene("bxy.json", {"agents": [{"id": 1, "history": [[True, False]] + _walk((0, 0), (1, 0))[1:]}]})
        ),
        r"bxy\.json: agents\[0\]\.history\[0\]: expected \[x, y\] numbers or null",
    ),
    Case(
        "json-string-coordinate",
        "cli",
        "a string coordinate",
        lambda e: e.sample(
            scene=e.scene("sxy.json", {"agents": [{"id": 1, "history": [["0", 0]] + _walk((0, 0), (1, 0))[1:]}]})
        ),
        r"agents\[0\]\.history\[0\]: expected \[x, y\] numbers or null, got \[\"0\", 0\]",
    ),
    Case(
        "json-three-coordinates",
        "cli",
        "a position with 3 numbers",
        lambda e: e.sample(
            scene=e.scene("xyz.json", {"agents": [{"id": 1, "history": [[0, 0, 0]] + _walk((0, 0), (1, 0))[1:]}]})
        ),
        r"agents\[0\]\.history\[0\]: expected \[x, y\] numbers or null",
    ),
    Case(
        "json-short-history",
        "cli",
        "7 history entries",
        lambda e: e.sample(scene=e.scene("short.json", {"agents": [{"id": 1, "history": _walk((0, 0), (1, 0))[:7]}]})),
        r"agents\[0\]\.history: expected 8 entries",
    ),
    Case(
        "json-history-not-a-list",
        "cli",
        "a string history",
        lambda e: e.sample(scene=e.scene("hs.json", {"agents": [{"id": 1, "history": "abc"}]})),
        r"agents\[0\]\.history: expected 8 entries",
    ),
    Case(
        "json-nan-coordinate",
        "cli",
        "NaN in a history",
        lambda e: e.sample(scene=e.scene("jnan.json", json.dumps({"agents": GOOD_AGENTS}).replace("0.4", "NaN", 1))),
        r"jnan\.json: agents\[0\]\.history\[1\]: NaN or infinite coordinate",
    ),
    Case(
        "json-infinite-coordinate",
        "cli",
        "Infinity in a history",
        lambda e: e.sample(
            scene=e.scene("jinf.json", json.dumps({"agents": GOOD_AGENTS}).replace("0.4", "-Infinity", 1))
        ),
        r"jinf\.json: agents\[0\]\.history\[1\]: NaN or infinite coordinate",
    ),
    Case(
        "json-no-current-frame",
        "cli",
        "null at the current frame",
        lambda e: e.sample(
            scene=e.scene("nocur.json", {"agents": [{"id": 4, "history": _walk((0, 0), (1, 0))[:7] + [None]}]})
        ),
        r"nocur\.json: agent 4 has no position at the current frame",
    ),
    Case(
        "json-one-observed-frame",
        "cli",
        "an agent observed only at the current frame",
        lambda e: e.sample(scene=e.scene("once.json", {"agents": [{"id": 4, "history": [None] * 7 + [[0, 0]]}]})),
        r"once\.json: agent 4 has one observed frame; at least 2 are needed",
    ),
    Case(
        "json-duplicate-ids",
        "cli",
        "two agents with id 1",
        lambda e: e.sample(scene=e.scene("dupid.json", {"agents": [GOOD_AGENTS[0], GOOD_AGENTS[0]]})),
        r"dupid\.json: duplicate agent ids",
    ),
    Case(
        "json-goal-wrong-shape",
        "cli",
        "a goal with one number",
        lambda e: e.sample(scene=e.scene("g1.json", {"agents": [{**GOOD_AGENTS[0], "goal": [1]}]})),
        r"g1\.json: agents\[0\]\.goal: expected \[x, y\] numbers or null",
    ),
    Case(
        "json-goal-nan",
        "cli",
        "a NaN goal",
        lambda e: e.sample(
            scene=e.scene(
                "gnan.json",
                '{"agents": [{"id": 1, "goal": [NaN, 0], "history": ' + json.dumps(GOOD_AGENTS[0]["history"]) + "}]}",
            )
        ),
        r"gnan\.json: agents\[0\]\.goal: NaN or infinite coordinate",
    ),
    Case(
        "json-goal-beyond-reach",
        "cli",
        "a goal 100 m away (more than 5 m/s x 4.8 s)",
        lambda e: e.sample(
            "--guidance", "rec,goal", scene=e.scene("gfar.json", {"agents": [{**GOOD_AGENTS[0], "goal": [102.8, 0]}]})
        ),
        r"gfar\.json: goal \(102\.8, 0\) for agent 1 is 100\.0 m from its current position, beyond reach in 4\.8 s",
    ),
    # --goal
    Case(
        "goal-syntax",
        "cli",
        "--goal 1:3",
        lambda e: e.sample("--goal", "1:3"),
        r"--goal '1:3' must look like AGENT:X,Y",
    ),
    Case(
        "goal-agent-not-integer",
        "cli",
        "--goal a:1,2",
        lambda e: e.sample("--goal", "a:1,2"),
        r"--goal 'a:1,2' must look like AGENT:X,Y",
    ),
    Case(
        "goal-nan",
        "cli",
        "--goal 1:nan,0",
        lambda e: e.sample("--goal", "1:nan,0"),
        r"--goal '1:nan,0': X and Y must be finite numbers",
    ),
    Case(
        "goal-unknown-agent",
        "cli",
        "--goal for an agent not in the scene",
        lambda e: e.sample("--goal", "9:1,1", "--guidance", "rec,goal"),
        r"good\.json: goal for agent 9, which is not in the scene \(agents: 1, 2\)",
    ),
    Case(
        "goal-beyond-reach",
        "cli",
        "--goal 40 m away",
        lambda e: e.sample("--goal", "2:0,-40", "--guidance", "rec,goal"),
        r"goal \(0, -40\) for agent 2 is 40\.\d m from its current position, beyond reach .*at most 24 m at 5 m/s",
    ),
    Case(
        "goal-term-without-goals",
        "cli",
        "--guidance rec,goal with no goal anywhere",
        lambda e: e.sample("--guidance", "rec,goal"),
        r"goal guidance needs goals: give --goal AGENT:X,Y",
    ),
    # --guidance and related options
    Case(
        "guidance-unknown-name",
        "cli",
        "an unknown term",
        lambda e: e.sample("--guidance", "rec,bogus"),
        r"unknown guidance 'bogus'; available: .*rec",
    ),
    Case(
        "agent-frame-unknown",
        "cli",
        "an unknown --agent-frame",
        lambda e: e.sample("--agent-frame", "smooth"),
        r"agent frame 'smooth': expected one of auto, observed, fitted, curve",
    ),
    Case(
        "guidance-unknown-parameter",
        "cli",
        "a misspelt parameter",
        lambda e: e.sample("--guidance", "rep:radious=0.4"),
        r"guidance 'rep': radious: Extra inputs are not permitted",
    ),
    Case(
        "guidance-negative-weight",
        "cli",
        "rec:weight=-1",
        lambda e: e.sample("--guidance", "rec:weight=-1"),
        r"guidance 'rec': weight: Input should be greater than or equal to 0",
    ),
    Case(
        "guidance-nan-weight",
        "cli",
        "rec:weight=.nan",
        lambda e: e.sample("--guidance", "rec:weight=.nan"),
        r"guidance 'rec': weight: Input should be a finite number",
    ),
    Case(
        "guidance-inf-weight",
        "cli",
        "rep:weight=.inf",
        lambda e: e.sample("--guidance", "rep:weight=.inf"),
        r"guidance 'rep': weight: Input should be a finite number",
    ),
    Case(
        "guidance-non-numeric-parameter",
        "cli",
        "rep:radius=far",
        lambda e: e.sample("--guidance", "rep:radius=far"),
        r"guidance 'rep': radius: Input should be a valid number",
    ),
    Case(
        "guidance-empty-entry",
        "cli",
        "rec,,rep",
        lambda e: e.sample("--guidance", "rec,,rep"),
        r"--guidance 'rec,,rep': empty entry",
    ),
    Case(
        "guidance-bad-pair",
        "cli",
        "rep:radius without =",
        lambda e: e.sample("--guidance", "rep:radius"),
        r"--guidance entry 'rep:radius': 'radius' must look like param=value",
    ),
    Case(
        "noise-std-negative",
        "cli",
        "--noise-std -1",
        lambda e: e.sample("--noise-std", "-1"),
        r"guidance 'gauss': noise_std: Input should be greater than 0",
    ),
    Case(
        "on-nonfinite-unknown",
        "cli",
        "--on-nonfinite ignore",
        lambda e: e.sample("--on-nonfinite", "ignore"),
        r"--on-nonfinite 'ignore': expected raise or skip",
    ),
    Case(
        "clip-negative",
        "cli",
        "--clip -1",
        lambda e: e.sample("--clip", "-1"),
        r"--clip -1\.0: expected a positive number",
    ),
    Case(
        "temperature-zero",
        "cli",
        "--temperature 0",
        lambda e: e.sample("--temperature", "0"),
        r"--temperature 0\.0: expected a positive number",
    ),
    Case(
        "jacobian-snr-zero",
        "cli",
        "--jacobian-snr 0",
        lambda e: e.sample("--jacobian-snr", "0"),
        r"--jacobian-snr 0\.0: expected a positive number or inf",
    ),
    Case(
        "max-memory-zero",
        "cli",
        "--max-memory-gib 0",
        lambda e: e.sample("--max-memory-gib", "0"),
        r"max_memory_gib must be a positive number or None, got 0\.0",
    ),
    # usage errors (typer), one line too
    Case(
        "samples-zero",
        "cli",
        "--samples 0",
        lambda e: [*e.sample(), "--samples", "0"],
        r"gftd sample: Invalid value for '--samples': .*greater than or equal to 1 \(see 'gftd sample --help'\)",
    ),
    Case(
        "samples-not-a-number",
        "cli",
        "--samples abc",
        lambda e: [*e.sample(), "--samples", "abc"],
        r"gftd sample: Invalid value for '--samples'",
    ),
    Case(
        "steps-zero",
        "cli",
        "--steps 0",
        lambda e: e.sample("--steps", "0"),
        r"gftd sample: Invalid value for '--steps'",
    ),
    Case("unknown-option", "cli", "--bogus", lambda e: e.sample("--bogus"), r"gftd sample: No such option: --bogus"),
    Case("unknown-command", "cli", "gftd frobnicate", lambda e: ["frobnicate"], r"gftd: No such command 'frobnicate'"),
    Case(
        "missing-required-option",
        "cli",
        "gftd data fetch without --sha256",
        lambda e: ["data", "fetch"],
        r"gftd data fetch: Missing option '--sha256'",
    ),
    # checkpoints
    Case(
        "checkpoint-unknown-name",
        "cli",
        "--checkpoint nowhere",
        lambda e: e.sample("--checkpoint", "nowhere"),
        r"checkpoint 'nowhere' is neither a folder nor a bundled model",
    ),
    Case(
        "checkpoint-empty-folder",
        "cli",
        "an empty folder",
        lambda e: e.sample("--checkpoint", str(e.file("emptyck/README", "x").parent)),
        r"emptyck/model\.json is missing",
    ),
    Case(
        "checkpoint-model-json-not-json",
        "cli",
        "model.json that is not JSON",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: _truncate(d / "model.json", 30)))),
        r"ckpt/model\.json is not valid JSON",
    ),
    Case(
        "checkpoint-model-json-a-list",
        "cli",
        "model.json holding a list",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: (d / "model.json").write_text("[]")))),
        r"ckpt/model\.json: expected a JSON object",
    ),
    Case(
        "checkpoint-foreign-format",
        "cli",
        "another tool's model.json",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m.update(format="other")))),
        r"ckpt/model\.json is not a gftd checkpoint \(format='other'\)",
    ),
    Case(
        "checkpoint-future-version",
        "cli",
        "format_version 99",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m.update(format_version=99)))),
        r"ckpt: unsupported checkpoint format_version 99",
    ),
    Case(
        "checkpoint-truncated-weights",
        "cli",
        "model.safetensors cut short",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: _truncate(d / "model.safetensors")))),
        r"ckpt/model\.safetensors does not match the sha256 recorded in its JSON \(corrupt or truncated\)",
    ),
    Case(
        "checkpoint-corrupt-weights-no-hash",
        "cli",
        "truncated weights and no recorded hash",
        lambda e: e.sample(
            "--checkpoint", str(e.checkpoint_copy(meta=_drop_sha, files=lambda d: _truncate(d / "model.safetensors")))
        ),
        r"ckpt/model\.safetensors is not a readable safetensors file",
    ),
    Case(
        "checkpoint-missing-weights",
        "cli",
        "no model.safetensors",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: (d / "model.safetensors").unlink()))),
        r"ckpt/model\.safetensors is missing",
    ),
    Case(
        "checkpoint-pca-size-mismatch",
        "cli",
        "a PCA of 3 components for a 4-dimensional denoiser",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=_fewer_components))),
        r"ckpt: the PCA has k=3 components but the denoiser expects latent_dim=4",
    ),
    Case(
        "checkpoint-pca-malformed",
        "cli",
        "PCA arrays that do not fit together",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m["pca"].update(mean=[0.0] * 7)))),
        r"ckpt/model\.json: malformed \(DataError: PCA: mean \(D,\), components \(k, D\) and std \(k,\) do not fit",
    ),
    Case(
        "checkpoint-pca-nan",
        "cli",
        "NaN in the PCA mean",
        lambda e: e.sample(
            "--checkpoint", str(e.checkpoint_copy(meta=lambda m: m["pca"].update(mean=[math.nan] * 40)))
        ),
        r"ckpt/model\.json: malformed \(PCA mean hold NaN or inf\)",
    ),
    Case(
        "checkpoint-denoiser-spec-malformed",
        "cli",
        "denoiser given as a string",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m.update(denoiser="gat")))),
        r"ckpt/model\.json: malformed \(TypeError",
    ),
    Case(
        "checkpoint-unknown-denoiser",
        "cli",
        "a denoiser no plugin provides",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m["denoiser"].update(name="unet")))),
        r"ckpt/model\.json: unknown denoiser 'unet'; available: gat",
    ),
    Case(
        "checkpoint-weights-wrong-shape",
        "cli",
        "weights of another hidden size",
        lambda e: e.sample(
            "--checkpoint", str(e.checkpoint_copy(meta=lambda m: m["denoiser"]["params"].update(hidden=32)))
        ),
        r"ckpt/model\.safetensors does not fit the denoiser \(size mismatch for ",
    ),
    Case(
        "checkpoint-nan-weights",
        "cli",
        "NaN weights (with a matching hash)",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=_nan_weights))),
        r"ckpt/model\.safetensors: weights .* hold NaN or inf",
    ),
    Case(
        "checkpoint-bad-schedule",
        "cli",
        "schedule steps -5",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(meta=lambda m: m["schedule"].update(steps=-5)))),
        r"ckpt/model\.json: malformed \(ValueError: schedule steps must be >= 2, got -5\)",
    ),
    Case(
        "checkpoint-pickle-file",
        "cli",
        "a torch.save file as --checkpoint",
        lambda e: (
            torch.save({"w": torch.zeros(2)}, e.tmp / "model.pt"),
            e.sample("--checkpoint", str(e.tmp / "model.pt")),
        )[1],
        r"model\.pt looks like a pickle/torch\.save file; gftd never unpickles files",
    ),
    Case(
        "checkpoint-pickled-weights",
        "cli",
        "model.safetensors that is a pickle",
        lambda e: e.sample(
            "--checkpoint",
            str(e.checkpoint_copy(files=lambda d: torch.save({"w": torch.zeros(2)}, d / "model.safetensors"))),
        ),
        r"ckpt/model\.safetensors looks like a pickle/torch\.save file",
    ),
    # plugins
    Case(
        "plugins-dir-missing",
        "cli",
        "--plugins-dir that does not exist",
        lambda e: ["--plugins-dir", str(e.tmp / "noplugins"), "plugins"],
        r"plugins folder .*noplugins does not exist",
    ),
    Case(
        "plugin-file-fails-to-import",
        "cli",
        "a local plugin file that raises ImportError",
        lambda e: ["--plugins-dir", str(e.plugin_dir("import not_a_module_anywhere\n", "broken")), "plugins"],
        r"plugin file .*broken\.py failed to import \(ModuleNotFoundError: No module named 'not_a_module_anywhere'\)",
    ),
    Case(
        "plugin-hook-raises",
        "cli",
        "a local plugin whose hook raises",
        lambda e: [
            "--plugins-dir",
            str(
                e.plugin_dir(
                    "from gftd_core.plugin import hookimpl\n@hookimpl\n"
                    "def register_guidance(register):\n    raise KeyError('x')\n",
                    "raiser",
                )
            ),
            "plugins",
        ],
        r"plugin 'raiser' raised in register_guidance \(KeyError: 'x'\); set GFTD_BLOCK_PLUGINS=raiser",
    ),
    Case(
        "plugin-misspelt-hook",
        "cli",
        "a hook named register_guidence",
        lambda e: [
            "--plugins-dir",
            str(
                e.plugin_dir(
                    "from gftd_core.plugin import hookimpl\n@hookimpl\ndef register_guidence(register):\n    pass\n",
                    "typo",
                )
            ),
            "plugins",
        ],
        r"register_guidence",
    ),
    Case(
        "plugin-installed-fails-to-import",
        "cli",
        "an installed plugin (entry point) that fails to import",
        lambda e: (e.install("broken", "broken_mod", "import not_a_module_anywhere\n"), ["plugins"])[1],
        r"plugin 'broken' from fake-plugin 0\.3 failed to import .*GFTD_BLOCK_PLUGINS=broken",
    ),
    Case(
        "plugin-duplicate-name",
        "cli",
        "a local plugin registering 'rec' again",
        lambda e: [
            "--plugins-dir",
            str(e.plugin_dir(NAN_TERM.replace('register("nanterm"', 'register("rec"'), "clash")),
            "plugins",
        ],
        r"guidance 'rec' is registered twice: by (?=.*plugin 'clash').* and by .*GFTD_BLOCK_PLUGINS",
    ),
    Case(
        "plugin-term-gives-nan",
        "cli",
        "a local guidance term whose loss is NaN",
        lambda e: ["--plugins-dir", str(e.plugin_dir(NAN_TERM, "nanplugin")), *e.sample("--guidance", "rec,nanterm")],
        r"guidance 'nanterm' gave a non-finite gradient at step t=\d+ in 2 rows",
        SamplingError,
    ),
    # large scenes
    Case(
        "memory-300-agents-100-samples",
        "cli",
        "300 agents x 100 samples on the tiny model (6.7 GiB estimated)",
        lambda e: [*e.sample(scene=e.scene("crowd.json", _crowd(300))), "--samples", "100"],
        r"crowd\.json: 300 agents x 100 samples need an estimated 6\.7 GiB per guided step, above the 4 GiB bound; "
        r"lower --samples to 59 or less",
        ResourceError,
    ),
    # train
    Case(
        "train-missing-data-root",
        "cli",
        "gftd train --data-root that does not exist",
        lambda e: ["train", "--data-root", str(e.tmp / "nodata"), "--out", str(e.tmp / "o"), "--no-progress"],
        r"ETH/UCY data root .*nodata \(from --data-root\) does not exist; pass --data-root DIR or set GFTD_DATA_ROOT",
    ),
    Case(
        "train-data-root-is-a-file",
        "cli",
        "gftd train --data-root naming a file",
        lambda e: ["train", "--data-root", str(e.file("afile.txt", "x")), "--out", str(e.tmp / "o"), "--no-progress"],
        r"ETH/UCY data root .*afile\.txt \(from --data-root\) is not a folder",
    ),
    Case(
        "train-set-data-root-missing",
        "cli",
        "gftd train --set data_root=DIR that does not exist",
        lambda e: ["train", "--set", f"data_root={e.tmp / 'nodata'}", "--out", str(e.tmp / "o"), "--no-progress"],
        r"ETH/UCY data root .*nodata \(from data_root in the configuration \(--config or --set\)\) does not exist",
    ),
    Case(
        "train-config-missing",
        "cli",
        "--config that does not exist",
        lambda e: _train(e, "--config", str(e.tmp / "none.toml")),
        r"config .*none\.toml: cannot read",
    ),
    Case(
        "train-config-bad-toml",
        "cli",
        "invalid TOML",
        lambda e: _train(e, "--config", str(e.config("bad.toml", "epochs = = 3"))),
        r"config .*bad\.toml: not valid toml \(Invalid value \(at line 1, column 10\)\)",
    ),
    Case(
        "train-config-bad-yaml",
        "cli",
        "invalid YAML",
        lambda e: _train(e, "--config", str(e.config("bad.yaml", "epochs: [1, 2\n"))),
        r"config .*bad\.yaml: not valid yaml",
    ),
    Case(
        "train-config-top-level-list",
        "cli",
        "a YAML list",
        lambda e: _train(e, "--config", str(e.config("list.yaml", "- 1\n- 2\n"))),
        r"config .*list\.yaml: the top level must be a table of settings",
    ),
    Case(
        "train-config-unknown-key",
        "cli",
        "a misspelt setting",
        lambda e: _train(e, "--config", str(e.config("key.toml", "epochz = 3\n" + TINY_CONFIG))),
        r"config .*key\.toml: epochz: Extra inputs are not permitted",
    ),
    Case(
        "train-config-wrong-type",
        "cli",
        "epochs = 'many'",
        lambda e: _train(
            e, "--config", str(e.config("type.toml", TINY_CONFIG.replace("epochs = 2", "epochs = 'many'")))
        ),
        r"config .*type\.toml: epochs: Input should be a valid integer",
    ),
    Case(
        "train-config-out-of-range",
        "cli",
        "pca_k = 0",
        lambda e: _train(e, "--config", str(e.config("range.toml", TINY_CONFIG.replace("pca_k = 4", "pca_k = 0")))),
        r"config .*range\.toml: pca_k: Input should be greater than or equal to 1",
    ),
    Case(
        "train-config-binary",
        "cli",
        "a binary file as --config",
        lambda e: _train(e, "--config", str(e.file("weights.yaml", b"\xc8\x00\x01"))),
        r"config .*weights\.yaml: not a UTF-8 text file \(byte 0\)",
    ),
    Case(
        "train-config-bad-denoiser-params",
        "cli",
        "hidden not a multiple of heads",
        lambda e: _train(
            e, "--config", str(e.config("den.toml", TINY_CONFIG.replace("hidden = 16", "hidden = 15, heads = 2")))
        ),
        r"denoiser 'gat': value: Value error, hidden \(15\) must be a multiple of heads \(2\)",
    ),
    Case(
        "train-set-syntax",
        "cli",
        "--set lr",
        lambda e: _train(e, "--set", "lr"),
        r"override 'lr' must look like key=value",
    ),
    Case(
        "train-unknown-split",
        "cli",
        "--split mars",
        lambda e: _train(e, "--split", "mars"),
        r"config: split: Input should be 'eth', 'hotel', 'univ', 'zara1', 'zara2' or 'all'",
    ),
    Case(
        "train-resume-other-config",
        "cli",
        "--resume from a run of another model size",
        lambda e: [
            *_resume(e),
            "--config",
            str(e.config("big.toml", TINY_CONFIG.replace("hidden = 16", "hidden = 32"))),
        ],
        r"run/last: --resume asks for another configuration than the run's \(denoiser \{.*\"hidden\": 16.* in the run, "
        r"\{.*\"hidden\": 32.* asked\); resume with the run's --config and options .*or start anew with --overwrite",
    ),
    Case(
        "train-resume-corrupt",
        "cli",
        "--resume from a truncated train.safetensors",
        lambda e: (
            _truncate(e.run_folder() / "last" / "train.safetensors"),
            _resume(e, out=e.tmp / "run"),
        )[1],
        r"run/last/train\.safetensors does not match the sha256 recorded in its JSON",
    ),
    # eval and data
    Case(
        "eval-missing-data-root",
        "cli",
        "gftd eval --data-root that does not exist",
        lambda e: ["eval", "--data-root", str(e.tmp / "nodata")],
        r"ETH/UCY data root .*nodata \(from --data-root\)",
    ),
    Case(
        "eval-unknown-split",
        "cli",
        "--split mars",
        lambda e: _eval(e, "--split", "mars"),
        r"--split 'mars': expected one of eth, hotel, univ, zara1, zara2",
    ),
    Case(
        "eval-unknown-method",
        "cli",
        "--method lstm",
        lambda e: _eval(e, "--method", "lstm"),
        r"unknown method 'lstm'; available: gftd, cv",
    ),
    Case(
        "eval-unknown-part",
        "cli",
        "--part dev",
        lambda e: _eval(e, "--part", "dev"),
        r"unknown part 'dev'; expected one of train, val, test",
    ),
    Case(
        "eval-unknown-corruption",
        "cli",
        "--corrupt blur",
        lambda e: _eval(e, "--corrupt", "blur"),
        r"unknown corruption 'blur'; available: missing, noise",
    ),
    Case(
        "eval-bad-corruption-parameter",
        "cli",
        "--corrupt noise:sigma=-1",
        lambda e: _eval(e, "--corrupt", "noise:sigma=-1"),
        r"corruption 'noise': sigma: Input should be greater",
    ),
    Case(
        "eval-unknown-checkpoint",
        "cli",
        "--method gftd --checkpoint nowhere",
        lambda e: _eval(e, "--method", "gftd", "--checkpoint", "nowhere"),
        r"checkpoint 'nowhere' is neither a folder nor a bundled model",
    ),
    Case(
        "data-stats-unknown-split",
        "cli",
        "gftd data stats --split mars",
        lambda e: ["data", "stats", "--split", "mars", "--data-root", str(e.data_root)],
        r"--split 'mars': expected one of eth, hotel, univ, zara1, zara2 or all",
    ),
    Case(
        "data-stats-nothing",
        "cli",
        "gftd data stats without a folder or --split",
        lambda e: ["data", "stats"],
        r"gftd data stats: give a folder \(gftd data stats DIR\) or --split NAME",
    ),
    Case(
        "data-folder-empty",
        "cli",
        "gftd eval --data on an empty folder",
        lambda e: ["eval", "--data", str(e.file("mine/README.md", "notes").parent)],
        r"mine: no track files; expected \.txt \(Social-GAN text\) or \.ndjson",
    ),
    Case(
        "data-folder-unknown-extension",
        "cli",
        "gftd eval --data with a .csv file",
        lambda e: ["eval", "--data", str(e.file("mine/tracks.csv", "0,1,2,3\n").parent)],
        r"mine/tracks\.csv: unknown extension '\.csv'; expected \.txt",
    ),
    Case(
        "data-ndjson-bad-line",
        "cli",
        "gftd eval --data with a broken .ndjson line",
        lambda e: ["eval", "--data", str(e.file("mine/a.ndjson", _BAD_NDJSON))],
        r"a\.ndjson:2: not valid JSON",
    ),
    Case(
        "data-pixels",
        "cli",
        "gftd eval --data on pixel coordinates",
        lambda e: ["eval", "--data", str(e.file("mine/px.txt", _walker_text(step=10, unit=40.0)))],
        r"px\.txt: coordinates look like pixels, not metres: .*; pass --scale METRES_PER_UNIT",
    ),
    Case(
        "data-too-coarse",
        "cli",
        "gftd data stats on a 1 fps file",
        lambda e: ["data", "stats", str(e.file("mine/slow.txt", _walker_text(step=25)))],
        r"slow\.txt: frame step 25 .* is 1 fps, too coarse to resample to 2\.5 fps .*pass --fps RATE",
    ),
    Case(
        "data-verify-no-sums",
        "cli",
        "gftd data verify on a root without SHA256SUMS",
        lambda e: ["data", "verify", "--data-root", str(e.data_root)],
        r"/SHA256SUMS: checksum file not found",
    ),
    # the Python API
    Case(
        "api-samples-zero",
        "api",
        "Sampler.sample(samples=0)",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=0),
        r"samples must be an integer >= 1, got 0",
        ParameterError,
    ),
    Case(
        "api-samples-float",
        "api",
        "Sampler.sample(samples=2.5)",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2.5),
        r"samples must be an integer >= 1, got 2\.5",
        ParameterError,
    ),
    Case(
        "api-seed-not-integer",
        "api",
        "Sampler.sample(seed='0')",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, seed="0"),
        r"seed must be an integer, got '0'",
        ParameterError,
    ),
    Case(
        "api-negative-weight",
        "api",
        "Reconstruction(weight=-1)",
        lambda e: lambda: _sampler(e, Reconstruction(weight=-1)),
        r"guidance 'rec': weight: Input should be greater than or equal to 0",
        ParameterError,
    ),
    Case(
        "api-nan-weight",
        "api",
        "nan * Reconstruction()",
        lambda e: lambda: _sampler(e, math.nan * Reconstruction()),
        r"guidance 'rec': weight nan must be a finite number",
        ParameterError,
    ),
    Case(
        "api-goal-not-a-point",
        "api",
        "goals={1: 'ab'}",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals={1: "ab"}),
        r"good\.json: goal for agent 1: expected \(x, y\), two numbers, got 'ab'",
        DataError,
    ),
    Case(
        "api-goal-three-numbers",
        "api",
        "goals={1: (1, 2, 3)}",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals={1: (1, 2, 3)}),
        r"goal for agent 1: expected \(x, y\), two numbers, got \(1, 2, 3\)",
        DataError,
    ),
    Case(
        "api-goal-nan",
        "api",
        "goals={1: (nan, 0)}",
        lambda e: (
            lambda: _sampler(e, Reconstruction() + Goal()).sample(e.good_scene(), samples=2, goals={1: (math.nan, 0.0)})
        ),
        r"goal for agent 1: coordinates must be finite, got \(nan, 0\.0\)",
        DataError,
    ),
    Case(
        "api-goal-boolean",
        "api",
        "goals={1: (True, 0)}",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals={1: (True, 0)}),
        r"goal for agent 1: expected \(x, y\), two numbers, got \(True, 0\)",
        DataError,
    ),
    Case(
        "api-goal-key-not-an-id",
        "api",
        "goals={'one': (1, 2)}",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals={"one": (1, 2)}),
        r"goals: keys must be agent ids \(integers\), got 'one'",
        ParameterError,
    ),
    Case(
        "api-goal-unknown-agent",
        "api",
        "goals={9: (1, 2)}",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals={9: (1.0, 2.0)}),
        r"goal for agent 9, which is not in the scene",
        DataError,
    ),
    Case(
        "api-term-nan-loss",
        "api",
        "a FunctionTerm whose loss is NaN",
        lambda e: (
            lambda: _sampler(e, FunctionTerm(lambda ctx: ctx.world.sum((1, 2, 3)) * math.nan, name="nan_loss")).sample(
                e.good_scene(), samples=2
            )
        ),
        r"guidance 'nan_loss' gave a non-finite gradient",
        SamplingError,
    ),
    Case(
        "api-term-wrong-shape",
        "api",
        "a FunctionTerm returning one number",
        lambda e: (
            lambda: _sampler(e, FunctionTerm(lambda ctx: ctx.world.sum(), name="scalar")).sample(
                e.good_scene(), samples=2
            )
        ),
        r"guidance 'scalar' returned shape \(\); expected one loss per row \(2,\)",
        SamplingError,
    ),
    Case(
        "api-scene-wrong-shape",
        "api",
        "Scene with a 7-frame history",
        lambda e: lambda: Scene("mine", 0, np.array([1]), np.zeros((1, 7, 2)), np.ones((1, 7), bool)),
        r"mine: history \(1, 7, 2\) and mask \(1, 7\) must be \(1, 8, 2\) and \(1, 8\) for 1 agents",
        DataError,
    ),
    Case(
        "api-scene-nan",
        "api",
        "Scene with a NaN position",
        lambda e: lambda: Scene("mine", 0, np.array([3]), np.full((1, 8, 2), math.nan), np.ones((1, 8), bool)),
        r"mine: agent 3 history\[0\] \[nan, nan\] holds NaN or infinite coordinates",
        DataError,
    ),
    Case(
        "api-scene-missing",
        "api",
        "load_scene of a missing file",
        lambda e: lambda: load_scene(e.tmp / "gone.json"),
        r"gone\.json: not a readable JSON scene",
        DataError,
    ),
    Case(
        "spec-duplicate-parameter",
        "cli",
        "--guidance rec:weight=0.1:weight=5",
        lambda e: e.sample("--guidance", "rec:weight=0.1:weight=5"),
        r"--guidance entry 'rec:weight=0\.1:weight=5': 'weight' given twice",
    ),
    Case(
        "spec-weight-boolean",
        "cli",
        "--guidance rec:weight=true",
        lambda e: e.sample("--guidance", "rec:weight=true"),
        r"weight: .*expected a number, not true/false",
    ),
    Case(
        "spec-weight-hex",
        "cli",
        "--guidance rec:weight=0x10",
        lambda e: e.sample("--guidance", "rec:weight=0x10"),
        r"weight: Input should be a valid number",
    ),
    Case(
        "guidance-empty",
        "cli",
        "--guidance ''",
        lambda e: e.sample("--guidance", ""),
        r"--guidance '': name at least one term",
    ),
    Case(
        "goal-twice",
        "cli",
        "--goal 2:0,0 --goal 2:1,1",
        lambda e: e.sample("--guidance", "rec,goal", "--goal", "2:0,0", "--goal", "2:1,1"),
        r"--goal: agent 2 is given two goals",
    ),
    Case(
        "steps-beyond-model",
        "cli",
        "--steps 200 on a model of fewer steps",
        lambda e: e.sample("--steps", "200"),
        r"steps 200: this model samples 1 to \d+ steps",
    ),
    Case(
        "seed-overflow",
        "cli",
        "--seed 99999999999999999999999",
        lambda e: e.sample("--seed", "99999999999999999999999"),
        r"--seed 99999999999999999999999: expected 0 to 2\^63 - 1",
    ),
    Case(
        "out-is-the-scene",
        "cli",
        "--out the input scene",
        lambda e: [*e.sample(scene=e.good_scene())[:-2], "--out", str(e.tmp / "good.json")],
        r"--out .*good\.json is the input scene",
    ),
    Case(
        "out-is-a-folder",
        "cli",
        "--out an existing folder",
        lambda e: [*e.sample()[:-2], "--out", str(e.tmp)],
        r"--out .* is a folder; give a file name inside it",
    ),
    Case(
        "plot-not-png",
        "cli",
        "--plot p.txt",
        lambda e: e.sample("--plot", str(e.tmp / "p.txt")),
        r"--plot .*p\.txt: the picture is a PNG",
    ),
    Case(
        "plot-equals-out",
        "cli",
        "--plot equal to --out",
        lambda e: [*e.sample()[:-2], "--out", str(e.tmp / "o.png"), "--plot", str(e.tmp / "o.png")],
        r"--plot .*o\.png is the same file as --out",
    ),
    Case(
        "out-under-a-file",
        "cli",
        "--out under a regular file",
        lambda e: [*e.sample()[:-2], "--out", str(e.file("plain.txt", "x") / "out.json")],
        r"cannot write under .*plain\.txt: .*plain\.txt is a file",
    ),
    Case(
        "api-seed-overflow",
        "api",
        "Sampler.sample(seed=2**70)",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, seed=2**70),
        r"seed must be in 0 to 2\^63 - 1",
        ParameterError,
    ),
    Case(
        "api-steps-fractional",
        "api",
        "Sampler(steps=2.5)",
        lambda e: lambda: _sampler(e, steps=2.5),
        r"steps 2\.5: this model samples 1 to \d+ steps",
        ParameterError,
    ),
    Case(
        "train-out-holds-a-run",
        "cli",
        "train --out a folder holding a run, without --resume or --overwrite",
        lambda e: _train_into(e, e.file("run/train.log", "x").parent),
        r"--out .*run holds a run; continue it with --resume or replace it with --overwrite",
    ),
    Case(
        "train-out-is-a-file",
        "cli",
        "train --out a regular file",
        lambda e: _train_into(e, e.file("f.txt", "x")),
        r"--out .*f\.txt is a file; a run folder is needed",
    ),
    Case(
        "train-locked",
        "cli",
        "train --out a folder another live training holds",
        lambda e: _train_into(e, e.file("busy/.lock", str(os.getppid())).parent),
        r"--out .*busy: another training \(process \d+\) writes there",
    ),
    Case(
        "env-block-unknown-plugin",
        "api",
        "GFTD_BLOCK_PLUGINS=nosuch",
        lambda e: lambda: _with_env("GFTD_BLOCK_PLUGINS", "nosuch", load_registries),
        r"GFTD_BLOCK_PLUGINS names no plugin called nosuch; plugins: ",
        PluginError,
    ),
    Case(
        "env-compile-unknown",
        "api",
        "GFTD_COMPILE=banana (checked when gftd starts)",
        lambda e: lambda: _with_env("GFTD_COMPILE", "banana", check_compile_env),
        r"GFTD_COMPILE=banana: expected 0 \(plain torch\) or 1",
        ParameterError,
    ),
    Case(
        "plugin-sys-exit-in-hook",
        "api",
        "a plugin whose hook calls sys.exit(0)",
        lambda e: lambda: load_registries(plugins_dirs=[e.plugin_dir(QUITTING_PLUGIN, "quits")]),
        r"plugin 'quits' raised in register_guidance \(SystemExit: 0\)",
        PluginError,
    ),
    Case(
        "plugin-term-sys-exit",
        "cli",
        "a local guidance term whose loss calls sys.exit(0)",
        lambda e: [
            "--plugins-dir",
            str(e.plugin_dir(MISBEHAVING_TERMS, "bad_terms")),
            *e.sample("--guidance", "quits"),
        ],
        r"guidance 'quits' at step t=\d+ raised SystemExit: 0",
        PluginError,
    ),
    Case(
        "plugin-term-raises",
        "cli",
        "a local guidance term whose loss raises ZeroDivisionError",
        lambda e: [
            "--plugins-dir",
            str(e.plugin_dir(MISBEHAVING_TERMS, "bad_terms")),
            *e.sample("--guidance", "rec,divides"),
        ],
        r"guidance 'divides' at step t=\d+ raised ZeroDivisionError: division by zero",
        PluginError,
    ),
    Case(
        "plugin-term-hangs",
        "api",
        "a guidance term that sleeps 600 s, with GFTD_PLUGIN_TIMEOUT=1",
        lambda e: (
            lambda: _with_env(
                "GFTD_PLUGIN_TIMEOUT",
                "1",
                lambda: _sampler(
                    e, "hangs", registries=load_registries(plugins_dirs=[e.plugin_dir(MISBEHAVING_TERMS, "bad_terms")])
                ).sample(e.good_scene(), samples=2),
            )
        ),
        r"guidance 'hangs' at step t=\d+ took longer than 1 s \(GFTD_PLUGIN_TIMEOUT sets the limit, 0: none\)",
        PluginError,
    ),
    Case(
        "plugin-import-hangs",
        "api",
        "a plugin file that sleeps 600 s at import, with GFTD_PLUGIN_TIMEOUT=1",
        lambda e: (
            lambda: _with_env(
                "GFTD_PLUGIN_TIMEOUT",
                "1",
                lambda: load_registries(plugins_dirs=[e.plugin_dir(HANGING_IMPORT, "sleepy")]),
            )
        ),
        r"plugin file .*sleepy\.py: its import took longer than 1 s",
        PluginError,
    ),
    Case(
        "plugin-file-sys-exit-at-import",
        "api",
        "a plugin file that calls sys.exit(3) at import",
        lambda e: lambda: load_registries(plugins_dirs=[e.plugin_dir(QUITTING_IMPORT, "quitter")]),
        r"plugin file .*quitter\.py failed to import \(SystemExit: 3\)",
        PluginError,
    ),
    Case(
        "plugin-timeout-env-bad",
        "api",
        "GFTD_PLUGIN_TIMEOUT=soon",
        lambda e: lambda: _with_env("GFTD_PLUGIN_TIMEOUT", "soon", load_registries),
        r"GFTD_PLUGIN_TIMEOUT='soon': expected seconds \(a number >= 0; 0 turns the limit off\)",
        ParameterError,
    ),
    Case(
        "api-checkpoint-unknown",
        "api",
        "Sampler('nowhere')",
        lambda e: lambda: Sampler("nowhere"),
        r"checkpoint 'nowhere' is neither a folder nor a bundled model",
        CheckpointError,
    ),
    Case(
        "api-load-model-pickle",
        "api",
        "load_model of a torch.save file",
        lambda e: (torch.save({"w": 1}, e.tmp / "m.pt"), lambda: load_model(e.tmp / "m.pt", load_registries()))[1],
        r"m\.pt looks like a pickle/torch\.save file",
        CheckpointError,
    ),
    Case(
        "api-read-sgan-duplicate",
        "api",
        "read_sgan_file with a repeated row",
        lambda e: lambda: read_sgan_file(e.file("d.txt", "0 1 0 0\n0 1 1 1\n")),
        r"d\.txt:2: duplicate row for frame 0, ped 1 \(first at line 1\)",
        DataError,
    ),
    Case(
        "api-config-override",
        "api",
        "load_config(overrides=['pca_k=0'])",
        lambda e: lambda: load_config(None, ["pca_k=0"]),
        r"config: pca_k: Input should be greater than or equal to 1",
        ConfigError,
    ),
    Case(
        "api-unknown-component",
        "api",
        "registries.guidance.create('nope')",
        lambda e: lambda: load_registries().guidance.create("nope"),
        r"unknown guidance 'nope'; available: ",
        UnknownComponentError,
    ),
    Case(
        "api-plugins-dir-missing",
        "api",
        "load_registries(plugins_dirs=[missing])",
        lambda e: lambda: load_registries(plugins_dirs=[e.tmp / "nope"]),
        r"plugins folder .*nope does not exist",
        PluginError,
    ),
    Case(
        "api-max-memory-invalid",
        "api",
        "Sampler(max_memory_gib=-1)",
        lambda e: lambda: _sampler(e, max_memory_gib=-1.0),
        r"max_memory_gib must be a positive number or None",
        ParameterError,
    ),
    Case(
        "api-memory-300-agents-bundled",
        "api",
        "300 agents x 47 samples on the bundled eth model (4.05 GiB)",
        lambda e: lambda: Sampler("eth", Reconstruction()).sample(e.scene("crowd.json", _crowd(300)), samples=47),
        r"crowd\.json: 300 agents x 47 samples need an estimated 4\.05 GiB per guided step, above the 4 GiB bound; "
        r"lower --samples to 46 or less, split the scene",
        ResourceError,
    ),
    # issue 23, round two: resume checks, eval outputs, checkpoint paths, scene JSON, API arguments
    Case(
        "train-resume-other-split",
        "cli",
        "--resume an eth run with --split hotel",
        lambda e: _resume(e, "--split", "hotel"),
        r"run/last: --resume asks for another configuration than the run's "
        r"\(split \"eth\" in the run, \"hotel\" asked\)",
    ),
    Case(
        "train-resume-fewer-epochs",
        "cli",
        "--resume a 20-epoch run with epochs=5",
        lambda e: _resume(e, "--set", "epochs=5"),
        r"\(epochs 20 in the run, 5 asked \(a run's epochs can grow, not shrink\)\)",
    ),
    Case(
        "train-resume-other-schedule",
        "cli",
        "--resume a cosine run with schedule=linear",
        lambda e: _resume(e, "--set", "schedule=linear"),
        r"\(schedule \"cosine\" in the run, \"linear\" asked\)",
    ),
    Case(
        "train-resume-other-dataset",
        "cli",
        "--resume an eth_ucy run with dataset=folder",
        lambda e: _resume(e, "--set", "dataset=folder"),
        r"\(dataset \"eth_ucy\" in the run, \"folder\" asked\)",
    ),
    Case(
        "train-resume-json-invalid",
        "cli",
        "--resume with last/train.json edited into invalid JSON",
        lambda e: (lambda run: (_truncate(run / "last" / "train.json", 40), _resume(e, out=run))[1])(e.run_folder()),
        r"run/last/train\.json is not valid JSON",
    ),
    Case(
        "train-resume-epoch-negative",
        "cli",
        "--resume with train.json epoch edited to -3",
        lambda e: _resume(e, out=_edit_train_json(e, lambda d: d.update(epoch=-3))),
        r"run/last/train\.json: epoch must be a whole number >= 0, got -3; the file was edited or damaged",
    ),
    Case(
        "train-resume-epoch-fractional",
        "cli",
        "--resume with train.json epoch 2.5",
        lambda e: _resume(e, out=_edit_train_json(e, lambda d: d.update(epoch=2.5))),
        r"train\.json: epoch must be a whole number >= 0, got 2\.5",
    ),
    Case(
        "train-resume-history-emptied",
        "cli",
        "--resume with train.json history emptied",
        lambda e: _resume(e, out=_edit_train_json(e, lambda d: d.update(history=[]))),
        r"train\.json: history must hold one record per epoch done \(20\), got \"0 records\"",
    ),
    Case(
        "train-resume-best-val-string",
        "cli",
        "--resume with train.json best_val a string",
        lambda e: _resume(e, out=_edit_train_json(e, lambda d: d.update(best_val="low"))),
        r"train\.json: best_val must be a number, got \"low\"",
    ),
    Case(
        "train-resume-int32-weights",
        "cli",
        "--resume from a train.safetensors of int32 weights (hash updated)",
        lambda e: _resume(e, out=_int32_run(e)),
        r"run/last/train\.safetensors: tensor .* is int32, the model's is float32 \(and \d+ more tensors\)",
    ),
    Case(
        "checkpoint-int32-weights",
        "cli",
        "model.safetensors of int32 tensors (hash updated)",
        lambda e: e.sample(
            "--checkpoint",
            str(e.checkpoint_copy(files=lambda d: _retyped(d, "model.safetensors", "model.json"))),
        ),
        r"ckpt/model\.safetensors: tensor .* is int32, the model's is float32",
    ),
    Case(
        "checkpoint-weights-a-folder",
        "cli",
        "model.safetensors that is a folder",
        lambda e: e.sample(
            "--checkpoint", str(e.checkpoint_copy(files=lambda d: _folder_in_place(d / "model.safetensors")))
        ),
        r"ckpt/model\.safetensors is a folder; a checkpoint file is expected there",
    ),
    Case(
        "checkpoint-model-json-a-folder",
        "cli",
        "model.json that is a folder",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: _folder_in_place(d / "model.json")))),
        r"ckpt/model\.json is a folder; a checkpoint file is expected there",
    ),
    Case(
        "checkpoint-model-json-symlink-loop",
        "cli",
        "model.json a symbolic link to itself",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: _loop(d / "model.json")))),
        r"ckpt/model\.json is a symbolic link that leads nowhere \(a loop or a missing target\)",
    ),
    Case(
        "checkpoint-weights-symlink-loop",
        "cli",
        "model.safetensors a symbolic link to itself",
        lambda e: e.sample("--checkpoint", str(e.checkpoint_copy(files=lambda d: _loop(d / "model.safetensors")))),
        r"ckpt/model\.safetensors is a symbolic link that leads nowhere",
    ),
    Case(
        "checkpoint-folder-symlink-loop",
        "cli",
        "--checkpoint a symbolic link to itself",
        lambda e: (lambda link: (link.symlink_to(link.name), e.sample("--checkpoint", str(link)))[1])(e.tmp / "loop"),
        r"loop is a symbolic link that leads nowhere",
    ),
    Case(
        "eval-save-npz-a-folder",
        "cli",
        "--save-npz an existing folder",
        lambda e: _eval(e, "--save-npz", str(e.tmp)),
        r"--save-npz .* is a folder; give a file name inside it",
    ),
    Case(
        "eval-save-npz-under-a-file",
        "cli",
        "--save-npz under a regular file",
        lambda e: _eval(e, "--save-npz", str(e.file("plain.txt", "x") / "p.npz")),
        r"cannot write under .*plain\.txt: .*plain\.txt is a file",
    ),
    Case(
        "eval-harness-a-file",
        "cli",
        "--export-harness an existing regular file",
        lambda e: _eval(e, "--export-harness", str(e.file("h.txt", "x"))),
        r"--export-harness .*h\.txt is a file; the harness layout is a folder",
    ),
    Case(
        "eval-harness-under-a-file",
        "cli",
        "--export-harness under a regular file",
        lambda e: _eval(e, "--export-harness", str(e.file("plain.txt", "x") / "harness")),
        r"cannot write under .*plain\.txt/harness: .*plain\.txt is a file",
    ),
    Case(
        "json-nested-too-deep",
        "cli",
        "a JSON scene nested 100 000 lists deep",
        lambda e: e.sample(scene=e.scene("deep.json", "[" * 100_000 + "]" * 100_000)),
        r"deep\.json: not a readable JSON scene \(nested too deeply",
    ),
    Case(
        "json-scene-with-frame",
        "cli",
        "--frame with a JSON scene",
        lambda e: e.sample("--frame", "3"),
        r"good\.json: --frame 3 chooses the current frame of a Social-GAN text scene; .*drop --frame",
    ),
    Case(
        "api-term-times-string",
        "api",
        "Reconstruction() * 'a'",
        lambda e: lambda: Reconstruction() * "a",
        r"guidance 'rec' \* 'a': a term is scaled by a number, not str",
        ParameterError,
    ),
    Case(
        "api-term-plus-number",
        "api",
        "Reconstruction() + 3",
        lambda e: lambda: Reconstruction() + 3,
        r"guidance 'rec' \+ 3: terms add to terms, not int",
        ParameterError,
    ),
    Case(
        "api-term-weight-string",
        "api",
        "Reconstruction(weight='a')",
        lambda e: lambda: Reconstruction(weight="a"),
        r"guidance 'rec': weight: Input should be a valid number",
        ParameterError,
    ),
    Case(
        "api-term-parameter-out-of-range",
        "api",
        "Repeller(radius=-1): a term built in Python is held to its parameter model",
        lambda e: lambda: Repeller(radius=-1),
        r"guidance 'rep': radius: Input should be greater than 0; valid parameters: .*radius",
        ParameterError,
    ),
    Case(
        "api-conditioner-parameter-out-of-range",
        "api",
        "Repaint(mix=2)",
        lambda e: lambda: Repaint(mix=2),
        r"guidance 'repaint': mix: Input should be less than or equal to 1",
        ParameterError,
    ),
    Case(
        "api-corruption-parameter-out-of-range",
        "api",
        "Noise(sigma=-1)",
        lambda e: lambda: Noise(sigma=-1),
        r"corruption 'noise': sigma: Input should be greater than or equal to 0",
        ParameterError,
    ),
    Case(
        "api-schedule-unknown",
        "api",
        "NoiseSchedule.named('x', 10)",
        lambda e: lambda: NoiseSchedule.named("x", 10),
        r"unknown schedule 'x'; available: linear, cosine",
        ParameterError,
    ),
    Case(
        "api-schedule-respaced-fractional",
        "api",
        "NoiseSchedule.named('cosine', 10).respaced(2.5)",
        lambda e: lambda: NoiseSchedule.named("cosine", 10).respaced(2.5),
        r"steps 2\.5: expected a whole number from 1 to 10",
        ParameterError,
    ),
    Case(
        "api-to-local-not-a-tensor",
        "api",
        "to_local('a', origin, angle)",
        lambda e: lambda: to_local("a", torch.zeros(2), torch.zeros(())),
        r"to_local: points must be a tensor \(\.\.\., T, 2\), got str",
        ParameterError,
    ),
    Case(
        "api-to-local-wrong-shape",
        "api",
        "to_local on points of 3 coordinates",
        lambda e: lambda: to_local(torch.zeros(4, 3), torch.zeros(2), torch.zeros(())),
        r"to_local: points must be a tensor \(\.\.\., T, 2\), got \(4, 3\)",
        ParameterError,
    ),
    Case(
        "api-gaussian-energy-rows-mismatch",
        "api",
        "gaussian_energy with 3 operator rows for 2 residual frames",
        lambda e: lambda: gaussian_energy(torch.zeros(1, 2, 2), 0.1, None, torch.zeros(3, 20)),
        r"gaussian_energy: rows must be \(2, T\), one per residual frame; got \(3, 20\)",
        ParameterError,
    ),
    Case(
        "api-checkpoint-not-a-path",
        "api",
        "Sampler(3)",
        lambda e: lambda: Sampler(3),
        r"checkpoint: expected a bundled model name or a folder, got 3",
        CheckpointError,
    ),
    Case(
        "api-options-wrong-type",
        "api",
        "Sampler(options=3)",
        lambda e: lambda: _sampler(e, options=3),
        r"options: expected a SamplerOptions or None, got 3",
        ParameterError,
    ),
    Case(
        "api-goals-a-list",
        "api",
        "Sampler.sample(goals=[1, 2])",
        lambda e: lambda: _sampler(e).sample(e.good_scene(), samples=2, goals=[1, 2]),
        r"goals: expected a dict \{agent id: \(x, y\)\} or None, got \[1, 2\]",
        ParameterError,
    ),
    Case(
        "api-scene-not-a-path",
        "api",
        "Sampler.sample(scene=3)",
        lambda e: lambda: _sampler(e).sample(3, samples=2),
        r"scene: expected a Scene or a file path, got 3",
        DataError,
    ),
]

CASE_IDS = [c.id for c in CASES]
SUBPROCESS_CASES = ["json-boolean-id", "samples-zero", "checkpoint-truncated-weights"]
RECORDED: dict[str, str] = {}
"""Case id -> the message it got in this session (written into docs/reliability.md on request)."""


@pytest.fixture
def env(tmp_path, tiny_checkpoint, synthetic_root, install_fake_plugin) -> Env:
    work = tmp_path / "work"
    work.mkdir()
    return Env(work, tiny_checkpoint, synthetic_root, install_fake_plugin)


def _normalise(message: str, env: Env) -> str:
    for path, label in ((env.tmp, "TMP"), (env.checkpoint, "TINY"), (env.data_root, "DATA")):
        message = message.replace(str(path), label)
    return message


def test_the_table_is_large_and_ids_are_unique():
    assert len(CASES) >= 40 and len(set(CASE_IDS)) == len(CASE_IDS)
    assert all(c.where in ("cli", "api") for c in CASES)
    assert set(SUBPROCESS_CASES) <= set(CASE_IDS)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_bad_input_gets_one_line(case: Case, env: Env, capsys):
    """The case's input is refused with one line matching its pattern (exit code 2 on the CLI)."""
    built = case.build(env)
    if case.where == "cli":
        code, out, err = run_cli(built, capsys)
        assert code == 2, (code, err)
        assert "Traceback" not in err and out == "", err
        assert err.startswith("error: ") and err.count("\n") == 1, err
        message = err[len("error: ") : -1]
    else:
        with pytest.raises(GftdError) as info:
            built()
        message = str(info.value)
        assert "\n" not in message
        assert isinstance(info.value, case.error), type(info.value)
    assert re.search(case.match, message), message
    RECORDED[case.id] = _normalise(message, env)


@pytest.mark.parametrize(
    "case", [c for c in CASES if c.where == "cli" and c.error is not GftdError], ids=lambda c: c.id
)
def test_cli_cases_raise_the_expected_error_class(case: Case, env: Env, monkeypatch):
    """The CLI cases that name an error class raise it (seen through the exception ``main`` catches)."""
    seen: list[BaseException] = []
    import gftd_core.cli.app as cli

    original = cli.app

    def app(*args: Any, **kwargs: Any) -> Any:
        try:
            return original(*args, **kwargs)
        except GftdError as exc:
            seen.append(exc)
            raise

    monkeypatch.setattr(cli, "app", app)
    with pytest.raises(SystemExit):
        main(case.build(env))
    assert seen and isinstance(seen[0], case.error), seen


@pytest.mark.parametrize("case_id", SUBPROCESS_CASES)
def test_the_real_entry_point_prints_one_line(case_id: str, env: Env):
    """``python -m gftd_core.cli.app`` (what the ``gftd`` script runs): exit code 2, one line, no traceback."""
    case = CASES[CASE_IDS.index(case_id)]
    cmd = [sys.executable, "-m", "gftd_core.cli.app", *case.build(env)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1, proc.stderr
    assert re.search(case.match, proc.stderr), proc.stderr


# -- docs/reliability.md ------------------------------------------------------------------------------


def _doc_rows() -> dict[str, tuple[str, str]]:
    """Case id -> (where, message) from the table in docs/reliability.md."""
    text = DOC.read_text()
    table = text[text.index(TABLE_START) : text.index(TABLE_END)]
    rows = {}
    for line in table.splitlines():
        m = re.match(r"\| `([^`]+)` \| (cli|api) \| .* \| `(.*)` \|$", line)
        if m:
            rows[m[1]] = (m[2], m[3].replace("\\|", "|"))
    return rows


def _table() -> str:
    lines = [TABLE_START, "", "| case | where | input | message (`error: ` omitted) |", "|---|---|---|---|"]
    for c in CASES:
        message = RECORDED[c.id].replace("|", "\\|")
        lines.append(f"| `{c.id}` | {c.where} | {c.what.replace('|', '/')} | `{message}` |")
    return "\n".join([*lines, "", TABLE_END])


def test_reliability_doc_lists_every_case():
    """Every case is in docs/reliability.md with a message its pattern matches (rewritten on request)."""
    if os.environ.get("GFTD_UPDATE_DOCS") and set(RECORDED) == set(CASE_IDS):
        text = DOC.read_text()
        head, tail = text[: text.index(TABLE_START)], text[text.index(TABLE_END) + len(TABLE_END) :]
        DOC.write_text(head + _table() + tail)
    rows = _doc_rows()
    missing = [c for c in CASE_IDS if c not in rows]
    assert not missing, f"docs/reliability.md lacks cases {missing}; rerun with GFTD_UPDATE_DOCS=1"
    assert list(rows) == CASE_IDS, "docs/reliability.md lists cases the table does not have, or in another order"
    for case in CASES:
        where, message = rows[case.id]
        assert where == case.where and re.search(case.match, message), (case.id, message)
