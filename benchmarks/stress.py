"""Stress suite (issue 22): val windows transformed the way other sites' recordings differ from ETH/UCY.

    python benchmarks/stress.py --models eth hotel univ zara1 zara2 all --windows 60 --name stress

Cases, each built from the same ``--windows`` val windows of a model's own split (spread evenly over
the part, not the first N):

* ``plain``: the windows as they are;
* ``far30`` / ``far60``: two windows in one scene, the second moved so its centroid lies 30 / 60 m
  from the first's (each window scored on its own agents);
* ``standing_near`` / ``standing_far``: a standing agent (1 cm jitter) added 3 m / 60 m from the
  window's centroid (scored on the original agents; its predicted motion is reported apart);
* ``rotated``: the whole scene rotated by a random angle about the world origin and moved by
  kilometres;
* ``fps2``: the history as a 2 fps recording interpolated to 2.5 fps (the future untouched);
* ``fast``: every walker 1.5 x faster along the same path.

Per case: minJADE / minJFDE (K = 20, joint over each original window's agents) of the model and of
constant velocity, the gain over constant velocity, and the ratio to ``plain``. ``--radius R``
samples with an interaction radius of R metres in place of the checkpoint's (to choose one on val);
``--checkpoint runs/{model}_x/best`` scores other checkpoints on each model's val windows.
Writes ``benchmarks/results/<name>.json`` and ``.md``; never reads a test part.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import _record
import numpy as np
import torch

from gftd_core.data.batching import collate
from gftd_core.data.windows import CURRENT, OBS_LEN, Window
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import resolve
from gftd_core.predict.baselines import ConstantVelocity
from gftd_core.predict.build import build_predictor
from gftd_core.predict.policy import resolve_policy

SAMPLES = 20
TARGET_GAIN = 0.15
"""Every model beats constant velocity by at least this fraction of minJADE on every case."""
TARGET_KEEP = 0.05
"""On the invariance cases a model stays within this fraction of its own ``plain`` minJADE."""
INVARIANT = ("far30", "far60", "standing_far", "rotated")
STANDING_JITTER = 0.01
FRAME_S = 0.4

Case = Callable[[list[Window], np.random.Generator], list[tuple[Window, list[np.ndarray], np.ndarray]]]
"""windows, rng -> [(scene window, groups of agent rows scored apart, rows of added standing agents)]."""


def _window(traj: np.ndarray, like: Window) -> Window:
    return Window(like.scene, like.frame, np.arange(traj.shape[0]), traj.astype(np.float64), like.frames)


def _alone(windows: list[Window], transform: Callable[[np.ndarray], np.ndarray]) -> list:
    return [(_window(transform(w.traj), w), [np.arange(w.n_agents)], np.zeros(0, int)) for w in windows]


def _unit(rng: np.random.Generator) -> np.ndarray:
    angle = rng.uniform(0, 2 * math.pi)
    return np.array([math.cos(angle), math.sin(angle)])


def far(distance: float) -> Case:
    def case(windows: list[Window], rng: np.random.Generator) -> list:
        out = []
        for j, first in enumerate(windows):
            second = windows[(j + 1) % len(windows)]
            c1, c2 = first.traj[:, CURRENT].mean(0), second.traj[:, CURRENT].mean(0)
            moved = second.traj - c2 + c1 + distance * _unit(rng)
            traj = np.concatenate([first.traj, moved])
            groups = [np.arange(first.n_agents), first.n_agents + np.arange(second.n_agents)]
            out.append((_window(traj, first), groups, np.zeros(0, int)))
        return out

    return case


def standing(distance: float) -> Case:
    def case(windows: list[Window], rng: np.random.Generator) -> list:
        out = []
        for w in windows:
            spot = w.traj[:, CURRENT].mean(0) + distance * _unit(rng)
            still = spot + rng.normal(0.0, STANDING_JITTER, size=(1, w.traj.shape[1], 2))
            traj = np.concatenate([w.traj, still])
            out.append((_window(traj, w), [np.arange(w.n_agents)], np.array([w.n_agents])))
        return out

    return case


def rotated(windows: list[Window], rng: np.random.Generator) -> list:
    out = []
    for w in windows:
        a = rng.uniform(0, 2 * math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        shift = rng.uniform(1000.0, 5000.0, size=2) * rng.choice([-1.0, 1.0], size=2)
        out.extend(_alone([w], lambda t, r=rot, s=shift: t @ r.T + s))
    return out


def fps2(windows: list[Window], rng: np.random.Generator) -> list:
    """History seen at 2 fps (samples every 0.5 s ending at the current frame), interpolated back to 0.4 s."""
    grid = np.arange(OBS_LEN) * FRAME_S
    coarse = grid[-1] - np.arange(0.0, grid[-1] + 0.5, 0.5)[::-1]

    def transform(traj: np.ndarray) -> np.ndarray:
        out = traj.copy()
        for i in range(traj.shape[0]):
            for k in range(2):
                seen = np.interp(coarse, grid, traj[i, :OBS_LEN, k], left=np.nan)
                early = np.isnan(seen)  # before the first frame: the first step's velocity, backwards
                seen[early] = traj[i, 0, k] + (traj[i, 1, k] - traj[i, 0, k]) * coarse[early] / FRAME_S
                out[i, :OBS_LEN, k] = np.interp(grid, coarse, seen)
        return out

    return _alone(windows, transform)


def fast(windows: list[Window], rng: np.random.Generator) -> list:
    return _alone(windows, lambda t: t[:, CURRENT : CURRENT + 1] + 1.5 * (t - t[:, CURRENT : CURRENT + 1]))


CASES: dict[str, Case] = {
    "plain": lambda windows, rng: _alone(windows, lambda t: t),
    "far30": far(30.0),
    "far60": far(60.0),
    "standing_near": standing(3.0),
    "standing_far": standing(60.0),
    "rotated": rotated,
    "fps2": fps2,
    "fast": fast,
}


def score(predictor, scenes: list, seed: int) -> dict[str, float]:
    """minJADE / minJFDE per original window (mean over windows) and the standing agents' predicted motion."""
    jade, jfde, motion = [], [], []
    for index, (window, groups, still) in enumerate(scenes):
        batch = collate([window])
        pred = predictor.predict(batch, SAMPLES, torch.Generator().manual_seed(seed + index))[0].double().numpy()
        truth = window.traj[None, :, OBS_LEN:]
        err = np.linalg.norm(pred - truth, axis=-1)  # (K, N, 12)
        for rows in groups:
            jade.append(err[:, rows].mean(axis=(1, 2)).min())
            jfde.append(err[:, rows, -1].mean(axis=1).min())
        for row in still:
            motion.append(float(np.linalg.norm(pred[:, row, -1] - window.traj[row, CURRENT], axis=-1).mean()))
    return {
        "min_jade": float(np.mean(jade)),
        "min_jfde": float(np.mean(jfde)),
        **({"standing_motion": float(np.mean(motion))} if motion else {}),
    }


