"""What a plugin's ``draw(ax, view)`` reads: one scene in world metres, as numpy arrays.

:func:`gftd_core.predict.plotting.scene_figure` builds a :class:`SceneView` of the scene it plots
and passes it to the ``draw`` method of every guidance term and condition operator it is given
(docs/plugins.md, "Drawing what a component enforces"); the contract kit passes one made from its
synthetic scene.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

NEUTRAL = "0.35"
"""The colour of anything not tied to one agent (a matplotlib grey level)."""


@dataclass(frozen=True)
class SceneView:
    """The scene a plot shows: agents, their observed history, their goals and their colours.

    ``agent_ids`` ``(N,)``; ``history`` ``(N, H, 2)`` metres, oldest first, the last frame the
    current one; ``mask`` ``(N, H)``, ``True`` where observed; ``goals`` ``{agent id: (x, y)}``
    (the goals sampling was given, scene and caller merged); ``colours`` ``{agent id: colour}``.
    """

    agent_ids: np.ndarray
    history: np.ndarray
    mask: np.ndarray
    goals: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    colours: Mapping[int, str] = field(default_factory=dict)

    def colour(self, agent: int) -> str:
        """The colour the plot gives ``agent`` (a neutral grey for an id it does not show)."""
        return self.colours.get(int(agent), NEUTRAL)
