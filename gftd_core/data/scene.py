"""User scenes for ``gftd sample``: Social-GAN text files or JSON, into a one-window Batch.

Social-GAN text (``frame ped x y``): the current frame is ``--frame`` or the
last frame of the file; each agent's history is its observations at the 8
frames ending at the current one (missing ones masked). Agents seen in those
8 frames but absent at the current one, and agents present at the current
frame with no earlier observation among the 8 (they just entered), are
ignored and reported. Rows after the current frame, if any, are the
ground-truth future (plotted when present).

JSON (``docs/scene-format.md``)::

    {"agents": [{"id": 1, "history": [[x, y], null, ..., [x, y]],  # 8 entries, oldest first
                 "goal": [x, y]}]}                               # goal optional

``null`` marks a missing frame; the last entry (the current frame) is required.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from gftd_core.data.batching import Batch, collate
from gftd_core.data.sgan import read_sgan_file
from gftd_core.data.windows import OBS_LEN, PRED_LEN, SEQ_LEN, Window, frame_step
from gftd_core.host.errors import DataError

MAX_COORDINATE = 1e6
"""Largest |x| or |y| accepted, metres: float32 (what the model computes in) resolves 6 cm there."""

GOAL_MAX_SPEED = 5.0
"""Goals farther than this speed (m/s) times the 4.8 s horizon from an agent's current position are refused."""

HORIZON_S = PRED_LEN * 0.4


@dataclass
class Scene:
    """One scene: agent ids, history ``(N, 8, 2)`` with mask, optional goals and ground truth."""

    name: str
    frame: int
    agent_ids: np.ndarray
    history: np.ndarray
    mask: np.ndarray
    goals: dict[int, tuple[float, float]] = field(default_factory=dict)
    future: np.ndarray | None = None
    ignored: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if len(self.agent_ids) == 0:
            raise DataError(f"{self.name}: no agent is present at the current frame {self.frame}")
        n = len(self.agent_ids)
        if np.shape(self.history) != (n, OBS_LEN, 2) or np.shape(self.mask) != (n, OBS_LEN):
            raise DataError(
                f"{self.name}: history {np.shape(self.history)} and mask {np.shape(self.mask)} must be "
                f"({n}, {OBS_LEN}, 2) and ({n}, {OBS_LEN}) for {n} agents"
            )
        observed = np.where(self.mask[..., None], self.history, 0.0)
        bad = ~np.isfinite(observed) | (np.abs(observed) > MAX_COORDINATE)
        if bad.any():
            i, j, _ = np.argwhere(bad)[0]
            finite = bool(np.isfinite(observed[i, j]).all())
            what = "NaN or infinite coordinates"
            if finite:
                what = f"coordinates beyond ±{MAX_COORDINATE:g} m (shift the scene near the origin)"
            raise DataError(
                f"{self.name}: agent {self.agent_ids[i]} history[{j}] {self.history[i, j].tolist()} holds {what}"
            )
        for i, agent in enumerate(self.agent_ids):
            if not self.mask[i, -1]:
                raise DataError(f"{self.name}: agent {agent} has no position at the current frame")
            if self.mask[i].sum() < 2:
                raise DataError(f"{self.name}: agent {agent} has one observed frame; at least 2 are needed")

    def window(self) -> Window:
        """The scene as a :class:`Window`: history (zero where not observed), the future where known (else
        zero) and the observed frames."""
        world = np.zeros((len(self.agent_ids), SEQ_LEN, 2))
        world[:, :OBS_LEN] = np.where(self.mask[..., None], self.history, 0.0)
        if self.future is not None:
            world[:, OBS_LEN:] = self.future
        return Window(self.name, self.frame, self.agent_ids, world, np.arange(SEQ_LEN), observed=self.mask)

    def to_batch(self) -> Batch:
        """A one-window :class:`Batch`, made by :func:`~gftd_core.data.batching.collate` like any window's."""
        return collate([self.window()])

    def goal_tensors(self) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, None]:
        if not self.goals:
            return None, None
        index = {int(a): i for i, a in enumerate(self.agent_ids)}
        goals, mask = torch.zeros(1, len(index), 2), torch.zeros(1, len(index), dtype=torch.bool)
        for agent, xy in self.goals.items():
            if agent not in index:
                raise DataError(
                    f"{self.name}: goal for agent {agent}, which is not in the scene "
                    f"(agents: {', '.join(map(str, index))})"
                )
            x, y = _goal_point(xy, f"{self.name}: goal for agent {agent}")
            here = self.history[index[agent], -1]
            distance, reach = math.hypot(x - here[0], y - here[1]), GOAL_MAX_SPEED * HORIZON_S
            if distance > reach:
                raise DataError(
                    f"{self.name}: goal ({x:g}, {y:g}) for agent {agent} is {distance:.1f} m from its current "
                    f"position, beyond reach in {HORIZON_S:g} s (at most {reach:g} m at {GOAL_MAX_SPEED:g} m/s); "
                    "put the goal on its way, within reach"
                )
            goals[0, index[agent]], mask[0, index[agent]] = torch.tensor([x, y]), True
        return goals, mask


