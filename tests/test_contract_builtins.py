"""Every registered guidance term, built-in or installed plugin, meets the contract of gftd_core.testing."""

from __future__ import annotations

import pytest

from gftd_core.host.guidance import StepContext
from gftd_core.host.loading import load_registries
from gftd_core.host.registry import Provider, Registrar
from gftd_core.testing import check_conditioner, check_guidance_term, check_selector, guidance_cases

REGISTRIES = load_registries()
REGISTRY = REGISTRIES.guidance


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


@pytest.mark.parametrize("name", REGISTRIES.conditioner.names())
def test_registered_conditioner_meets_the_contract(name):
    check_conditioner(REGISTRIES.conditioner.get(name))


@pytest.mark.parametrize("name", REGISTRIES.selector.names())
def test_registered_selector_meets_the_contract(name):
    check_selector(REGISTRIES.selector.get(name), {"candidates": 6})


class RowMixer:
    """Adds the mean over rows: breaks row independence."""

    name = "mixer"

    def apply(self, z_prev, ctx: StepContext):
        return z_prev + z_prev.mean(0, keepdim=True) * ctx.problem.agent_mask[..., None]


def test_the_conditioner_contract_catches_a_row_mixer():
    registry = load_registries().conditioner
    Registrar(registry, Provider("tests", "tests", "0"))("mixer", RowMixer)
    with pytest.raises(AssertionError, match="other rows"):
        check_conditioner(registry.get("mixer"))
