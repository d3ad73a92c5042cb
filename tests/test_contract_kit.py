"""The contract kit catches each way a guidance term can break, and its synthetic context is sound."""

from __future__ import annotations

import pytest
import torch
from pydantic import BaseModel, ConfigDict

from gftd_core.host.guidance import StepContext, Term, TermParams
from gftd_core.host.joint import AgentResiduals, joint_energy
from gftd_core.host.registry import Component, Provider, Registrar, Registry
from gftd_core.testing import check_guidance_term, example_params, make_step_context


def _component(factory, params=TermParams, name="probe") -> Component:
    registry = Registry("guidance")
    Registrar(registry, Provider("probe", "in-process", "local"))(name, factory, params)
    return registry.get(name)


class Spread(Term):
    """L = (1/N_a) Σ_i ‖p_i(T) - p_i(H-1)‖²: a well-behaved term the broken ones below start from."""

    name = "spread"

    def per_agent(self, ctx: StepContext) -> torch.Tensor:
        world = ctx.world
        return ((world[:, :, -1] - world[:, :, ctx.problem.history_steps - 1]) ** 2).sum(-1)

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        mask = ctx.problem.agent_mask.float()
        return (self.per_agent(ctx) * mask).sum(-1) / mask.sum(-1)


class Loose(BaseModel):
    """Parameters that accept anything."""

    model_config = ConfigDict(extra="allow")
    weight: float = 1.0
    start: float = 1.0
    stop: float = 0.0


class NoWindow(BaseModel):
    """Parameters without the shared weight and window."""

    model_config = ConfigDict(extra="forbid")


class Undocumented(Spread):
    pass


class PerAgent(Spread):
    """Returns (B, N) instead of (B,)."""

    def raw_loss(self, ctx):
        return self.per_agent(ctx)


class Detached(Spread):
    """Loses the graph."""

    def raw_loss(self, ctx):
        return super().raw_loss(ctx).detach()


class NanGradient(Spread):
    """√(Σ x²) has a NaN gradient at zero (what safe norms guard against)."""

    def raw_loss(self, ctx):
        still = ctx.world[:, :, 1:] - ctx.world[:, :, 1:]
        return super().raw_loss(ctx) + (still**2).sum(-1).sqrt().sum((1, 2))


class Inactive(Spread):
    """Zero everywhere on the synthetic scene."""

    def raw_loss(self, ctx):
        return torch.relu(super().raw_loss(ctx) - 1e9)


class IgnoresWeight(Spread):
    """Forgets the weight."""

    def loss(self, ctx):
        return self.raw_loss(ctx)


class IgnoresWindow(Spread):
    """Active whatever the window."""

    def active(self, progress):
        return True


class BatchMean(Spread):
    """Couples rows through a mean over the batch."""

    def raw_loss(self, ctx):
        loss = super().raw_loss(ctx)
        return loss + loss.mean()


class BatchStatistic(Spread):
    """Couples rows through a detached batch statistic (invisible to the Jacobian)."""

    def raw_loss(self, ctx):
        loss = super().raw_loss(ctx)
        return loss * ctx.problem.history.detach().abs().mean()


class Unmasked(Spread):
    """Counts padded agents."""

    def raw_loss(self, ctx):
        return self.per_agent(ctx).mean(-1)


class MissingFrames(Spread):
    """Reads history frames that were never observed."""

    def raw_loss(self, ctx):
        prob = ctx.problem
        residual = (prob.history - ctx.world[:, :, : prob.history_steps]) * prob.agent_mask[..., None, None]
        return (residual**2).sum((1, 2, 3))


class EndAtStart(Spread):
    """An energy that gives agent residuals: each agent's final position pulled to its current one."""

    step_rule = "energy"

    def agent_residuals(self, ctx):
        world, prob = ctx.world, ctx.problem
        offset = world[:, :, -1] - world[:, :, prob.history_steps - 1].detach()
        rows = torch.eye(world.shape[2])[-1:].expand(2, -1)
        axes = torch.eye(2).expand(*offset.shape[:2], 2, 2)
        return AgentResiduals(offset, rows, axes, 0.1, prob.agent_mask[..., None].expand_as(offset))

    def raw_loss(self, ctx):
        return joint_energy([(self.agent_residuals(ctx), 1.0)], ctx)


class JoinsDifferently(EndAtStart):
    """Its loss is not the energy of the residuals it gives."""

    def raw_loss(self, ctx):
        return Spread.raw_loss(self, ctx)