def _is_number(value: object) -> bool:
    """A real number that is not a boolean (JSON ``true`` must not read as 1)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _goal_point(xy: object, where: str) -> tuple[float, float]:
    """A goal ``(x, y)`` of two finite numbers, else a one-line :class:`DataError`."""
    try:
        values = list(xy)  # type: ignore[call-overload]
    except TypeError:
        values = []
    if isinstance(xy, (str, bytes)) or len(values) != 2 or not all(_is_number(v) for v in values):
        raise DataError(f"{where}: expected (x, y), two numbers, got {xy!r}"[:200])
    x, y = _floats(values, where)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise DataError(f"{where}: coordinates must be finite, got ({x}, {y})")
    return x, y


def _floats(values: list, where: str) -> tuple[float, float]:
    try:
        return float(values[0]), float(values[1])
    except OverflowError:
        raise DataError(f"{where}: coordinates too large for a float") from None


def _frame_step(frames: np.ndarray, source: str) -> int:
    distinct = np.unique(frames)
    if distinct.size < 2:
        raise DataError(f"{source}: needs at least two distinct frames")
    return frame_step(distinct)


def _tracks(data: np.ndarray, agents: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``(len(agents), len(frames), 2)`` positions of ``agents`` at ``frames``, NaN where unseen.

    ``data`` rows ``frame ped x y`` hold each ``(frame, ped)`` once (:func:`read_sgan_file` checks).
    """
    track = np.full((len(agents), len(frames), 2), np.nan)
    agents, frames = np.asarray(agents, dtype=np.int64), np.asarray(frames, dtype=np.int64)
    frame_ids, agent_ids = data[:, 0].astype(np.int64), data[:, 1].astype(np.int64)
    keep = np.isin(agent_ids, agents) & np.isin(frame_ids, frames)
    by_agent, by_frame = np.argsort(agents), np.argsort(frames)
    rows = by_agent[np.searchsorted(agents, agent_ids[keep], sorter=by_agent)]
    slots = by_frame[np.searchsorted(frames, frame_ids[keep], sorter=by_frame)]
    track[rows, slots] = data[keep, 2:4]
    return track


