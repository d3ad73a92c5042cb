"""What a scene's predictions must not depend on (issue 22), with a bundled model at a fixed seed.

An agent too far away to interact, the orientation of the world frame and where its origin lies
are not properties of the walkers: adding a standing agent 60 m away must leave the others' samples
where they were, and rotating and moving a whole scene must rotate and move its samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gftd_core.api import Sampler
from gftd_core.data.scene import Scene

SAMPLES = 6


@pytest.fixture(scope="module")
def sampler() -> Sampler:
    return Sampler("zara1")


def walkers(n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``n`` agents walking side by side (1.5 m apart, 1.2 m/s, slowly turning): history and ids."""
    t = np.arange(8)[:, None] * 0.4
    paths = []
    for i in range(n):
        heading = 0.3 + 0.1 * i + 0.05 * t
        step = np.concatenate([np.cos(heading), np.sin(heading)], axis=1) * 1.2 * 0.4
        paths.append(np.cumsum(step, axis=0) + np.array([0.0, 1.5 * i]))
    return np.stack(paths), np.arange(1, n + 1)


def scene(history: np.ndarray, ids: np.ndarray) -> Scene:
    return Scene("walkers", 7, ids, history, np.ones(history.shape[:2], dtype=bool))


@pytest.mark.parametrize("distance, changes", [(60.0, False), (2.0, True)])
def test_a_standing_agent_changes_the_walkers_only_when_near(sampler: Sampler, distance: float, changes: bool) -> None:
    """60 m away: the walkers' samples stay within 5 cm; 2 m away they move (so the test can fail)."""
    history, ids = walkers()
    alone = sampler.sample(scene(history, ids), samples=SAMPLES, seed=3).world
    standing = np.broadcast_to(history[:, -1].mean(0) + np.array([distance, 0.0]), (1, 8, 2))
    crowd = scene(np.concatenate([history, standing]), np.append(ids, 99))
    with_standing = sampler.sample(crowd, samples=SAMPLES, seed=3).world[:, : len(ids)]
    assert (np.abs(with_standing - alone).max() > 0.05) == changes


@pytest.mark.parametrize("angle, shift", [(1.0, (0.0, 0.0)), (4.0, (80.0, -60.0)), (2.5, (1000.0, -2000.0))])
def test_rotating_and_moving_a_scene_rotates_and_moves_its_samples(sampler: Sampler, angle: float, shift) -> None:
    """To 1e-4 m, plus sixteen float32 spacings at the scene's coordinates: the guidance terms compute their
    residuals in world metres in float32 (0.12 mm apart at 2 km), and 50 guided steps add up a dozen such
    roundings (2 mm at 2 km). A heading or a feature taken from the world frame moves samples by
    centimetres or more."""
    history, ids = walkers()
    history[1] = history[1, -1]  # one agent standing exactly still: its heading must not come from the world's +x
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    base = sampler.sample(scene(history, ids), samples=SAMPLES, seed=5).world
    moved = sampler.sample(scene(history @ rot.T + np.array(shift), ids), samples=SAMPLES, seed=5).world
    resolution = 16 * float(np.spacing(np.float32(np.abs(moved).max())))
    np.testing.assert_allclose(moved, base @ rot.T + np.array(shift), rtol=0, atol=1e-4 + resolution)


def test_a_still_agent_faces_its_nearest_neighbour() -> None:
    """The heading of an agent with no motion comes from the scene, not from the world frame."""
    history, ids = walkers()
    history[1] = history[1, -1]
    batch = scene(history, ids).to_batch()
    others = history[[0, 2], -1] - history[1, -1]
    nearest = others[np.linalg.norm(others, axis=1).argmin()]
    assert float(batch.angle[0, 1]) == pytest.approx(math.atan2(nearest[1], nearest[0]), abs=1e-6)
