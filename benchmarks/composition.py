"""Guidance that composes: goals, repeller, keep-out and speed terms at their defaults (issue 19).

On val windows of all five splits, each *scenario* is a goal setup, a guidance string and an
optional corruption of the observed history, sampled with the split's bundled model at the
predictor's defaults; the baseline is the same history term without the goal (``rec``, or ``gauss``
for noisy histories) on the same windows, corruptions and seeds. Goal setups, from the ground truth:

- ``true``: every agent's goal is its true final position (paper Table II);
- ``side``: every agent's goal is its true final position moved 1 m sideways (perpendicular to
  its true displacement), something the data did not do;
- ``one``: the same sideways goal for the first agent of the window only (the others are free);
- ``far``: the first agent's goal 30 m ahead along its observed heading (unreachable in 4.8 s).

Per scenario: the goal agents' mean final distance to their goals; the history fit (mean distance
of the samples' observed frames to the observation); minJADE of the agents without a goal against
the ground truth; the collision rate (``col_mean``), and how much of it the goal agents' own collisions
are (``col_goal``, against ``col_free`` among the others); the 95th percentiles of speed and acceleration
over the samples' futures (the data's own beside them); for the ``one`` setup, the share of the first
agent's samples that enter a disc half-way along its straight path to the goal (the ``keepout``
scenario's obstacle); time per window.
Results go to
``benchmarks/results/<name>.json``; ``benchmarks/report.py`` puts them in BENCHMARKS.md.

    python benchmarks/composition.py --limit 10 --steps 50 --name composition_val_50
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import _record
import numpy as np
import torch
from paper import subset

from gftd_core.data.batching import Batch, collate
from gftd_core.data.root import SPLITS
from gftd_core.data.windows import OBS_LEN
from gftd_core.eval.metrics import colliding_agents, colliding_share, collision_rates
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import CORRECTIONS, LINE_SEARCH, SamplerOptions
from gftd_core.host.spec import build_corruptions, build_guidance, parse_spec
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.build import build_predictor
from gftd_core.predict.policy import SamplingPolicy

SIDEWAYS = 1.0
FAR = 30.0
OBSTACLE_SIZE = (0.2, 0.1, 0.5)
"""The obstacle's radius: this fraction of the straight path, clipped to [0.1, 0.5] m (so that it never
covers the agent's current position or its goal, whatever the path's length)."""


@dataclass(frozen=True)
class Scenario:
    """Goal setup, guidance, corruption, and the baseline scenario it is compared with.

    A baseline's guidance has no goal term: its goals only score how far it ends from them."""

    goals: str
    guidance: str
    corruption: str | None = None
    baseline: str = "rec"
    keepout: bool = False


SCENARIOS: dict[str, Scenario] = {
    "rec": Scenario("one", "rec"),  # the baseline, scored against the "one" goals it does not see
    "goal_true": Scenario("true", "rec,goal"),
    "goal_side": Scenario("side", "rec,goal"),
    "goal_one": Scenario("one", "rec,goal"),
    "goal_far": Scenario("far", "rec,goal"),
    "rep_goal": Scenario("one", "rec,rep,goal"),
    "keepout_goal": Scenario("one", "rec,goal,keepout", keepout=True),
    "speed_goal": Scenario("one", "rec,goal,speed"),
    "missing": Scenario("one", "rec", "missing:ratio=0.5", baseline="missing"),
    "missing_goal": Scenario("one", "rec,goal", "missing:ratio=0.5", baseline="missing"),
    "noisy": Scenario("one", "gauss", "noise:sigma=0.1", baseline="noisy"),
    "noisy_goal": Scenario("one", "gauss,goal", "noise:sigma=0.1", baseline="noisy"),
}


def _unit(v: torch.Tensor) -> torch.Tensor:
    """Unit vectors along the last axis (the x axis where ``v`` is below 1 cm)."""
    norm = v.norm(dim=-1, keepdim=True)
    fallback = torch.zeros_like(v)
    fallback[..., 0] = 1.0
    return torch.where(norm > 0.01, v / norm.clamp_min(1e-9), fallback)