def scene_from_sgan(path: Path, frame: int | None = None) -> Scene:
    """Read a Social-GAN text file as a scene at ``frame`` (default: its last frame)."""
    data = read_sgan_file(path)
    step = _frame_step(data[:, 0], str(path))
    current = int(data[:, 0].max()) if frame is None else int(frame)
    wanted = current + step * np.arange(-(OBS_LEN - 1), PRED_LEN + 1)
    if current not in set(data[:, 0].astype(int).tolist()):
        raise DataError(f"{path}: frame {current} does not occur in the file")
    frames = data[:, 0].astype(np.int64)
    off_grid = (frames >= wanted[0]) & (frames <= wanted[-1]) & ((frames - current) % step != 0)
    if off_grid.any():
        row = int(np.argmax(off_grid))
        raise DataError(
            f"{path}: frame {frames[row]} (ped {data[row, 1]:g}) is off the {step}-frame grid of the window "
            f"ending at frame {current}; frames must be evenly spaced"
        )
    present = np.unique(data[data[:, 0] == current, 1]).astype(int)
    in_history = np.isin(data[:, 0].astype(int), wanted[:OBS_LEN])
    seen = set(np.unique(data[in_history, 1]).astype(int).tolist())
    track = _tracks(data, present, wanted)
    observed = ~np.isnan(track[:, :OBS_LEN, 0])
    usable = observed.sum(-1) >= 2
    if not usable.any():
        raise DataError(
            f"{path}: no agent at frame {current} has another observation among the {OBS_LEN} frames "
            "ending there (at least 2 are needed)"
        )
    track, observed = track[usable], observed[usable]
    future = track[:, OBS_LEN:]
    return Scene(
        path.name,
        current,
        present[usable],
        np.nan_to_num(track[:, :OBS_LEN]),
        observed,
        future=future if bool(np.isfinite(future).all()) else None,
        ignored=sorted(seen - set(present[usable].tolist())),
    )


def _json_point(value: object, where: str) -> tuple[float, float] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)):
        raise DataError(f"{where}: expected [x, y] numbers or null, got {json.dumps(value)[:40]}")
    x, y = _floats(value, where)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise DataError(f"{where}: NaN or infinite coordinate in {json.dumps(value)[:40]}")
    return x, y


def scene_from_json(path: Path) -> Scene:
    """Read the JSON scene format (module doc)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a readable JSON scene ({exc})") from None
    except RecursionError:
        raise DataError(f"{path}: not a readable JSON scene (nested too deeply; a scene is 4 levels deep)") from None
    agents = doc.get("agents") if isinstance(doc, dict) else None
    if not isinstance(agents, list):
        raise DataError(f"{path}: expected an object with an 'agents' list")
    ids, hist, mask, goals = (
        [],
        np.zeros((len(agents), OBS_LEN, 2)),
        np.zeros((len(agents), OBS_LEN), bool),
        {},
    )
    for i, agent in enumerate(agents):
        where = f"{path}: agents[{i}]"
        agent_id = agent.get("id") if isinstance(agent, dict) else None
        if not isinstance(agent_id, int) or isinstance(agent_id, bool):
            raise DataError(f"{where}: needs an integer 'id', got {json.dumps(agent_id)[:40]}")
        points = agent.get("history")
        if not isinstance(points, list) or len(points) != OBS_LEN:
            raise DataError(f"{where}.history: expected {OBS_LEN} entries ([x, y] or null), oldest first")
        for j, p in enumerate(points):
            xy = _json_point(p, f"{where}.history[{j}]")
            if xy is not None:
                hist[i, j], mask[i, j] = xy, True
        if agent.get("goal") is not None:
            goals[agent["id"]] = _json_point(agent["goal"], f"{where}.goal")
        ids.append(agent["id"])
    if len(set(ids)) != len(ids):
        raise DataError(f"{path}: duplicate agent ids")
    return Scene(path.name, 0, np.array(ids), hist, mask, goals)


def load_scene(path: Path, frame: int | None = None) -> Scene:
    """A scene from ``.json`` or Social-GAN text, by suffix; ``frame`` (the current frame of a text
    scene) given for a JSON scene, whose history ends at its one current frame, is an error."""
    if not isinstance(path, (str, os.PathLike)):
        raise DataError(f"scene: expected a Scene or a file path, got {path!r:.60}")
    path = Path(path)
    if path.suffix.lower() != ".json":
        return scene_from_sgan(path, frame)
    if frame is not None:
        raise DataError(
            f"{path}: --frame {frame} chooses the current frame of a Social-GAN text scene; a JSON scene has "
            "one (its histories' last entry): drop --frame"
        )
    return scene_from_json(path)
