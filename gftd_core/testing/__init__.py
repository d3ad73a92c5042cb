"""Test kit for plugin authors: a synthetic step context and the guidance-term contract.

>>> from gftd_core.host.loading import load_registries
>>> from gftd_core.testing import check_guidance_term
>>> check_guidance_term(load_registries().guidance.get("rec"))
"""

from gftd_core.testing.contract import CHECKS, check_guidance_term, example_params, guidance_cases
from gftd_core.testing.operators import check_conditioner, check_selector
from gftd_core.testing.synthetic import make_step_context

__all__ = [
    "CHECKS",
    "check_conditioner",
    "check_guidance_term",
    "check_selector",
    "example_params",
    "guidance_cases",
    "make_step_context",
]