def make_goals(setup: str, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """Goals ``(1, N, 2)`` and goal mask ``(1, N)`` of a one-window batch for a goal setup."""
    world, mask = batch.world, batch.agent_mask
    current, final = world[:, :, OBS_LEN - 1], world[:, :, -1]
    along = _unit(final - current)
    side = final + SIDEWAYS * torch.stack([-along[..., 1], along[..., 0]], -1)
    goal_mask = mask.clone()
    if setup != "true" and setup != "side":
        goal_mask = mask & (torch.arange(mask.shape[1]) == 0)
    if setup == "true":
        return final, goal_mask
    if setup == "far":
        heading = torch.stack([batch.angle.cos(), batch.angle.sin()], -1)
        return current + FAR * heading, goal_mask
    return side, goal_mask


def obstacle(batch: Batch, goals: torch.Tensor) -> dict:
    """A disc half-way along the first agent's straight path from its current position to its goal."""
    start = batch.world[0, 0, OBS_LEN - 1]
    centre = (start + goals[0, 0]) / 2
    fraction, low, high = OBSTACLE_SIZE
    radius = min(max(fraction * float((goals[0, 0] - start).norm()), low), high)
    return {"center": [float(centre[0]), float(centre[1])], "radius": radius}


def percentile95(paths: torch.Tensor, dt: float) -> tuple[float, float]:
    """95th percentiles of speed and acceleration over all trajectories ``(..., 13, 2)`` of the futures."""
    vel = torch.diff(paths, dim=-2) / dt
    acc = torch.diff(vel, dim=-2) / dt
    speed, accel = vel.norm(dim=-1).flatten(), acc.norm(dim=-1).flatten()
    return float(torch.quantile(speed, 0.95)), float(torch.quantile(accel, 0.95))


def goal_implied_collisions(batch: Batch, goals: torch.Tensor, goal_mask: torch.Tensor) -> float:
    """The collision rate of the ground truth with each goal agent's future shifted onto its goal.

    The shift grows linearly over the future (zero at the current frame, the whole goal offset at the
    last): what the data would have done had the agent walked to the goal. A goal next to another
    agent's path asks for collisions, whatever the sampler does.
    """
    world = batch.world.clone()
    ramp = torch.linspace(0, 1, world.shape[2] - OBS_LEN + 1, dtype=world.dtype)[1:, None]
    offset = (goals - world[:, :, -1]) * goal_mask[..., None]
    world[:, :, OBS_LEN:] += ramp * offset[:, :, None]
    return float(collision_rates(world[:, None, :, OBS_LEN:], batch.agent_mask).mean())


def goal_agent_collisions(world: torch.Tensor, hits: torch.Tensor, batch: Batch, goal_mask: torch.Tensor) -> dict:
    """Who the collisions of one window's samples ``(1, K, N, 20, 2)`` involve, from their colliding agents
    ``hits`` ``(1, K, N)``: ``col_goal``, the share of the goal agents' sampled futures that collide with anyone;
    ``col_free``, the collision rate of the other agents among themselves (a goal agent walking into another
    shows in the first only)."""
    future = world[:, :, :, OBS_LEN:]
    scores = {"col_goal": float(hits[0][:, goal_mask[0]].float().mean())}
    free = batch.agent_mask & ~goal_mask
    if int(free.sum()) > 1:
        scores["col_free"] = float(collision_rates(future, free).mean())
    return scores


def window_scores(world: torch.Tensor, batch: Batch, goals, goal_mask, obstacles) -> dict[str, float]:
    """Scores of one window's samples ``(1, K, N, 20, 2)``."""
    mask = batch.agent_mask[0]
    samples = world[0][:, mask]  # (K, n, 20, 2)
    gt = batch.world[0][mask]
    hist_mask = batch.history_mask[0][mask]
    fit = (samples[:, :, :OBS_LEN] - batch.history[0][mask]).norm(dim=-1)
    scores = {"hist_fit": float(fit[:, hist_mask].mean())}
    hits = colliding_agents(world[:, :, :, OBS_LEN:], batch.agent_mask)  # (1, K, N), read again below
    scores["col"] = float(colliding_share(hits, batch.agent_mask).mean())
    future = samples[:, :, OBS_LEN - 1 :]
    dt = 0.4
    scores["speed_p95"], scores["acc_p95"] = percentile95(future, dt)
    scores["data_speed_p95"], scores["data_acc_p95"] = percentile95(gt[:, OBS_LEN - 1 :], dt)
    if goal_mask is not None:
        scores["goal_implied_col"] = goal_implied_collisions(batch, goals, goal_mask)
        gm = goal_mask[0][mask]
        final = (samples[:, gm, -1] - goals[0][mask][gm]).norm(dim=-1)
        scores["goal_dist"] = float(final.mean())
        travelled = (samples[:, gm, -1] - samples[:, gm, OBS_LEN - 1]).norm(dim=-1)
        scores["goal_travel"] = float(travelled.mean())
        scores.update(goal_agent_collisions(world, hits, batch, goal_mask))
        others = ~gm
        if bool(others.any()):
            err = (samples[:, others, OBS_LEN:] - gt[others, OBS_LEN:]).norm(dim=-1).mean((1, 2))
            scores["others_minjade"] = float(err.min())
    if obstacles is not None:
        centre = torch.tensor(obstacles["center"])
        inside = (samples[:, 0, OBS_LEN:] - centre).norm(dim=-1) < obstacles["radius"]
        scores["obstacle_hit"] = float(inside.any(-1).float().mean())
    return scores


def run_scenario(name: str, scenario: Scenario, split: str, windows: list, args, regs) -> dict:
    model, _ = load_model(args.checkpoint.format(split=split), regs)
    corruption = build_corruptions(scenario.corruption, regs) or None
    options = SamplerOptions(line_search=args.line_search, corrections=args.corrections)
    policy = SamplingPolicy.preset("default").with_overrides(args.set)
    per_window: list[dict[str, float]] = []
    start = time.perf_counter()
    for index, window in enumerate(windows):
        batch = collate([window], corruption, seeds=[args.seed * 100003 + index] if corruption else None)
        goals, goal_mask = make_goals(scenario.goals, batch)
        obstacles = obstacle(batch, goals) if scenario.goals == "one" else None  # scored for every "one" scenario
        spec = scenario.guidance.replace("keepout", "").strip(",") if scenario.keepout else scenario.guidance
        terms, ops = build_guidance(with_params(spec, args.term_params), regs)
        if scenario.keepout:
            terms.append(regs.guidance.create("keepout", obstacles=[obstacles], **keepout_params(args.term_params)))
        predictor = build_predictor(model, terms, conditioners=ops, steps=args.steps, options=options, policy=policy)
        generator = torch.Generator().manual_seed(args.seed * 100003 + index)
        world, _ = predictor.sample(batch, args.samples, generator, goals, goal_mask)
        if not bool(torch.isfinite(world).all()):
            raise SystemExit(f"{name} / {split} window {index}: non-finite samples")
        per_window.append(window_scores(world, batch, goals, goal_mask, obstacles))
    seconds = time.perf_counter() - start
    keys = sorted({k for s in per_window for k in s})
    means = {k: float(np.mean([s[k] for s in per_window if k in s])) for k in keys}
    return {"scenario": name, "split": split, "guidance": scenario.guidance, "goals": scenario.goals,
            "corruption": scenario.corruption, "baseline": scenario.baseline, "windows": len(windows),
            "seconds_per_window": seconds / len(windows), "metrics": means}  # fmt: skip


def with_params(spec: str, extra: list[str]) -> str:
    """``spec`` with each ``NAME:k=v`` of ``extra`` appended to its entries named NAME."""
    entries = spec.split(",")
    for item in extra:
        name, _, params = item.partition(":")
        entries = [f"{e}:{params}" if e.split(":")[0] == name else e for e in entries]
    return ",".join(entries)


def keepout_params(extra: list[str]) -> dict:
    """The ``keepout:k=v`` parameters of ``extra`` (the keep-out term is built here, not from a spec)."""
    return dict(parse_spec(with_params("keepout", extra))[0][1])


def _line_search(text: str) -> float | None:
    return None if text == "off" else float(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splits", default=",".join(SPLITS))
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--limit", type=int, default=10, help="val windows per split")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the predictor's)")
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--checkpoint", default="{split}", help="model per split ({split} is replaced)")
    parser.add_argument("--name", default="composition_val")
    parser.add_argument("--line-search", type=_line_search, default=LINE_SEARCH, help="largest step multiple, or off")
    parser.add_argument("--corrections", type=int, default=CORRECTIONS, help="least guidance corrections a run makes")
    parser.add_argument("--set", nargs="*", default=[], help="default policy overrides key=value, as gftd sample --set")
    parser.add_argument(
        "--term-params", nargs="*", default=[], help="NAME:k=v appended to every entry NAME, e.g. goal:tolerance=0.05"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    rows = []
    for split in args.splits.split(","):
        source = regs.dataset.create("eth_ucy", root=_record.data_root(), split=split)
        windows = subset(list(source.windows("val")), args.limit, args.seed)
        for name in args.scenarios.split(","):
            row = run_scenario(name, SCENARIOS[name], split, windows, args, regs)
            rows.append(row)
            shown = ", ".join(f"{k} {v:.3f}" for k, v in row["metrics"].items() if not k.startswith("data"))
            print(f"{split:6s} {name:13s} {shown}  ({row['seconds_per_window']:.2f} s/window)", flush=True)
    out = _record.RESULTS / f"{args.name}.json"
    header = {**_record.header(), "steps": args.steps, "term_params": args.term_params, "line_search": args.line_search,
              "corrections": args.corrections, "set": args.set}  # fmt: skip
    out.write_text(json.dumps({**header, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