class MisshapenResiduals(EndAtStart):
    """Gives one direction per agent instead of one per residual."""

    def agent_residuals(self, ctx):
        good = super().agent_residuals(ctx)
        return AgentResiduals(good.value, good.rows, good.direction[:, :, 0], 0.1, good.mask)

    def raw_loss(self, ctx):
        return joint_energy([(EndAtStart.agent_residuals(self, ctx), 1.0)], ctx)


BROKEN = [
    (Spread, Loose, "strict_parameters"),
    (Spread, NoWindow, "strict_parameters"),
    (Undocumented, TermParams, "documented"),
    (PerAgent, TermParams, "finite_per_row_loss"),
    (Detached, TermParams, "finite_per_row_loss"),
    (NanGradient, TermParams, "finite_per_row_loss"),
    (Inactive, TermParams, "finite_per_row_loss"),
    (IgnoresWeight, TermParams, "weight_and_window"),
    (IgnoresWindow, TermParams, "weight_and_window"),
    (BatchMean, TermParams, "independent_rows"),
    (BatchStatistic, TermParams, "independent_rows"),
    (Unmasked, TermParams, "padding_ignored"),
    (MissingFrames, TermParams, "padding_ignored"),
    (JoinsDifferently, TermParams, "joins_as_alone"),
    (MisshapenResiduals, TermParams, "joins_as_alone"),
]


def test_a_well_behaved_term_passes():
    check_guidance_term(_component(Spread))


def test_a_term_that_gives_agent_residuals_passes():
    check_guidance_term(_component(EndAtStart))


@pytest.mark.parametrize("factory,params,check", BROKEN, ids=[b[0].__name__ + "-" + b[2] for b in BROKEN])
def test_each_broken_term_fails_the_right_check(factory, params, check):
    with pytest.raises(AssertionError, match=rf"guidance 'probe' from in-process local .*\({check}\)"):
        check_guidance_term(_component(factory, params))


class NoWindowArguments(Spread):
    """Forgets to accept weight, start and stop."""

    def __init__(self) -> None:
        super().__init__()


def test_parameters_that_do_not_validate_or_build_are_reported():
    with pytest.raises(AssertionError, match=r"\(strict_parameters\): cannot be built from parameters"):
        check_guidance_term(_component(Spread), {"weight": -1})
    with pytest.raises(AssertionError, match="cannot be built .*unexpected keyword argument 'weight'"):
        check_guidance_term(_component(NoWindowArguments))
    with pytest.raises(TypeError, match="needs a registered component"):
        check_guidance_term(Spread)


def test_example_params_come_from_the_model_config():
    class WithExample(TermParams):
        """Parameters with an example."""

        model_config = ConfigDict(json_schema_extra={"examples": [{"weight": 3.0}]})

    assert example_params(_component(Spread, WithExample)) == {"weight": 3.0}
    assert example_params(_component(Spread)) == {}


def test_synthetic_context_shapes_masks_and_gradient_path():
    ctx = make_step_context(windows=2, samples=3, agents=4, seed=0)
    assert ctx.world.shape == (6, 4, 20, 2) and ctx.x0.shape == ctx.z_t.shape == (6, 4, 6)
    prob = ctx.problem
    assert prob.history.shape == (6, 4, 8, 2) and prob.goals.shape == (6, 4, 2)
    assert (~prob.agent_mask).any() and (~prob.history_mask[prob.agent_mask]).any()
    assert not (prob.history_mask & ~prob.agent_mask.unsqueeze(-1)).any()
    assert torch.equal(prob.history[~prob.history_mask], torch.zeros_like(prob.history[~prob.history_mask]))
    # rows of one window share the observation, as after Problem.expand
    assert torch.equal(prob.history[0], prob.history[2]) and not torch.equal(prob.history[0], prob.history[3])
    (grad,) = torch.autograd.grad(ctx.world.sum(), ctx.z_t)
    assert grad.abs().sum() > 0
    # the decoded current frame sits near the agent's origin: the world is in metres, not latent units
    current = ctx.world[:, :, 7][prob.agent_mask]
    assert (current - prob.extras["origin"][prob.agent_mask]).norm(dim=-1).max() < 3


def test_synthetic_context_is_reproducible_and_seeded():
    a, b, c = make_step_context(seed=3), make_step_context(seed=3), make_step_context(seed=4)
    assert torch.equal(a.world, b.world) and not torch.equal(a.world, c.world)
    with pytest.raises(ValueError, match="at least 2 agents"):
        make_step_context(agents=1)