def evenly(windows: list[Window], count: int) -> list[Window]:
    if count >= len(windows):
        return list(windows)
    return [windows[i] for i in np.linspace(0, len(windows) - 1, count).round().astype(int)]


def model_row(model: str, args: argparse.Namespace, regs) -> dict:
    source = regs.dataset.create("eth_ucy", root=_record.data_root(), split=model)
    windows = evenly([w for w in source.windows("val") if w.n_agents >= 1], args.windows)
    checkpoint = args.checkpoint.format(model=model)
    policy = resolve_policy(args.policy, resolve(checkpoint)).with_overrides(args.set)
    guidance = policy.guidance if args.guidance is None else args.guidance
    predictor = build_predictor(checkpoint, guidance, registries=regs, policy=policy)
    if args.radius is not None:
        denoiser = predictor.model.denoiser
        denoiser.params = denoiser.params.model_copy(update={"radius": None if args.radius <= 0 else args.radius})
    cases = {}
    for name in args.cases:
        start = time.perf_counter()
        scenes = CASES[name](windows, np.random.default_rng(args.seed))
        ours, cv = score(predictor, scenes, args.seed), score(ConstantVelocity(), scenes, args.seed)
        cases[name] = {"gftd": ours, "cv": cv, "seconds": round(time.perf_counter() - start, 1)}
        print(f"{model:6s} {name:14s} gftd {ours['min_jade']:.3f}  cv {cv['min_jade']:.3f}", flush=True)
    return {"windows": len(windows), "radius": predictor.model.denoiser.params.radius, "cases": cases}


def judge(row: dict) -> dict[str, bool]:
    plain = row["cases"].get("plain", {}).get("gftd", {}).get("min_jade")
    verdict = {}
    for name, case in row["cases"].items():
        gain = 1 - case["gftd"]["min_jade"] / case["cv"]["min_jade"]
        ok = gain >= TARGET_GAIN
        if name in INVARIANT and plain is not None:
            ok = ok and case["gftd"]["min_jade"] <= (1 + TARGET_KEEP) * plain
        verdict[name] = ok
    return verdict


def markdown(record: dict) -> str:
    lines = [
        "# Stress suite",
        "",
        f"Stress suite (`{record['command']}`, commit {record['commit']}, {record['date']}): "
        f"minJADE / minJFDE in m, K = {SAMPLES}, {record['guidance'] or 'the policy'}'s guidance; "
        f"target: ≥ {TARGET_GAIN:.0%} better than constant velocity on every case, within "
        f"{TARGET_KEEP:.0%} of `plain` on {', '.join(INVARIANT)}.",
        "",
        "| model | case | gftd | constant velocity | gain over CV | × plain | standing agent's motion (m) | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for model, row in record["models"].items():
        plain = row["cases"].get("plain", {}).get("gftd", {}).get("min_jade")
        verdict = judge(row)
        for name, case in row["cases"].items():
            g, c = case["gftd"], case["cv"]
            ratio = f"{g['min_jade'] / plain:.3f}" if plain else "-"
            motion = f"{g['standing_motion']:.2f} (CV {c['standing_motion']:.2f})" if "standing_motion" in g else ""
            lines.append(
                f"| `{model}` (r = {row['radius']}) | {name} | {g['min_jade']:.3f} / {g['min_jfde']:.3f} | "
                f"{c['min_jade']:.3f} / {c['min_jfde']:.3f} | {1 - g['min_jade'] / c['min_jade']:+.0%} | {ratio} | "
                f"{motion} | {'met' if verdict[name] else 'missed'} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["eth", "hotel", "univ", "zara1", "zara2", "all"])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--windows", type=int, default=60)
    parser.add_argument("--guidance", default=None, help="guidance spec (default: the policy's)")
    parser.add_argument("--policy", default=None)
    parser.add_argument("--set", nargs="*", default=[], help="policy overrides key=value, as gftd sample --set")
    parser.add_argument("--radius", type=float, default=None, help="interaction radius override (0: dense)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", default="{model}", help="checkpoint name or folder ({model}: the split)")
    parser.add_argument("--name", default="stress")
    args = parser.parse_args()
    torch.set_num_threads(1)
    regs = load_registries()
    record = {**_record.header(), "guidance": args.guidance, "policy": args.policy, "set": args.set, "models": {}}
    for model in args.models:
        record["models"][model] = model_row(model, args, regs)
        _record.write(args.name, record, markdown(record))
    print(markdown(record))


if __name__ == "__main__":
    main()
