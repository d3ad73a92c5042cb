"""Everything a plugin author imports, in one module (docs/plugins.md).

A plugin is a module with ``@hookimpl`` functions that receive a :class:`Registrar` and register
components: guidance terms (:class:`Term` subclasses with a :class:`TermParams` model),
condition operators (:class:`ConditionOperator`), selectors (:class:`Selector`), denoisers,
datasets and corruptions. Terms read the sampler's state through :class:`StepContext` and the
observations through :class:`Problem`; :func:`gaussian_energy` turns a residual with a physical
tolerance into an energy that composes with the built-ins, and :class:`AgentResiduals` (with
:func:`joint_energy`) lets the sampler solve one agent's residuals from several terms together
(docs/guidance.md). The contract kit
(:func:`check_guidance_term`, :func:`check_conditioner`, :func:`check_selector`,
:func:`make_step_context`) tests a component the way the core uses it;
:func:`load_registries` and :func:`build_guidance` build terms by name as ``gftd sample`` does.
"""

from gftd_core.data.frames import estimate_noise_std
from gftd_core.data.transforms import to_local, to_world
from gftd_core.data.view import SceneView
from gftd_core.data.windows import Window
from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.host.errors import DataError, GftdError, ParameterError, PluginError, SamplingError
from gftd_core.host.guidance import (
    AffineMap,
    ConditionOperator,
    GuidanceTerm,
    Problem,
    StepContext,
    Term,
    TermParams,
    gaussian_energy,
)
from gftd_core.host.hookspecs import hookimpl
from gftd_core.host.joint import AgentResiduals, joint_energy
from gftd_core.host.loading import Registries, load_registries
from gftd_core.host.registry import Registrar, check_params, format_validation_error
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.host.spec import build_guidance
from gftd_core.predict.selection import Selector
from gftd_core.testing import (
    check_conditioner,
    check_guidance_term,
    check_selector,
    guidance_cases,
    make_step_context,
)

__all__ = [
    "AffineMap",
    "AgentResiduals",
    "ConditionOperator",
    "DataError",
    "Denoiser",
    "GftdError",
    "GuidanceTerm",
    "NoiseSchedule",
    "ParameterError",
    "PluginError",
    "Problem",
    "Registrar",
    "Registries",
    "SamplingError",
    "SceneContext",
    "SceneView",
    "Selector",
    "StepContext",
    "Term",
    "TermParams",
    "Window",
    "build_guidance",
    "check_conditioner",
    "check_guidance_term",
    "check_params",
    "check_selector",
    "estimate_noise_std",
    "format_validation_error",
    "gaussian_energy",
    "guidance_cases",
    "hookimpl",
    "joint_energy",
    "load_registries",
    "make_step_context",
    "to_local",
    "to_world",
]
