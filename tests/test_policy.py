"""Sampling policies: presets load, overrides change one key, plan() makes the per-window choices."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

import gftd_core
from gftd_core.host.errors import ParameterError
from gftd_core.predict.policy import PRESETS, SamplingPolicy, WindowStats, plan, resolve_policy


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_loads_and_round_trips_through_toml(name, tmp_path):
    policy = SamplingPolicy.preset(name)
    path = tmp_path / "p.toml"
    path.write_text(policy.to_toml())
    assert SamplingPolicy.load(path) == policy


def test_the_paper_preset_is_algorithm_1():
    paper = SamplingPolicy.preset("paper")
    assert (paper.temperature, paper.agent_frame, paper.steps, paper.fast_jacobian) == (1.0, "observed", 100, False)
    assert paper.jacobian_snr == math.inf and paper.noisy_temperature is None and paper.solo_temperature is None


def test_an_override_changes_its_key_and_nothing_else():
    default = SamplingPolicy.preset("default")
    changed = default.with_overrides(["temperature=0.5"])
    assert changed.temperature == 0.5
    assert changed.model_dump() == {**default.model_dump(), "temperature": 0.5}
    assert default.with_overrides(["noisy_temperature=null"]).noisy_temperature is None
    assert default.with_overrides(["jacobian_snr=inf"]).jacobian_snr == math.inf


@pytest.mark.parametrize(
    "item,match",
    [("tempreature=1", "not a policy setting"), ("temperature=-1", "temperature"), ("steps", "key=value")],
)
def test_bad_overrides_are_one_line_errors(item, match):
    with pytest.raises(ParameterError, match=match) as info:
        SamplingPolicy.preset("default").with_overrides([item])
    assert "\n" not in str(info.value)


def test_a_checkpoint_carries_its_policy(tmp_path):
    (tmp_path / "sampling.toml").write_text(SamplingPolicy.preset("paper").to_toml())
    assert resolve_policy(None, tmp_path) == SamplingPolicy.preset("paper")
    assert resolve_policy(None, tmp_path / "elsewhere") == SamplingPolicy.preset("default")
    assert resolve_policy("fast", tmp_path) == SamplingPolicy.preset("fast")


@pytest.mark.parametrize("model", ["eth", "hotel", "univ", "zara1", "zara2", "all"])
def test_each_bundled_checkpoint_carries_the_default_policy(model):
    """The bundled models were tuned under ``default``: their ``sampling.toml`` must not drift from it."""
    folder = Path(gftd_core.__file__).parent / "checkpoints" / model
    assert resolve_policy(None, folder) == SamplingPolicy.preset("default")


def test_plan_applies_each_rule_to_its_windows():
    stats = WindowStats(
        noise_std=torch.tensor([0.01, 0.2, 0.06, 0.01]),
        agents=torch.tensor([3, 3, 3, 1]),
        observed=torch.tensor([1.0, 1.0, 0.5, 1.0]),
        alone=torch.tensor([False, False, False, True]),
    )
    choice = plan(SamplingPolicy.preset("default"), stats)
    assert choice.temperature.tolist() == [0.75, 1.0, 0.75, 1.0]
    assert choice.fitted.tolist() == [False, True, False, False]
    assert choice.curve.tolist() == [False, False, True, False]
    assert choice.exact.tolist() == [False, False, True, False]
    paper = plan(SamplingPolicy.preset("paper"), stats)
    assert paper.temperature is None and not paper.fitted.any() and not paper.curve.any() and paper.exact is None


def test_every_sampler_setting_a_predictor_uses_comes_from_its_policy(tiny_checkpoint):
    from gftd_core.host.sampler import SamplerOptions
    from gftd_core.predict.build import build_predictor
    from gftd_core.predict.predictor import POLICY_OPTIONS

    assert set(POLICY_OPTIONS) <= set(SamplingPolicy.model_fields)
    policy = SamplingPolicy.preset("default").with_overrides(["line_search=3", "corrections=7", "step_size=annealed"])
    options = build_predictor(str(tiny_checkpoint), "rec", policy=policy).sampler.options
    assert {k: getattr(options, k) for k in POLICY_OPTIONS} == {k: getattr(policy, k) for k in POLICY_OPTIONS}
    # An options field off the sampler's default overrides the policy (None: the line search off) ...
    off = build_predictor(str(tiny_checkpoint), "rec", policy=policy, options=SamplerOptions(line_search=None))
    assert off.sampler.options.line_search is None and off.policy.line_search is None
    # ... and SamplerOptions() leaves every setting to the policy.
    kept = build_predictor(str(tiny_checkpoint), "rec", policy=policy, options=SamplerOptions())
    assert kept.sampler.options.line_search == 3 and kept.sampler.options.corrections == 7


def test_the_presets_keep_the_bare_samplers_step_settings():
    from gftd_core.host.sampler import CORRECTIONS, LINE_SEARCH, SamplerOptions

    bare = SamplerOptions()
    for name in PRESETS:
        policy = SamplingPolicy.preset(name)
        assert (policy.line_search, policy.corrections) == (LINE_SEARCH, CORRECTIONS)
        assert (policy.step_size, policy.variance, policy.clip, policy.guide_last_step) == (
            bare.step_size, bare.variance, bare.clip, bare.guide_last_step,
        )  # fmt: skip
