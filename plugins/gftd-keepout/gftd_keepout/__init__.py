"""gftd plugin: the ``keepout`` guidance term (static obstacles, see :mod:`gftd_keepout.term`)."""

from __future__ import annotations

from gftd_core.plugin import Registrar, hookimpl

__version__ = "0.1.0"


@hookimpl
def register_guidance(register: Registrar) -> None:
    from gftd_keepout.term import Keepout, KeepoutParams

    register("keepout", Keepout, KeepoutParams)
