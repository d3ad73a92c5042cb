"""The drawing contract: a component's optional ``draw(ax, view)`` draws onto a fresh Axes without error.

:func:`check_draw` builds the :class:`~gftd_core.data.view.SceneView` of the synthetic scene's
first window (:func:`synthetic_view`: its real agents, their history and goals) and calls
``draw`` on the Axes of a new figure; the guidance-term contract (``draws`` in
:data:`~gftd_core.testing.contract.CHECKS`) and the conditioner contract run it on every
component that has a ``draw``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gftd_core.data.view import SceneView
from gftd_core.host.guidance import StepContext

SYNTHETIC_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")


def synthetic_view(ctx: StepContext) -> SceneView:
    """The view of row 0 of ``ctx`` (window 0): real agents, numbered from 0, with history and goals."""
    prob = ctx.problem
    real = prob.agent_mask[0].numpy()
    ids = np.flatnonzero(real)
    history = prob.history[0].detach().numpy()[real] if prob.history is not None else np.zeros((len(ids), 0, 2))
    mask = prob.history_mask[0].numpy()[real] if prob.history_mask is not None else np.ones(history.shape[:2], bool)
    goals = {}
    if prob.goals is not None and prob.goal_mask is not None:
        goals = {int(a): tuple(map(float, prob.goals[0, a])) for a in ids if prob.goal_mask[0, a]}
    colours = {int(a): SYNTHETIC_COLOURS[i % len(SYNTHETIC_COLOURS)] for i, a in enumerate(ids)}
    return SceneView(ids, history, mask, goals, colours)


def check_draw(component: Any, ctx: StepContext) -> None:
    """``component.draw(ax, view)`` on a fresh Axes with :func:`synthetic_view`; AssertionError if it raises."""
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    try:
        component.draw(ax, synthetic_view(ctx))
    except Exception as exc:
        raise AssertionError(
            f"draw(ax, view) raised {type(exc).__name__}: {exc}; it must draw onto any matplotlib Axes "
            "from the SceneView alone (docs/plugins.md, 'Drawing what a component enforces')"
        ) from None
