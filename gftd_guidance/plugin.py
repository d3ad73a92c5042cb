"""Hook implementations registering the built-in guidance components."""

from __future__ import annotations

from gftd_core.hookspecs import hookimpl
from gftd_core.registry import Registrar


@hookimpl
def register_corruptions(register: Registrar) -> None:
    from gftd_guidance.corruptions import MissingFrames, MissingParams, Noise, NoiseParams

    register("noise", Noise, NoiseParams)
    register("missing", MissingFrames, MissingParams)
