"""Composed guidance on a real scene at the defaults (issue 19): goals are reached, the history holds.

The scene is the one issue 19 reported: current frame 1190 of ``crowds_zara01.txt`` (4 agents), the
slow agent 8 given a goal 3.6 m ahead along its heading, the bundled ``zara1`` model, K = 20, seed 3.
Before the energy semantics `rec,goal` ended 4.8 m from the goal and `rec,rep,goal` 5.8 m, with the
history error 10 x the `rec`-only one. Uses ``GFTD_DATA_ROOT`` or ``<repo>/../shared/data/eth_ucy``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from gftd_core.api import Sampler
from gftd_core.data.scene import load_scene
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import build_guidance

ROOT = Path(__file__).resolve().parents[1]
GOAL_TOLERANCE = 0.15


@pytest.fixture(scope="module")
def scene_and_goal():
    roots = [os.environ.get("GFTD_DATA_ROOT"), ROOT.parent / "shared" / "data" / "eth_ucy"]
    path = next((Path(r) / "zara1" / "test" / "crowds_zara01.txt" for r in roots if r), None)
    if path is None or not path.exists():
        pytest.skip("no ETH/UCY data: set GFTD_DATA_ROOT or place it at <repo>/../shared/data/eth_ucy")
    scene = load_scene(path, 1190)
    history = np.asarray(scene.history)[list(scene.agent_ids).index(8)]
    heading = (history[-1] - history[-2]) / np.linalg.norm(history[-1] - history[-2])
    return scene, history[-1] + 3.6 * heading


def _run(scene_and_goal, spec: str, steps: int | None = None) -> tuple[float, float]:
    """Agent 8's mean final distance to its goal and the mean `rec` loss (joint history residual, m)."""
    scene, goal = scene_and_goal
    regs = load_registries()
    terms, conditioners = build_guidance(spec, regs)
    result = Sampler("zara1", terms, conditioners, steps, registries=regs).sample(scene, 20, 3, {8: tuple(goal)})
    agent = list(scene.agent_ids).index(8)
    distance = float(np.linalg.norm(result.futures[:, agent, -1] - goal, axis=-1).mean())
    return distance, float(np.mean(result.losses["rec"]))


@pytest.mark.parametrize("spec", ["rec,goal", "rec,rep,goal", "rec,goal,speed"])
def test_the_goal_is_reached_and_the_history_holds_at_the_defaults(scene_and_goal, spec):
    if "speed" in spec:
        pytest.importorskip("gftd_speedlimit")
    free, free_rec = _run(scene_and_goal, "rec")
    distance, rec = _run(scene_and_goal, spec)
    assert free > 3.0, "without a goal term the slow agent must end far from the goal"
    assert distance < GOAL_TOLERANCE
    assert rec < 1.5 * free_rec


def test_fifty_and_a_hundred_steps_agree(scene_and_goal):
    """The same defaults at 50 and 100 steps end as close to the goal, within 5 cm."""
    (d50, _), (d100, _) = _run(scene_and_goal, "rec,rep,goal"), _run(scene_and_goal, "rec,rep,goal", 100)
    assert abs(d50 - d100) < 0.05 and d100 < GOAL_TOLERANCE
