"""Hook implementations registering the built-in guidance components."""

from __future__ import annotations

from gftd_core.plugin import Registrar, hookimpl


@hookimpl
def register_guidance(register: Registrar) -> None:
    from gftd_guidance.noise import GaussianLikelihood, GaussParams
    from gftd_guidance.terms import Goal, GoalParams, Reconstruction, RecParams, Repeller, RepParams

    register("rec", Reconstruction, RecParams)
    register("gauss", GaussianLikelihood, GaussParams)
    register("goal", Goal, GoalParams)
    register("rep", Repeller, RepParams)


@hookimpl
def register_conditioners(register: Registrar) -> None:
    from gftd_guidance.goalpin import GoalPin, GoalPinParams
    from gftd_guidance.repaint import Repaint, RepaintParams

    register("repaint", Repaint, RepaintParams)
    register("goalpin", GoalPin, GoalPinParams)


@hookimpl
def register_corruptions(register: Registrar) -> None:
    from gftd_guidance.corruptions import MissingFrames, MissingParams, Noise, NoiseParams

    register("noise", Noise, NoiseParams)
    register("missing", MissingFrames, MissingParams)
