"""Paper Fig. 3: goal-guided samples on real test scenes (each agent's goal = its true endpoint).

For each of ETH, ZARA1 and ZARA2 takes the test window of 3 to 6 agents that moves most over
its future, samples K = 20 joint futures with ``rec,goal`` guidance (the Table II
configuration) and plots them with :func:`gftd_core.predict.plotting.plot_scene` (the goal term
draws the goals); writes
``benchmarks/results/fig3_<scene>.png`` and ``fig3.md``.

    python benchmarks/fig3.py
"""

from __future__ import annotations

import _record
import numpy as np
import torch
from paper import CONDITIONS, OracleGoals

from gftd_core.data.batching import collate
from gftd_core.data.windows import OBS_LEN
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import build_guidance
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.plotting import PlotInput, plot_scene
from gftd_core.predict.predictor import DiffusionPredictor

SCENES = ("eth", "zara1", "zara2")


def busiest(windows: list) -> int:
    """Index of the window of 3-6 agents with the largest total future displacement."""
    moved = [
        np.linalg.norm(w.traj[:, -1] - w.traj[:, OBS_LEN - 1], axis=-1).sum() if 3 <= w.n_agents <= 6 else -1.0
        for w in windows
    ]
    return int(np.argmax(moved))


def main() -> None:
    regs = load_registries()
    guidance = CONDITIONS["goal"].guidance
    lines = [
        "# Fig. 3: goal-guided samples",
        "",
        f"`python benchmarks/fig3.py` at {_record.commit()}: K = 20 samples with `{guidance}` "
        "guidance, goals (stars, drawn by the goal term) at each agent's true final position; history solid "
        "ending in a triangle along the heading, samples faint (darker where they agree), ground truth dashed "
        "in the agent's colour.",
        "",
    ]
    for scene in SCENES:
        model, _ = load_model(scene, regs)
        terms, ops = build_guidance(guidance, regs)
        windows = regs.dataset.create("eth_ucy", root=_record.data_root(), split=scene).windows("test")
        window = windows[busiest(windows)]
        batch = collate([window])
        oracle = OracleGoals(DiffusionPredictor(model, terms, ops))
        future = oracle.predict(batch, 20, torch.Generator().manual_seed(0))[0].numpy()
        reach = np.linalg.norm(future[:, :, -1] - window.traj[None, :, -1], axis=-1).mean()
        goals = {int(a): tuple(window.traj[i, -1]) for i, a in enumerate(window.agent_ids)}
        name = f"fig3_{scene}.png"
        shown = PlotInput(
            window.traj[:, :OBS_LEN],
            np.ones((window.n_agents, OBS_LEN), dtype=bool),
            future,
            window.agent_ids,
            goals,
            window.traj[:, OBS_LEN:],
            title=f"{scene} test, frame {window.frame}: mean endpoint-to-goal distance {reach:.2f} m",
            guidance=[*terms, *ops],
        )
        plot_scene(_record.RESULTS / name, shown)
        lines += [f"![{scene}](benchmarks/results/{name})", ""]
        print(scene, window.frame, f"{reach:.3f} m", flush=True)
    (_record.RESULTS / "fig3.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
