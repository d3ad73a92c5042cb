"""Every registered guidance term, built-in or installed plugin, meets the contract of gftd_core.testing."""

from __future__ import annotations

import pytest

from gftd_core.host.loading import load_registries
from gftd_core.testing import check_guidance_term, guidance_cases

REGISTRY = load_registries().guidance


def test_the_builtin_terms_are_all_checked():
    assert {"rec", "gauss", "goal", "rep"} <= set(REGISTRY.names())


@pytest.mark.parametrize("component,params", guidance_cases(REGISTRY))
def test_registered_term_meets_the_contract(component, params):
    check_guidance_term(component, params)


@pytest.mark.parametrize(
    "name,params",
    [("gauss", {"noise_std": 0.1}), ("goal", {"step": 0}), ("rep", {"radius": 2.0})],
    ids=["gauss-fixed-sigma", "goal-first-step", "rep-wide"],
)
def test_builtin_terms_meet_the_contract_with_non_default_params(name, params):
    check_guidance_term(REGISTRY.get(name), params, seed=1)
