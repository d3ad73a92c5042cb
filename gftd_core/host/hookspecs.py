"""Hook specifications of the ``gftd`` plugin host.

Each hook receives one argument, ``register``, a callback built by the host
(:class:`gftd_core.host.registry.Registrar`)::

    register(name, factory, params=None, description=None)

``name`` is lower-case (``[a-z][a-z0-9_]*``), ``factory`` builds the component
from its validated parameters (``factory(**params.model_dump())``), ``params``
is a pydantic model class (``extra="forbid"`` recommended) and ``description``
is one line (defaults to the first line of the factory's docstring).
The host records which distribution and version each component came from,
rejects duplicate names and validates names and parameter models.
"""

from __future__ import annotations

import pluggy

from gftd_core.host.registry import Registrar

PROJECT = "gftd"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def register_guidance(register: Registrar) -> None:
    """Register guidance terms: differentiable losses on the predicted clean sample.

    A guidance factory returns an object with ``loss(ctx) -> Tensor[B]`` (one
    loss per window and sample, see :class:`gftd_core.host.guidance.GuidanceTerm`).
    """


@hookspec
def register_conditioners(register: Registrar) -> None:
    """Register condition operators: hard steps applied after each reverse step.

    A conditioner factory returns an object with ``apply(z_prev, ctx) -> Tensor``
    (see :class:`gftd_core.host.guidance.ConditionOperator`), RePaint for example.
    """


@hookspec(
    warn_on_impl=DeprecationWarning(
        "register_noise_models is deprecated and nothing reads its components: a likelihood term such as "
        "gauss holds its own noise model; the hook goes in the next release"
    )
)
def register_noise_models(register: Registrar) -> None:
    """Deprecated: measurement-noise models were never read by any term; the hook goes in the next release."""


@hookspec
def register_denoisers(register: Registrar) -> None:
    """Register denoiser networks (subclasses of :class:`gftd_core.host.denoiser.Denoiser`)."""


@hookspec
def register_datasets(register: Registrar) -> None:
    """Register scene sources: factories returning an object with ``windows(part)``."""


@hookspec
def register_corruptions(register: Registrar) -> None:
    """Register data corruptions (noise, missing frames) for robustness studies.

    A corruption factory returns an object with
    ``__call__(history, mask, generator) -> (history, mask)`` that never touches
    the ground-truth future.
    """


@hookspec
def register_selectors(register: Registrar) -> None:
    """Register selectors: summaries of M drawn joint samples by the K returned.

    A selector factory returns a callable ``(samples, agent_mask, k) -> Tensor`` with an attribute
    ``candidates`` (the M to draw), see :mod:`gftd_core.predict.selection`.
    """


KINDS: dict[str, str] = {
    "guidance": "register_guidance",
    "conditioner": "register_conditioners",
    "noise_model": "register_noise_models",
    "denoiser": "register_denoisers",
    "dataset": "register_datasets",
    "corruption": "register_corruptions",
    "selector": "register_selectors",
}
"""Component kind -> the hook through which plugins register it."""
