"""Build BENCHMARKS.md and BENCHMARKS_APPENDIX.md from benchmarks/results/*.json (never edit them by hand).

python benchmarks/report.py            # writes ../BENCHMARKS.md and ../BENCHMARKS_APPENDIX.md

BENCHMARKS.md is what a user reads: the summary on its first screen, one table per paper table entry with the
current configuration's rows only, the protocol, the commands behind the shown rows and the composition study.
Everything else (superseded variants, the full command list, the evidence behind each choice, the val and
held-out sweeps, the studies' own pages) goes to the appendix.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

from composition import FAR
from paper import CONDITIONS
from stress import judge

from gftd_core.data.root import SPLITS
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import parse_spec
from gftd_core.predict.policy import SamplingPolicy
from gftd_guidance.terms import GoalParams

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "BENCHMARKS.md"
APPENDIX = ROOT / "BENCHMARKS_APPENDIX.md"
APPENDIX_LINK = f"[{APPENDIX.name}]({APPENDIX.name})"

PAPER = {  # the paper's Tables I-IV: minJADE / minJFDE, K = 20
    "pred": [(0.505, 0.873), (0.174, 0.297), (0.649, 1.305), (0.340, 0.667), (0.308, 0.620), (0.395, 0.752)],
    "repaint": [
        (0.514, 0.906),
        (0.191, 0.329),
        (0.607, 1.248),
        (0.327, 0.646),
        (0.288, 0.585),
        (0.385, 0.743),
    ],
    "goal": [(0.224, 0.064), (0.069, 0.033), (0.280, 0.394), (0.103, 0.035), (0.094, 0.032), (0.154, 0.112)],
    "goalpin": [(0.224, 0.064), (0.069, 0.033), (0.280, 0.394), (0.103, 0.035), (0.094, 0.032), (0.154, 0.112)],
    "noise0.05": [
        (0.567, 1.009),
        (0.198, 0.334),
        (0.703, 1.388),
        (0.388, 0.735),
        (0.341, 0.675),
        (0.439, 0.828),
    ],
    "noise0.15": [
        (0.636, 1.076),
        (0.283, 0.463),
        (0.872, 1.661),
        (0.633, 1.137),
        (0.469, 0.869),
        (0.579, 1.041),
    ],
    "missing0.25": [
        (0.524, 0.910),
        (0.174, 0.294),
        (0.662, 1.321),
        (0.341, 0.670),
        (0.314, 0.627),
        (0.403, 0.764),
    ],
    "missing0.5": [
        (0.511, 0.897),
        (0.176, 0.302),
        (0.676, 1.348),
        (0.347, 0.677),
        (0.321, 0.642),
        (0.406, 0.773),
    ],
    "missing0.75": [
        (0.519, 0.885),
        (0.193, 0.333),
        (0.735, 1.441),
        (0.357, 0.696),
        (0.346, 0.683),
        (0.430, 0.808),
    ],
}
OLD_FRAMES = "@curve-off@noisy0.075"
"""The label suffix of rows under the auto frame's previous thresholds (:func:`_frame_rule_label`)."""


KMEANS = "@select=kmeans:candidates=60"
"""The tag of rows that return K = 20 k-means means of 60 drawn samples (``paper.py --select``)."""

HEADLINE = [  # (paper table, condition labels, target minJADE / minJFDE from issue 7 or None)
    (
        "I",
        ["pred", f"pred{KMEANS}", "pred@gauss:weight=0.1", "pred@rec", f"pred@exact{OLD_FRAMES}@rec"],
        (0.385, 0.741),
    ),
    ("I", ["repaint", f"repaint{KMEANS}", f"repaint@exact{OLD_FRAMES}"], (0.380, 0.735)),
    ("II", ["goal", "goalpin", f"goalpin@T1@exact{OLD_FRAMES}"], (0.150, 0.100)),
    ("III", ["noise0.05", "noise0.05@rec", "noise0.05@T1@rec", f"noise0.05@T1@exact{OLD_FRAMES}@rec"], None),
    ("III", ["noise0.15", "noise0.15@rec", "noise0.15@T1@rec", f"noise0.15@T1@exact{OLD_FRAMES}@rec"], (0.560, 1.000)),
    ("IV", ["missing0.25", "missing0.25@rec", f"missing0.25@exact{OLD_FRAMES}@rec"], None),
    ("IV", ["missing0.5", "missing0.5@rec", f"missing0.5@exact{OLD_FRAMES}@rec"], None),
    ("IV", ["missing0.75", f"missing0.75{OLD_FRAMES}", f"missing0.75@exact{OLD_FRAMES}"], (0.420, 0.790)),
]
"""The rows that stand for each paper table entry in the summary, those with all five scenes: the current
defaults, the previous defaults (``@rec``: before ``gauss``; ``@T1``: before the temperature rules), and the
exact sampler's row (run under the previous frame rule), and rows summarising more samples by K (``KMEANS``)."""

LABELS = (
    "Row labels: the condition alone is the current defaults; `@T1` temperature 1 for every window (the "
    "noisy-history conditions' previous default); `@observed` the observed "
    "agent frame; `@exact` the exact sampler (Alg. 1: the exact Jacobian at every step down to SNR 1e-5, one "
    "temperature); `@J4@fullJ` the previous default (the exact Jacobian, ε held fixed from SNR 4); "
    f"`{OLD_FRAMES}` the auto frame's previous thresholds (no curve band, the line from 0.075 m); `@<guidance>` "
    "a guidance other than the condition's current one (`@rec`: from before `gauss` guided prediction and noisy "
    "histories); `@select=<selector>` K = 20 summaries of more drawn samples (`kmeans:candidates=60`: the means "
    "of 20 k-means clusters of 60 joint samples, not Alg. 1's samples). Each block "
    "lists the current row first, then constant velocity on the same input and the paper."
)

TITLES = {
    "I": "Table I: trajectory prediction",
    "II": "Table II: controllable generation (goal = true final position; `goal` the paper's soft attraction term, "
    "`goalpin` a hard projection whose final error is zero by construction)",
    "III": "Table III: noisy history",
    "IV": "Table IV: missing history",
}


EVIDENCE = """## How each setting was chosen

The evidence written down with each choice, as it stood when the choice was made (docs/choices.md holds the
current settings and their evidence; BENCHMARKS.md, "Protocol", states the rules and their known exceptions).
Models: the bundled checkpoints (`gftd_core/checkpoints/<split>/`, one per held-out scene, selected by val
ε-loss). Choices were made on `val` (table "Choices made on val" below) unless an entry says otherwise:

- `rec` weight 0.1: the lowest average val minJADE of 0.05 / 0.1 / 0.2; again at the current defaults
  (0.4118 / 0.4099 / 0.4218, `val_fast_rec_*` and `val_fast_jacobian_inf`, 60 windows a split).
- `repaint`: ridge δ = 0.5 m chosen on ETH-val windows (δ 0.02 → 0.5 lowered minJADE 0.35 → 0.18; the exact
  pseudo-inverse gave 40 m), with `rec` weight 0.05 (the configuration measured on val). `gauss` at weight 0.05
  in its place was even on val (100 windows a split: 0.3689 / 0.7498 against 0.3679 / 0.7445,
  `val_repaint_gauss`), so RePaint keeps `rec`.
- 50 sampling steps (respaced from the trained 100; the default): average val minJADE 0.414 at 50 steps
  against 0.413 at 100, 0.432 at 35 and 0.520 at 25 (`val_steps_*`, 60 windows a split). No guidance below
  SNR 1e-5 (the clamped first cosine step).
- Agent frames `auto`: each agent's origin and heading come from a line fit through its observed frames
  when a window's estimated history noise exceeds 0.1 m, from a quadratic fit (the `curve` frame) when it
  lies between 0.045 m and 0.1 m, else from the observed current position and heading. Both thresholds
  were chosen on val (`val_noisy_rule_*`, 40 windows a split, the same random streams), by the mean of the
  average minJADE on clean histories and at σ = 0.05, 0.1 and 0.15, fixed before the runs: 0.5000 for
  0.045 / 0.1 (clean 0.412, σ = 0.05 0.489, 0.1 0.533, 0.15 0.567), 0.5021 for 0.045 / 0.075, 0.5071 for
  the previous rule (no curve band, line from 0.075 m: 0.412 / 0.507 / 0.545 / 0.564) and 0.5163 for the
  line from 0.1 m without the band. Test rows rerun under the current thresholds: `pred`, `repaint`,
  `goalpin`, σ = 0.05 and 0.15, 25 and 50 % missing and Fig. 4 (`paper_test_band*`); the `@exact` rows still
  carry the previous rule's label. At 75 % missing every agent keeps 2 of 8 frames, fewer
  than the 4 the noise estimate needs, so no window reaches either threshold and the rows are the same under
  both rules (a partial rerun reproduced ETH, HOTEL and ZARA1 to the digit). Rows labelled
  `@curve-off@noisy0.075` ran under that previous rule;
  rows written before agent frames were an option (no `agent_frame` in their record) used the observed
  frame. Earlier evidence: the line fit lost at σ = 0.05 and won at σ = 0.1 and 0.15 (`val_frame_*`); the
  `curve` frame for every window scored 0.481 at σ = 0.05 against 0.498 observed, 0.515 line-fitted and
  0.505 `auto`, and 0.606 at σ = 0.15 against 0.560 for the line (`val_frame_curve_sweep`), and cost 7.7 %
  on clean histories (`val_frame_curve_clean`); a band from 0.035 m lost 1.5 % on clean val
  (`val_curve_band*`).
- Temperature 0.75 (every diffusion step's noise scaled by 0.75; the default): average val minJADE /
  minJFDE 0.409 / 0.832 against 0.427 / 0.861 at 1 and 0.435 / 0.91 at 0.5, and 0.416 / 0.841 for 1 below
  7 agents (`val_temperature*`, 60 windows a split). By agent count (`temperature_by_n.md`) it is even
  with 1 in small groups and better from 7 agents on. Rows labelled `@T1` ran at 1 (written before the
  option existed).
- Single-agent windows sample at temperature 1 (the default; `@solo-off` labels rows from before the rule),
  chosen on scenes held out of training, not on val: a split's val part is a later slice of the recordings
  it trains on, so it cannot show how a setting transfers to a new scene, which is what every test scene is.
  `benchmarks/holdout.py` retrained the ETH split's model (its bundled configuration, 100 epochs) without
  HOTEL (`eth-hotel`) or without ZARA 01-03 (`eth-zara`) and scored the held-out recordings (table "Choices
  made on held-out scenes"; the ETH split's test part was not scored, but `biwi_hotel` and `crowds_zara01` /
  `02` are the HOTEL, ZARA1 and ZARA2 splits' test recordings: BENCHMARKS.md, "Protocol"). Single-agent
  windows, 100 per scene (`holdout_*_temperature_fine`): minJADE 0.149 / 0.135 / 0.137 / 0.145 on HOTEL and
  0.263 / 0.251 / 0.231 / 0.255 on ZARA at 0.75 / 0.9 / 1 / 1.1; windows of 2 agents or more kept 0.75 (2-3 agents:
  0.161 against 0.179 at 1 on HOTEL, 0.366 against 0.381 on ZARA, `holdout_*_temperature`; 0.6 and 0.5 did
  not beat 0.75 from 2 agents on, `holdout_*_temperature_low`). With the
  rule, 200 held-out windows: pred 0.182 → 0.181 (HOTEL) and 0.379 → 0.369 (ZARA), RePaint 0.192 → 0.182
  and 0.348 → 0.345, goalpin 0.062 → 0.061 and 0.091 → 0.090, 75 % missing 0.180 → 0.179 and 0.387 →
  0.384 (`holdout_*_solo`). On val (200 windows a split, the same random streams) it is neutral: 0.3839 /
  0.7726 against 0.3830 / 0.7712 (`val200_solo` against `val200_fast_jacobian_inf`).
- 75 % missing history (Table IV) uses `rec:per_agent=true` (each agent's own history norm instead of one
  joint norm): val 0.430 / 0.854 against 0.449 / 0.873 for `rec` (`val_missing0.75_*`), and on crowded
  val windows (15+ agents) 0.599 against 0.696 (`val_crowd_*`). For prediction it lost on val (0.429 against
  0.409, `val_pred_per_agent`), so Table I keeps `rec`.
- Evaluation batches hold at most 64 padded agents (speed only; `eval_batch.md`); this changes which
  windows share a batch, hence the random streams, against rows run before it.
- Noisy history (Table III, Fig. 4) samples with the predictor's own temperature rules (the default: 1 for
  windows whose estimated noise exceeds 0.1 m and for single agents, else 0.75), no longer at 1 for every
  window: on val (100 windows a split, the same random streams; `val_noise_T_rule_B` against `_A`) minJADE /
  minJFDE at σ = 0.05 0.441 / 0.832 against 0.458 / 0.854 at 1, at σ = 0.1 0.500 / 0.880 against 0.506 /
  0.897, at σ = 0.15 0.545 / 0.937 against 0.545 / 0.936 (almost every window there is above 0.1 m), and
  RePaint at σ = 0.05 (Fig. 4) 0.450 / 0.839 against 0.454 / 0.844. Before, temperature 1 for every window
  had been chosen on σ = 0.15 val alone (0.557 / 0.984 against 0.568 / 1.006 at 0.75,
  `val_noise0.15_temperature*`, 40 windows a split) and applied to σ = 0.05 unmeasured; those rows are
  labelled `@T1`, and the `noise*@exact` rows without it ran at 0.75.
- Prediction (Table I), noisy history (Table III), 25 % missing (Table IV) and the GFTD curve of Fig. 4 use
  `gauss` (the Gaussian likelihood of the history with σ estimated per window, floor 0.02 m), not `rec`: at
  weight 0.05 for Table I, chosen on clean val (200 windows a split, `val200_clean_*`: average minJADE / minJFDE
  0.3914 / 0.7677, 0.3764 / 0.7564, 0.3816 / 0.7719 and 0.3840 / 0.7747 at 0.025 / 0.05 / 0.1 / 0.2, against
  0.3882 / 0.7797 for `rec`), and at 0.1 (the term's default) elsewhere. That weight was chosen at σ = 0.05
  (100 windows a split, `val_noise0.05_gauss*`, `val_noise_gauss_c`): average minJADE 0.618
  / 0.498 / 0.442 / 0.437 / 0.438 / 0.447 at 0.005 / 0.02 / 0.05 / 0.1 / 0.2 / 0.5, against 0.441 for `rec`
  (`val_noise_T_rule_B`). At 0.1 it also beat `rec` at σ = 0.1 (0.497 against 0.500) and 0.15 (0.538 against
  0.545). Before, `gauss` at weight 1 had scored about the constant-velocity baseline
  at σ = 0.15 (`val_noise0.15_gauss`), and rows labelled `@rec` ran with `rec`. With 25 % of the history
  frames missing it also won (100 windows a split: 0.378 / 0.756 against 0.383 / 0.763, `val_missing_*100`), so
  Table IV at 25 % uses it too. At 50 % missing it was 0.7 % lower on val (0.3894 / 0.7638 against 0.3922 /
  0.7706, `val_missing0.5_*100`; lower on ETH and HOTEL, higher on the other three), so Table IV at 50 % uses
  it too. RePaint, goals and 75 % missing keep `rec` (see their entries).
- Guidance differentiates through the denoiser at every step (J = inf, the default) by its fast,
  node-path Jacobian (the default: the GAT's per-edge hidden layer and its attention read-out held
  constant in the backward; the values are unchanged). Val, 200 windows a split, the same random streams
  (`val200_*`): minJADE / minJFDE 0.3830 / 0.7712, against 0.3838 / 0.7755 for the previous default (the
  exact Jacobian, ε held fixed from SNR 4), 0.3867 / 0.7789 for the fast Jacobian with ε fixed from SNR 4,
  and 0.3807 / 0.7710 for the exact sampler on all 100 trained steps (+0.6 %). Against the exact Jacobian
  at every step (60 or 40 windows): clean 0.4099 against 0.4122, RePaint 0.3985 against 0.3968, σ = 0.15
  0.5603 against 0.5576, 75 % missing 0.4284 against 0.4254 (`val_fast_jacobian_*`, `val_full_jacobian_*`).
  Rows labelled `@fullJ` took the exact Jacobian (`@J4@fullJ`: the previous default).
- Before that, with the exact Jacobian, ε held fixed from SNR 4 gave 0.4116 / 0.8347 against 0.4094 /
  0.8316 at every step (+0.5 %), 0.4138 / 0.8446 from SNR 1 and 0.4148 / 0.8547 from 0.25
  (`val_jacobian_*`, 60 windows a split).
- No guidance below SNR 0.01 (the default; the three noisiest of 50 steps): val 0.4128 / 0.8436 against
  0.4122 / 0.8428 at 1e-5 (`val_min_snr_0.01` against `val_noisy_temperature`). 40 steps lost 3.8 %
  (`val_steps_40_j4`: 0.4278).
- Windows whose history looks noisy (above the `auto` frame's line threshold: 0.075 m when this was chosen,
  now 0.1 m) sample at temperature 1 when none is given (the default): clean val 0.4122 / 0.8428 against
  0.4116 / 0.8347 without the rule
  (`val_noisy_temperature` against `val_jacobian_4`); σ = 0.15 val the same as temperature 1 for every
  window (`val_noise0.15_noisy_temperature`, `val_noise0.15_temperature1_j4`).
- Rows labelled `@exact` used the sampler from before these three options (the exact gradient at every step
  down to SNR 1e-5, one temperature for every window); `paper.py --exact` reproduces it. Against it, the
  defaults cost on val +0.55 % with RePaint (0.3992 against 0.3970, 60 windows), +1.0 % at σ = 0.15 (0.5630
  against 0.5572) and +2.3 % with 75 % missing (0.4348 against 0.4250; 0.4254 with the exact Jacobian and
  SNR floor 0.01, so the Jacobian approximation is the cause), 40 windows, `val_speed_options_*`; at 25 and
  50 % missing the Jacobian approximation costs 0.7 and 0.6 % (0.410 against 0.407, 0.410 against 0.407,
  `val_speed_options_missing*`). Across conditions the loss is concentrated on the UNIV val windows. Since
  then windows with missing history frames take the exact gradient by default: first below 40 % observed
  (`val_missing_exact_rule*`: 75 % missing back to 0.4254), now with any frame missing and the exact Jacobian
  at every step, whatever the other options, because the fast Jacobian lost 1.2 / 0.3 / 0.7 % at 25 / 50 /
  75 % missing (0.4117 / 0.4086 / 0.4284 against 0.4070 / 0.4073 / 0.4254, `val_fast_jacobian_missing`,
  `val_speed_options_missing_jinf`, `val_*_jacobian_inf_corrupt`). Rows of Table IV labelled by their
  condition alone ran with that rule (`val_missing_exact_rule_all` checks it on val).
- The ETH model (`gftd_core/checkpoints/eth`) was retrained with speed-scale augmentation (each training
  window scaled by a log-uniform factor in [0.667, 1.5]; `speed_scale` in its model card) under a rule
  fixed before any of its test numbers was seen: replace the bundled model if its ETH-val minJADE (200
  windows) is at most 1 % above the bundled one's, the lower of the candidates winning. Val: 0.3416 /
  0.6799 for [0.667, 1.5], 0.3425 / 0.6827 for [0.5, 2], 0.3417 / 0.6846 for the previous model
  (`val_eth_model_*`); `diag_test_eth_*.json` holds the candidates' ETH test rows (not used for any choice).
- It was retrained again, adding `speed_ramp` (each training window re-timed so that its speed changes at a
  constant rate, the last frame's by up to ±r), under the same rule and with both candidates (r = 0.2, 0.4)
  fixed before training. The idea came from the ETH test futures, so it is disclosed here: in the
  `along_track_*` diagnostic ETH's best samples overshoot along the heading by 0.58 m on average (0.54 m
  with the current model; -0.02 to 0.07 m on the other scenes) and the true final displacement is 17 %
  below the samples' mean (15 % now; within 7 % elsewhere): ETH walkers slow down. ETH-val (200
  windows, current defaults): 0.3389 / 0.6813 for r = 0.2, 0.3401 / 0.6791 for 0.4, 0.3407 / 0.6759 for the
  previous model (`val_eth_ramp*`), so r = 0.2 replaced it. Its ETH test `pred` row is 0.666 / 1.152
  against 0.675 / 1.175; r = 0.4 would have given 0.627 / 1.053 (`diag_test_eth_ramp*`, not used for the
  choice). Every ETH cell below comes from the current model (`paper_test_eth_model3*`, the rows' own
  settings).
- Goal (Table II): `rec,goal` at the defaults, the soft goal energy of docs/guidance.md, whose settings
  (tolerance 0.1 m, `max_speed` 3 m/s, line search up to 10 x) were chosen on val with
  `benchmarks/composition.py` (docs/choices.md). Its test row ran once, from commit 68ca1dc
  (`paper_test_goal_energy`); an earlier launch at 9213b10 was stopped after its ETH row (0.213 / 0.022)
  because the method was still changing on val, and nothing was chosen from it. The `goal@rec,goal:weight=0.1`
  rows are the previous term (an unsquared norm with a constant step); `goalpin` is a hard projection.
- Rows tagged `@select=kmeans:candidates=60` (Table I) draw 60 joint samples per window and score the means of
  20 k-means clusters of them (`gftd_core/predict/selection.py`; not the paper's Alg. 1, whose rows stay beside them).
  Chosen on val before any test row: 100 windows a split, the rows' other settings, average minJADE / minJFDE
  0.3652 / 0.7321 against 0.3818 / 0.7623 (`val_select_pred`), RePaint 0.3531 / 0.7190 against 0.3679 /
  0.7445 (`val_select_repaint`, `val_repaint_gauss`), lower on every split. 60 candidates: from one set of 100
  samples a window (60 windows a split, `selection_val.md`), the K samples score 0.4046 / 0.8177, kmeans on 40 /
  60 / 100 of them 0.3932 / 0.7961, 0.3875 / 0.7915 and 0.3887 / 0.7912, farthest-point selection 0.3953 /
  0.8009; 100 costs 1.7 x the time of 60 for nothing (a scratch run of this comparison, on the same windows and
  seeds, chose 60 before the test rows ran; the script reproduces it).
"""


def _pair(m: dict) -> str:
    return f"{m['min_jade']:.3f} / {m['min_jfde']:.3f}"


def _by_split(rows: list[dict], condition: str) -> dict[str, dict]:
    return {r["split"]: r for r in rows if r["condition"] == condition}


def _line(label: str, by_split: dict[str, dict], key: str) -> str:
    """One table line: ``label``, each scene's ``key`` metrics, the five-scene average."""
    cells = [_pair(by_split[s][key]) if s in by_split else "-" for s in SPLITS]
    average = _shown_average({s: r[key] for s, r in by_split.items()})
    return f"| {label} | " + " | ".join(cells) + f" | {average} |"


def _block(rows: list[dict], base: str, conditions: list[str]) -> list[str]:
    """The variants of one paper entry (``base``: the default first), then one constant-velocity line
    (the same input for every variant) and the paper's line."""
    variants = {c: _by_split(rows, c) for c in sorted(conditions, key=lambda c: (c != base, c))}
    lines = []
    for cond, by in variants.items():
        lines.append(_line(f"gftd `{next(iter(by.values()))['guidance']}` ({cond})", by, "metrics"))
    widest = max(variants.values(), key=len)
    corruption = next(iter(widest.values()))["corruption"] or "none"
    lines.append(_line(f"constant velocity (corruption: {corruption})", widest, "cv"))
    paper = PAPER.get(base)
    if paper:
        lines.append("| paper | " + " | ".join(f"{a:.3f} / {b:.3f}" for a, b in paper) + " |")
    return lines


def _average(by_split: dict[str, dict]) -> tuple[float, float] | None:
    """Plain mean over the five scenes of minJADE and minJFDE (the paper's Avg. column); None if a scene is missing."""
    if any(s not in by_split for s in SPLITS):
        return None
    return tuple(sum(by_split[s][k] for s in SPLITS) / len(SPLITS) for k in ("min_jade", "min_jfde"))


def _shown_average(by_split: dict[str, dict]) -> str:
    average = _average(by_split)
    return "-" if average is None else f"{average[0]:.3f} / {average[1]:.3f}"


def _within(ours: tuple[float, float], paper: tuple[float, float]) -> bool:
    """Within 5 % of the paper: minJADE and minJFDE both at most 1.05 x the paper's."""
    return ours[0] <= 1.05 * paper[0] and ours[1] <= 1.05 * paper[1]


def _meets(ours: tuple[float, float], target: tuple[float, float]) -> bool:
    return ours[0] <= target[0] and ours[1] <= target[1]


def headline_variants(rows: list[dict]) -> list[str]:
    """One line per paper table entry and headline variant (the summary before the current one): each variant's
    average against the paper's and the target."""
    out = [
        "## Headline variants against the paper (test averages)",
        "",
        "Each entry's current row, its previous defaults (`@rec`, `@T1`), the exact sampler of Alg. 1 (`@exact`)",
        "and for Table I the `kmeans` selector (`@select=...`: the means of 20 k-means clusters of 60 samples, beyond",
        "Alg. 1); within 5 % means minJADE and minJFDE both at most 1.05 x the paper's.",
        "",
        "| table | row | ours | paper | within 5 % | target | target met |",
        "|---|---|---|---|---|---|---|",
    ]
    for table, labels, target in HEADLINE:
        found = [(c, _average({s: r["metrics"] for s, r in _by_split(rows, c).items()})) for c in labels]
        for condition, ours in [(c, avg) for c, avg in found if avg is not None]:
            paper = PAPER[condition.split("@")[0]][-1]
            near = "yes" if _within(ours, paper) else "no"
            met = "-" if target is None else ("yes" if _meets(ours, target) else "no")
            goal = "-" if target is None else f"≤ {target[0]:.3f} / {target[1]:.3f}"
            out.append(
                f"| {table} | `{condition}` | {ours[0]:.3f} / {ours[1]:.3f} | {paper[0]:.3f} / {paper[1]:.3f} | "
                f"{near} | {goal} | {met} |"
            )
    return [*out, ""]


def _provenance(rows: list[dict]) -> str:
    """Where a set of test rows was run: samples, windows, dates, machines."""
    dates = sorted(r["_date"][:10] for r in rows)
    cores = sorted({r["_machine"]["cpu_count"] for r in rows})
    processors = sorted({r["_machine"]["processor"] for r in rows})
    torches = sorted({r["_machine"]["torch"] for r in rows})
    samples = sorted({r["_samples"] for r in rows})
    limits = sorted({r["_limit"] or 0 for r in rows})
    windows = "every test window" if limits == [0] else "window subsets " + ", ".join(f"{x or 'all'}" for x in limits)
    span = dates[0] if dates[0] == dates[-1] else f"{dates[0]} to {dates[-1]}"
    return (
        f"K = {' / '.join(map(str, samples))} joint samples, {windows}; written {span} on "
        f"{' / '.join(map(str, cores))}-core {' / '.join(processors)} machines, torch {', '.join(torches)}"
    )


def section(name: str, record: dict) -> list[str]:
    """Every merged test row, every variant (the appendix), and what each condition cost."""
    rows = record["rows"]
    out = [
        f"## {name}: part `{record['part']}`",
        "",
        f"{_provenance(rows)}. Steps: the model default unless a command sets `--steps`. The commands are listed "
        'in "Every command behind the test rows" below.',
        "",
        LABELS,
        "",
    ]
    for table, title in TITLES.items():
        conditions = sorted({r["condition"] for r in rows if r["table"] == table})
        if not conditions:
            continue
        out += [
            f"### {title}",
            "",
            "| method | " + " | ".join(s.upper() for s in SPLITS) + " | AVG |",
            "|---" * 7 + "|",
        ]
        for base in sorted({c.split("@")[0] for c in conditions}):
            out += _block(rows, base, [c for c in conditions if c.split("@")[0] == base])
        out.append("")
    out += [
        "### Evaluation cost",
        "",
        "| condition | splits | wall seconds (sum) | peak RSS (MiB) |",
        "|---|---|---|---|",
    ]
    for cond in sorted({r["condition"] for r in rows}):
        mine = [r for r in rows if r["condition"] == cond]
        peak = max((r.get("peak_rss_mib", 0.0) for r in mine), default=0.0)
        out.append(f"| {cond} | {len(mine)} | {sum(r['seconds'] for r in mine):.0f} | {peak:.0f} |")
    return [*out, ""]


def strip_paths(text: str) -> str:
    """Text without this machine's paths: the repository root's dropped, its parent's made ``../``, and any
    other absolute path to a benchmark script cut to ``benchmarks/<script>.py``."""
    text = text.replace(f"{ROOT}/", "").replace(f"{ROOT.parent}/", "../")
    return re.sub(r"(?<![\w./-])/(?:[\w.-]+/)+(benchmarks/[\w.-]+\.py)", r"\1", text)


def clean_command(command: str) -> str:
    """A recorded command without machine paths (:func:`strip_paths`), and ``python paper.py`` (run from
    ``benchmarks/``) as ``python benchmarks/paper.py`` where no argument is a relative path (the same command
    from the repository root)."""
    command = re.sub(r"--name \S*/results/(\S+)", r"--name \1", strip_paths(command))  # written to results/
    if "./" not in command:
        command = re.sub(r"^python (\w+\.py)\b", r"python benchmarks/\1", command)
    return command


def shown_commands(rows: list[dict]) -> list[str]:
    """One bullet per row BENCHMARKS.md shows: the commands that wrote it, without machine paths."""
    out = []
    for entry, shown in _shown_entries(rows):
        commands = dict.fromkeys(clean_command(r["_command"]) for r in _by_split(rows, shown.condition).values())
        out.append(f"- {entry.table}, {entry.name}, {shown.short}: " + "; ".join(f"`{c}`" for c in commands))
    return out


def _command_list(commands: list[str]) -> list[str]:
    return [f"- `{c}`" for c in sorted(dict.fromkeys(commands))]


@dataclass(frozen=True)
class Entry:
    """One entry of a paper table as BENCHMARKS.md shows it."""

    table: str
    name: str
    base: str
    target: tuple[float, float] | None = None  # issue 7's target minJADE / minJFDE
    current: str | None = None  # the row's label where it is not ``base``: the row that stands for the defaults
    extra: str | None = None  # one more row shown beside the current one
    extra_label: str = ""
    note: str = ""

    @property
    def label(self) -> str:
        return self.current or self.base


ENTRIES = [
    Entry("I", "GFTD", "pred", (0.385, 0.741)),
    Entry("I", "GFTD + RePaint", "repaint", (0.380, 0.735)),
    Entry(
        "II",
        "goal (soft term)",
        "goal",
        (0.150, 0.100),
        extra="goalpin",
        extra_label="gftd `rec,goalpin`: hard projection, final error zero by construction",
        note="`goal`, the soft attraction term (an energy with a 0.1 m tolerance, docs/guidance.md), is the paper's "
        "method and the row compared with the paper. `goalpin` projects each endpoint onto its goal after every "
        "step: a hard projection whose final error is zero by construction, shown for reference, not as the "
        "paper's result.",
    ),
    Entry("III", "σ = 0.05", "noise0.05"),
    Entry("III", "σ = 0.15", "noise0.15", (0.560, 1.000)),
    Entry("IV", "25 % missing", "missing0.25"),
    Entry("IV", "50 % missing", "missing0.5"),
    Entry(
        "IV",
        "75 % missing",
        "missing0.75",
        (0.420, 0.790),
        note="Every window here is sparse (a quarter of its history observed), so the `clean_steps` rule leaves it "
        "at `steps` (docs/choices.md).",
    ),
]
"""What BENCHMARKS.md shows of each paper table entry; those with a target make up the summary."""

ENTRY_TITLES = {
    "I": "Table I (trajectory prediction)",
    "II": "Table II (controllable generation, goal = true final position)",
    "III": "Table III (noisy history)",
    "IV": "Table IV (missing history)",
}
MAX_METHOD_ROWS = 5
"""At most this many method rows per table on BENCHMARKS.md (constant velocity and the paper included)."""


def _tags(label: str) -> list[str]:
    return label.split("@")[1:]


def _algorithm1_previous(rows: list[dict], base: str) -> str | None:
    """The run closest to Algorithm 1 as published (the ``paper`` preset) among rows from before the preset:
    temperature 1 and the exact sampler (``@T1@exact``), the observed frame preferred, then the most scenes."""
    labels = {r["condition"] for r in rows if r["condition"].split("@")[0] == base}
    found = [c for c in labels if {"T1", "exact"} <= set(_tags(c))]
    found = [c for c in found if not any(t.startswith(("select=", "policy=")) for t in _tags(c))]
    if not found:
        return None
    return min(found, key=lambda c: ("observed" not in _tags(c), -len(_by_split(rows, c)), len(c)))


def _algorithm1_shown(rows: list[dict], label: str) -> str:
    """An ``@T1@exact`` row's name on BENCHMARKS.md."""
    return f"Algorithm 1 (previous runs: {_algorithm1_details(rows, label)})"


def _algorithm1_details(rows: list[dict], label: str) -> str:
    """What an ``@T1@exact`` row ran with, in words: where it differs from the ``paper`` preset."""
    by = _by_split(rows, label)
    first = next(iter(by.values()))
    frame = "observed frame" if "observed" in _tags(label) else "auto frame (previous thresholds)"
    steps = {r.get("_steps") for r in by.values()} - {None}
    steps = f"{'/'.join(map(str, sorted(steps)))} steps" if steps else f"{SamplingPolicy.preset('default').steps} steps"
    scenes = "" if len(by) == len(SPLITS) else f", {len(by)} of {len(SPLITS)} scenes"
    return f"T 1, exact Jacobian, {frame}, {steps}, `{first['guidance']}`{scenes}"


MODELS_COMMIT, MODELS_SINCE = "438ce76", "2026-12-24T11:10:30+00:00"
"""The commit (and its date) that made the bundled models the edge-width-32 ones: a row or record written
before was sampled by the width-128 models they replaced."""
EARLIER_MODELS = " (earlier models: edge width 128)"


def _earlier(rows: list[dict], key: str = "_date") -> str:
    """:data:`EARLIER_MODELS` if any of ``rows`` (or records, with ``key="date"``) was written with the earlier
    bundled models, else nothing: the tag a label takes."""
    return EARLIER_MODELS if any(r[key] < MODELS_SINCE for r in rows) else ""


@dataclass(frozen=True)
class Shown:
    """One method row of a BENCHMARKS.md table: what it is called there and in short, and its condition."""

    label: str
    short: str
    condition: str


def _shown_rows(rows: list[dict], entry: Entry) -> list[Shown]:
    """The method rows of one entry's table; constant velocity and the paper's row are added by
    :func:`entry_table`."""
    present = {r["condition"] for r in rows}
    preset = f"{entry.base}@policy=paper"
    if entry.label not in present and preset not in present:
        return []
    out = []
    if entry.label in present:  # absent while the default's test rows are being re-run under a new default
        guidance = next(iter(_by_split(rows, entry.label).values()))["guidance"]
        out.append(Shown(f"gftd, `default` policy (`{guidance}`)", "`default`", entry.label))
    if preset in present:
        out.append(Shown("gftd, `paper` preset (Algorithm 1 as published)", "`paper` preset", preset))
    selector = KMEANS.split("=", 1)[1]
    if f"{entry.label}{KMEANS}" in present:
        out.append(Shown(f"gftd, `default` + selector `{selector}`", "`default` + selector", entry.label + KMEANS))
    if entry.extra and entry.extra in present:
        extra = Shown(entry.extra_label, f"`{entry.extra}`", entry.extra)
    else:
        previous = None if preset in present else _algorithm1_previous(rows, entry.base)
        extra = (
            None
            if previous is None
            else Shown(_algorithm1_shown(rows, previous), "Algorithm 1 (previous runs)", previous)
        )
    if extra and len(out) + 3 <= MAX_METHOD_ROWS:
        out.append(extra)
    return [replace(row, label=row.label + _suffix(rows, [row.condition])) for row in out]


def _shown_entries(rows: list[dict]) -> list[tuple[Entry, Shown]]:
    """Every method row the BENCHMARKS.md tables show, in table order."""
    return [(e, shown) for e in ENTRIES for shown in _shown_rows(rows, e)]


def _shown_conditions(rows: list[dict]) -> list[str]:
    """Every condition a BENCHMARKS.md table shows, in table order."""
    return list(dict.fromkeys(shown.condition for _, shown in _shown_entries(rows)))


def entry_table(rows: list[dict], entry: Entry) -> list[str]:
    """One paper table entry: the current rows, constant velocity on the same input, the paper."""
    shown = _shown_rows(rows, entry)
    if not shown:
        return []
    current = _by_split(rows, shown[0].condition)
    corruption = next(iter(current.values()))["corruption"]
    out = [
        f"### {ENTRY_TITLES[entry.table]}: {entry.name}",
        "",
        "| method | " + " | ".join(s.upper() for s in SPLITS) + " | AVG |",
        "|---" * 7 + "|",
    ]
    out += [_line(row.label, _by_split(rows, row.condition), "metrics") for row in shown]
    out.append(_line(f"constant velocity{f' (input: {corruption})' if corruption else ''}", current, "cv"))
    paper = PAPER[entry.base]
    out.append("| paper | " + " | ".join(f"{a:.3f} / {b:.3f}" for a, b in paper) + " |")
    return [*out, "", *([entry.note, ""] if entry.note else [])]


def _test_runs(by_split: dict[str, dict], base: str) -> str:
    """A shown row's test runs per scene as its records state them; ``not recorded`` where they do not."""
    counts = {s: r["_runs"] for s, r in by_split.items()}
    known = {s: n for s, n in counts.items() if n is not None}
    if not known:
        return "many, not recorded per row" if base == "pred" else "not recorded"
    common = Counter(known.values()).most_common(1)[0][0]
    odd = [f"{s.upper()} {n}" for s, n in known.items() if n != common]
    text = f"{common} a scene" + (f" ({', '.join(odd)})" if odd else "")
    unknown = [s.upper() for s in counts if s not in known]
    return text + (f"; not recorded for {', '.join(unknown)}" if unknown else "")


def provenance_table(rows: list[dict]) -> list[str]:
    """Where each shown row comes from: records, commits, dates and test runs."""
    out = [
        "| table | row | records (`benchmarks/results/`) | commit | date | test runs |",
        "|---|---|---|---|---|---|",
    ]
    for entry, shown in _shown_entries(rows):
        by = _by_split(rows, shown.condition)
        records = ", ".join(f"`{n}`" for n in sorted({r["_record"] for r in by.values()}))
        commits = ", ".join(sorted({r["_commit"] for r in by.values()}))
        dates = sorted({r["_date"][:10] for r in by.values()})
        span = dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"
        out.append(
            f"| {entry.table}, {entry.name} | {shown.short} | {records} | {commits} | {span} | "
            f"{_test_runs(by, entry.base)} |"
        )
    entries = [(entry, shown, _by_split(rows, shown.condition)) for entry, shown in _shown_entries(rows)]
    unrecorded = [
        f"{e.table} {e.name} {s.short}" for e, s, by in entries if any(r["_runs"] is None for r in by.values())
    ]
    dirty = sum(any(r["_commit"].endswith("+dirty") for r in by.values()) for _, _, by in entries)
    out += [
        "",
        f"Of these {len(entries)} rows, {len(entries) - len(unrecorded)} record their test runs (the last column)"
        + (f"; {', '.join(unrecorded)} predate the protocol above and record none" if unrecorded else "")
        + f". {dirty} ran, for some scene, from code with uncommitted changes.",
    ]
    return out


def _cell(by_split: dict[str, dict], key: str = "metrics") -> str:
    return _shown_average({s: r[key] for s, r in by_split.items()})


def summary(rows: list[dict]) -> list[str]:
    """The first screen: each paper table's headline entry, averaged over the five scenes."""
    entries = [
        e
        for e in ENTRIES
        if e.target is not None and (_by_split(rows, e.label) or _by_split(rows, f"{e.base}@policy=paper"))
    ]
    averages = {e.base: _average({s: r["metrics"] for s, r in _by_split(rows, e.label).items()}) for e in entries}
    selected = {
        e.base: _average({s: r["metrics"] for s, r in _by_split(rows, e.label + KMEANS).items()}) for e in entries
    }
    preset = {e.base: _by_split(rows, f"{e.base}@policy=paper") for e in entries}
    previous = {e.base: None if preset[e.base] else _algorithm1_previous(rows, e.base) for e in entries}

    def line(label: str, cells: list[str]) -> str:
        return f"| {label} | " + " | ".join(cells) + " |"

    def verdict(values: dict, test, reference) -> list[str]:
        return [
            "-" if values[e.base] is None else ("yes" if test(values[e.base], reference(e)) else "no") for e in entries
        ]

    paper = lambda e: PAPER[e.base][-1]  # noqa: E731
    out = [
        "## Summary: test, average of the five scenes",
        "",
        "minJADE / minJFDE in metres (lower is better), K = 20. One column per paper table: its headline entry "
        "(the others are in the tables below).",
        "",
        line("", [f"{e.table}: {e.name}" for e in entries]),
        "|---" * (len(entries) + 1) + "|",
        line(
            "**gftd, `default` policy**" + _suffix(rows, [e.label for e in entries]),
            [_cell(_by_split(rows, e.label)) for e in entries],
        ),
        line("within 5 % of the paper?", verdict(averages, _within, paper)),
        line("target met?", verdict(averages, _meets, lambda e: e.target)),
    ]
    if any(v is not None for v in selected.values()):
        out += [
            line(
                f"gftd, `default` + selector `{KMEANS.split('=', 1)[1]}`"
                + _suffix(rows, [e.label + KMEANS for e in entries]),
                [_cell(_by_split(rows, e.label + KMEANS)) for e in entries],
            ),
            line("within 5 % of the paper?", verdict(selected, _within, paper)),
            line("target met?", verdict(selected, _meets, lambda e: e.target)),
        ]
    if any(preset.values()):
        label = "gftd, `paper` preset (Algorithm 1 as published)" + _suffix(
            rows, [f"{e.base}@policy=paper" for e in entries]
        )
        out.append(line(label, [_cell(preset[e.base]) for e in entries]))
    cells = ["-" if previous[e.base] is None else _cell(_by_split(rows, previous[e.base])) for e in entries]
    if any(c != "-" for c in cells):
        out.append(line("Algorithm 1 (previous runs, see the note below)", cells))
    out += [
        line("constant velocity", [_cell(_by_split(rows, e.label) or preset[e.base], "cv") for e in entries]),
        line("paper", [f"{paper(e)[0]:.3f} / {paper(e)[1]:.3f}" for e in entries]),
        line("target (issue 7)", [f"≤ {e.target[0]:.3f} / {e.target[1]:.3f}" for e in entries]),
        "",
        "Within 5 %: minJADE and minJFDE both at most 1.05 x the paper's. The selector returns the means of 20 "
        "k-means clusters of 60 joint samples (`gftd_core/predict/selection.py`), not Algorithm 1's K = 20 samples. "
        "Table II's headline is `goal`, the paper's soft goal term; `goalpin` (a hard projection, final error zero "
        "by construction) is not compared. `-`: no record with all five scenes.",
        "",
        _preset_line(rows, entries, previous),
        "",
        *_earlier_note(rows),
    ]
    return out


def _suffix(rows: list[dict], conditions: list[str]) -> str:
    """:data:`EARLIER_MODELS` where any row of ``conditions`` was sampled by the earlier bundled models."""
    return _earlier([r for c in conditions for r in _by_split(rows, c).values()])


def _earlier_note(rows: list[dict]) -> list[str]:
    """What the earlier-models tag means, where a shown row carries it."""
    if not _suffix(rows, _shown_conditions(rows)):
        return []
    return [
        f"Rows marked{EARLIER_MODELS} were sampled by the bundled models before {MODELS_SINCE[:10]} "
        f"(commit {MODELS_COMMIT}), "
        "whose edge hidden layer was 128 wide; the current models' is 32 (docs/choices.md, issue 24). They stand "
        "until their test rows are run once with the current models. The `default` rows of the earlier models, "
        "replaced here by the current ones, are kept in `benchmarks/results/paper_test_default_e3fe5c1.json` "
        "(docs/choices.md compares the two).",
        "",
    ]


def _preset_line(rows: list[dict], entries: list[Entry], previous: dict) -> str:
    """What the summary says about the ``paper`` preset: its rows, or that it has not run on test."""
    policy = SamplingPolicy.preset("paper")
    jacobian = "fast" if policy.fast_jacobian else "exact"
    snr = f"{policy.min_snr:g}".replace("e-0", "e-")
    described = (
        f"temperature {policy.temperature:g}, the {jacobian} Jacobian at every step down to SNR {snr}, "
        f"the {policy.agent_frame} agent frame, {policy.steps} steps, `{policy.guidance}` guidance"
    )
    described += (
        "; on a noisy history too, since the paper's Table III uses the same L_rec and does not publish the "
        "'adjustable variance' of its noise model (§IV)"
    )
    missing = [e for e in entries if not _by_split(rows, f"{e.base}@policy=paper")]
    if not missing:
        return f"The `paper` preset (`--policy paper`, `gftd_core/policies/paper.toml`): {described}."
    text = (
        f"Rows under the `paper` preset (`--policy paper`, `gftd_core/policies/paper.toml`, Algorithm 1 as "
        f"published: {described}) have not been run on test yet"
        + ("" if len(missing) == len(entries) else f" for {', '.join(e.name for e in missing)}")
        + "."
    )
    shown = [e for e in entries if previous[e.base] and len(_by_split(rows, previous[e.base])) == len(SPLITS)]
    if shown:
        text += (
            " The closest records are earlier test runs of the exact sampler at temperature 1 (`@T1@exact` rows), "
            'shown as "Algorithm 1 (previous runs)" and differing from the preset as stated: '
            + "; ".join(f"{e.name}: {_algorithm1_details(rows, previous[e.base])}" for e in shown)
            + ". Their ZARA1 entries come from the `zara1` model before its speed augmentation (issue 22)."
        )
    return text


PROTOCOL = """## Protocol

- **Data and models.** ETH/UCY, five leave-one-scene-out splits; each split's bundled checkpoint
  (`gftd_core/checkpoints/<split>/`), selected by val ε-loss. minJADE / minJFDE: the best of K = 20 joint samples
  (`gftd_core/eval/metrics.py`); AVG is the plain mean over the five scenes, as in the paper.
- **Choices.** Every setting is chosen on a split's `val` part, or on held-out data that is not a test recording.
  Every ETH/UCY recording except `crowds_zara03` and `uni_examples` is some split's test recording. The evidence
  for each value: docs/choices.md, and in the appendix "How each setting was chosen".
- **Test.** The test part is run once per shipped configuration, at the end of a piece of work, from committed
  code, and each record states how many times each of its test rows was run (`test_runs`). The table below shows
  it for every row on this page, and "not recorded" where a record has no such count. A commit marked `+dirty`
  had uncommitted changes when the row ran.
- **Known exceptions.**
  - The single-agent temperature rule (`solo_temperature` = 1, in every `default` row) was first chosen on
    held-out recordings, `biwi_hotel` and `crowds_zara01`-`03`, that include the HOTEL, ZARA1 and ZARA2 test
    recordings. It was re-chosen on `crowds_zara03` alone, which is no split's test recording, and kept: single
    agents 0.246 at T = 1 against 0.314 at 0.75 (`holdout_eth-zara03_temperature`, docs/choices.md).
  - Table I `pred` rows were scored on test many times in earlier sessions, mostly from uncommitted code; the
    count is not recorded per row (issue 21).
  - The ETH model's `speed_ramp` augmentation was an idea taken from the ETH test futures (the `along_track_test`
    diagnostic); the value was then chosen on ETH val under a rule fixed beforehand (appendix, "How each setting
    was chosen").
  - Diagnostics in the appendix that read the test part (`seeds*`, `along_track_test*`, `diag_test_eth_*`)
    chose nothing.
- **Table II.** `goal`, the soft attraction term, is the paper's method and the row compared with the paper;
  `goalpin` is a hard projection (each endpoint put on its goal after every step), so its final error is zero by
  construction.
"""


def _temperature(row: dict) -> float | str:
    """A row's sampling temperature: stored (a number, or a rule's description), else from its ``@T``
    label, else 1 (rows from before the option)."""
    if "temperature" in row:
        return row["temperature"]
    tagged = [part[1:] for part in row["condition"].split("@") if part.startswith("T")]
    return float(tagged[0]) if tagged else 1.0


def _jacobian(row: dict) -> float:
    """A row's ``jacobian_snr``: stored, else inf (rows from before the option took every gradient exactly)."""
    value = row.get("jacobian_snr")
    return math.inf if value is None else value


def _jacobian_label(row: dict) -> str:
    """``@exact`` for a row from before the speed options (no ``jacobian_snr`` stored), ``@fullJ`` (after
    ``@J<snr>`` where it held ε fixed) for one from before the fast Jacobian (no ``fast_jacobian`` stored:
    the exact one), else ``""`` (``paper.py`` labels the rows it samples off the defaults itself)."""
    tags = row["condition"].split("@")
    if "jacobian_snr" not in row:
        return "" if "exact" in tags else "@exact"
    if "fast_jacobian" in row or {"exact", "fullJ"} & set(tags):
        return ""
    untagged = not any(t.startswith("J") for t in tags)  # paper.py tagged every J but the default then, 4
    return (f"@J{row['jacobian_snr']:g}" if untagged else "") + "@fullJ"


def _solo_label(row: dict) -> str:
    """``@solo-off`` for a row at the default temperature from before the single-agent rule (none stored)."""
    tags = row["condition"].split("@")
    if "solo_temperature" in row or "exact" in tags or any(t.startswith("T") for t in tags):
        return ""
    return "@solo-off"


def _frame_rule_label(row: dict, frame: str | None) -> str:
    """``@curve-off@noisy0.075`` (or ``@noisy0.075`` after its own ``@curve<x>``) for an ``auto``-frame row from
    before the current thresholds (no ``noisy_std`` stored: the line from 0.075 m, a curve band only if set)."""
    if frame != "auto" or "noisy_std" in row:
        return ""
    return OLD_FRAMES if row.get("curve_std") is None else "@noisy0.075"


def _legacy_label(row: dict, frame: str | None) -> str:
    """The tags ``paper.py`` gives a row sampled off today's defaults, for rows written before it did: a
    temperature other than the default, then the Jacobian, single-agent and frame-threshold rules' tags."""
    tau = _temperature(row)
    default = SamplingPolicy.preset("default").temperature
    label = row["condition"] + (f"@T{tau:g}" if tau != default and "@T" not in row["condition"] else "")
    for labeller in (_jacobian_label, _solo_label):  # each reads the tags added before it
        label += labeller({**row, "condition": label})
    return (
        label[len(row["condition"]) :]
        + _frame_rule_label(row, frame)
        + _guidance_label(row)
        + _clearance_label(row)
        + _corrections_label(row)
        + _clean_steps_label(row)
    )


def _clean_steps_label(row: dict) -> str:
    """``@clean-off`` (or ``@clean<S>``) for a row whose clean windows took other steps than the default's take now:
    ``steps`` where the default cuts them (a record from before the rule, or with it unset), or ``S`` where the
    default keeps ``steps`` (a run with a condition operator from before the predictor kept those at ``steps``).
    A row's clean-window steps: the fewer of its ``step_counts``, else (a record without them) its ``clean_steps``."""
    counts = row.get("step_counts")
    made = row["_clean_steps"] if counts is None else (min(counts) if len(counts) > 1 else None)
    current = None if _has_operator(row) else SamplingPolicy.preset("default").clean_steps
    if made == current or "@clean" in row["condition"]:
        return ""
    return "@clean-off" if made is None else f"@clean{made}"


@functools.cache
def _conditioner_names() -> frozenset[str]:
    """The registered condition operators (``repaint``, ``goalpin``, ...)."""
    return frozenset(load_registries().conditioner.names())


def _has_operator(row: dict) -> bool:
    """Whether the row's guidance spec holds a condition operator."""
    return any(name in _conditioner_names() for name, _ in parse_spec(row["guidance"]))


def _clearance_label(row: dict) -> str:
    """``@clearance0`` for a row guided by ``goal`` from before its ``clearance`` default of 0.4 m (a row that
    stores no ``guidance_params`` ran with the term's clearance off)."""
    uses_goal = any(name == "goal" for name, _ in parse_spec(row["guidance"]))
    return "@clearance0" if uses_goal and "guidance_params" not in row else ""


def _corrections_label(row: dict) -> str:
    """``@corrections<C>`` for a goal-guided row that made fewer guidance corrections than the default's
    ``corrections`` does at its step count (a record from before ``settings`` made one a step)."""
    uses_goal = any(name == "goal" for name, _ in parse_spec(row["guidance"]))
    steps, made = row["_steps"], row["_corrections"]
    current = SamplingPolicy.preset("default").corrections
    if not uses_goal or steps is None or steps >= current:
        return ""
    made = steps if made is None else made
    return f"@corrections{made}" if made < current else ""


def _without_current_guidance_tag(row: dict) -> str:
    """A row's label without the ``@<guidance>`` tag ``paper.py`` gave a ``--set`` run whose guidance has since
    become the condition's default: the row now stands for the defaults."""
    current, tag = CONDITIONS.get(row["condition"].split("@")[0]), f"@{row['guidance']}"
    stale = current is not None and row["guidance"] == current.guidance and row["condition"].endswith(tag)
    return row["condition"][: -len(tag)] if stale else row["condition"]


def _guidance_label(row: dict) -> str:
    """``@<guidance>`` for a row whose guidance is not its condition's current one (``paper.CONDITIONS``) and
    that ``paper.py`` did not tag itself (it tags ``--set`` rows): rows from before a default changed."""
    current, tag = CONDITIONS.get(row["condition"].split("@")[0]), f"@{row['guidance']}"
    untagged = current is not None and row["guidance"] != current.guidance and not row["condition"].endswith(tag)
    return tag if untagged else ""


def _policy_name(row: dict, record: dict) -> str | None:
    """The named policy a row was sampled under, where its record says (rows from before policies: None)."""
    policy = row.get("policy", record.get("policy"))
    return policy if isinstance(policy, str) else None


def _runs(row: dict, record: dict) -> int | None:
    """How many times a test row was run, where its record says (``test_runs``: a number, or one per split)."""
    runs = row.get("test_runs", record.get("test_runs"))
    return runs.get(row["split"]) if isinstance(runs, dict) else runs


def merged(part: str) -> dict | None:
    """All ``paper_<part>*.json`` records merged: rows by condition and split, newest wins.

    Each row keeps where it came from: ``_record`` (the file's stem), ``_commit``, ``_date``, ``_machine``,
    ``_command`` and ``_runs`` (its ``test_runs`` count or None). A row under a named policy other than
    ``default`` is tagged ``@policy=<name>`` and gets no legacy tags (the policy says what it ran with).
    """
    records = [{**json.loads(p.read_text()), "_name": p.stem} for p in sorted(RESULTS.glob(f"paper_{part}*.json"))]
    records = [rec for rec in records if any(r["table"] in TITLES for r in rec["rows"])]  # Fig. 4: its own page
    if not records:
        return None
    for rec in records:  # written before agent frames were an option: the observed frame, a row of its own
        if "agent_frame" not in rec:
            for r in rec["rows"]:
                r["condition"] = r["condition"] if "@" in r["condition"] else f"{r['condition']}@observed"
        for r in rec["rows"]:
            if r.get("select") and "@select=" not in r["condition"]:  # gftd bench wrote no tag before 2026-12-18
                r["condition"] += f"@select={r['select']}"
            r.update(
                _record=rec["_name"], _commit=rec["commit"], _date=rec["date"], _machine=rec["machine"],
                _command=r.get("command", rec["command"]), _runs=_runs(r, rec), _samples=rec["samples"],
                _limit=rec["limit"], _steps=rec.get("steps"), _corrections=rec.get("settings", {}).get("corrections"),
                _clean_steps=rec.get("settings", {}).get("clean_steps"),
            )  # fmt: skip
            policy = _policy_name(r, rec)
            if policy not in (None, "default"):
                r["condition"] += "" if f"@policy={policy}" in r["condition"] else f"@policy={policy}"
                continue
            r["condition"] = _without_current_guidance_tag(r)
            r["condition"] += _legacy_label(r, r.get("agent_frame", rec.get("agent_frame")))
    rows = {(r["condition"], r["split"]): r for rec in sorted(records, key=lambda x: x["date"]) for r in rec["rows"]}
    for entry in ENTRIES:  # a scene rerun under the current settings replaces the older row that stood for them
        if entry.current:
            rerun = {s: r for (c, s), r in rows.items() if c == entry.base}
            rows.update({(entry.current, s): {**r, "condition": entry.current} for s, r in rerun.items()})
    newest = max(records, key=lambda x: x["date"])
    commands = sorted({clean_command(r["_command"]) for rec in records for r in rec["rows"]})
    return {**newest, "commands": commands, "rows": list(rows.values())}


RULES = (("noisy_temperature", "noisy"), ("solo_temperature", "single agents"))
"""The per-window temperature rules a row may record, and how the report names them."""


def _shown(row: dict) -> str:
    """A row's temperature as text, with the noisy-window rule where it was on."""
    tau = _temperature(row)
    text = tau if isinstance(tau, str) else f"{tau:g}"
    rules = [f"{row[key]:g} {name}" for key, name in RULES if row.get(key) is not None]
    return text if not rules else f"{text} ({', '.join(rules)})"


def _frame_shown(frame: str, row: dict) -> str:
    """An agent frame as text; for ``auto`` its thresholds (the line from 0.075 m in rows that stored none)."""
    if frame != "auto":
        return frame
    curve = "" if row.get("curve_std") is None else f"curve > {row['curve_std']:g}, "
    return f"auto ({curve}line > {row.get('noisy_std', 0.075):g})"


def _selector_shown(row: dict) -> str:
    """`` + select `kmeans:...` `` for a row that summarised more drawn samples by K, else nothing."""
    return f" + select `{row['select']}`" if row.get("select") else ""


def val_choices() -> list[str]:
    """Every ``val_*.json`` sweep: the evidence behind each default (chosen on val, never on test).

    Column J: the SNR from which guidance holds ε fixed, ``fast`` where it took the node-path Jacobian.
    """
    out = [
        "## Choices made on val",
        "",
        "| sweep | guidance | corruption | agent frame | T | J | steps | windows/split | "
        + " | ".join(s.upper() for s in SPLITS)
        + " | AVG |",
        "|---" * 14 + "|",
    ]
    for path in sorted(RESULTS.glob("val_*.json")):
        rec = json.loads(path.read_text())
        for cond in sorted({r["condition"] for r in rec["rows"]}):
            by = _by_split(rec["rows"], cond)
            cells = [_pair(by[s]["metrics"]) if s in by else "-" for s in SPLITS]
            avg = _shown_average({s: r["metrics"] for s, r in by.items()})
            first = next(iter(by.values()))
            crowd = rec.get("min_agents", 1)
            windows = f"{rec['limit'] or 'all'}" + (f" (N ≥ {crowd})" if crowd > 1 else "")
            out.append(
                f"| {path.stem} | `{first['guidance']}`{_selector_shown(first)} | {first['corruption'] or 'none'} | "
                f"{_frame_shown(rec.get('agent_frame', 'observed'), first)} | {_shown(first)} | {_jacobian(first):g}"
                f"{' fast' if first.get('fast_jacobian') else ''} | "
                f"{rec['steps'] or 'default'} | "
                f"{windows} | " + " | ".join(cells) + f" | {avg} |"
            )
    return [*out, ""]


def holdout_choices() -> list[str]:
    """Every ``holdout_<tag>*.json`` run: settings scored on a recording held out of training
    (``benchmarks/holdout.py``; the tag names the split and the held-out recordings)."""
    out = [
        "## Choices made on held-out scenes",
        "",
        "Each tag's model is the split's bundled configuration retrained without the named recordings, "
        "scored on them (their `train` and `val` files). The ETH split's own `test` part is not scored, but every "
        "held-out recording except `crowds_zara03` is another split's test recording (`biwi_hotel`: HOTEL, "
        '`crowds_zara01` / `02`: ZARA1 / ZARA2), so these are not val choices (BENCHMARKS.md, "Protocol").',
        "",
        "| run | held out | condition | guidance | agent frame | T | windows | minJADE / minJFDE | constant velocity |",
        "|---" * 9 + "|",
    ]
    for path in sorted(RESULTS.glob("holdout_*.json")):
        rec = json.loads(path.read_text())
        if "per_bucket" in rec:  # temperature.py: its own page below
            continue
        tag = path.stem.split("_")[1]
        for r in rec["rows"]:
            out.append(
                f"| {path.stem} | {tag} | {r['condition']} | `{r['guidance']}` | {_frame_shown(r['agent_frame'], r)} | "
                f"{_shown(r)} | "
                f"{rec['limit'] or 'all'} | {_pair(r['metrics'])} | {_pair(r['cv'])} |"
            )
    return [*out, ""]


COMPOSITION_STEPS = (50, 25, 100)
COMPOSITION_RECORDS = {
    50: "composition_val_50_c100.json",
    25: "composition_val_25_c100.json",
    100: "composition_val_100_joint.json",
}
"""The current defaults' composition records (each agent's energies in one system, docs/guidance.md; at 25 steps
the first reverse step's x̂0 clamped, which no step of 50 or 100 is; 100 corrections, which change no run of 100
steps)."""
COMPOSITION_DEFAULT = "composition_val_clean20.json"
"""The `default` policy's own composition record: clean windows at ``clean_steps``, the others at ``steps``
(the step-count records above set ``--steps``, which holds every window to it)."""
CANDIDATE_RUN = (
    " (`goal:clearance=0.4` is the default's value; other runs shared the 2-core machine, so the seconds per window "
    "are not a speed measurement)."
)
"""What the report adds to the command of a record run with ``--term-params goal:clearance=0.4``."""
DEFAULT_CORRECTIONS_RUN = " (`--corrections 100` is the default's value since it was run)."
"""What the report adds to the command of a record run with ``--corrections 100`` before it was the default."""
PREVIOUS = (
    (
        "composition_val_{steps}_joint.json",
        "Composition at 50 steps with 50 corrections",
        "50 guidance corrections a run (one a step) instead of 100",
        "`corrections`",
        (50,),
    ),
    (
        "composition_val_{steps}_clip.json",
        "Composition at 25 steps with 50 corrections",
        "50 guidance corrections a run (two a step) instead of 100",
        "`corrections`",
        (25,),
    ),
    (
        "composition_val_{steps}_joint.json",
        "Composition at 25 steps with the first step unclamped",
        "the first reverse step's x̂0 unclamped (before `x0_clip_alpha`), at 25 steps",
        "`x0_clip`",
        (25,),
    ),
    (
        "composition_val_{steps}_clearance0.4.json",
        "Composition with each energy in a system of its own",
        "the same defaults before an agent's energies were solved in one system",
        "`joint energy`",
        COMPOSITION_STEPS,
    ),
    (
        "composition_val_{steps}_r10.json",
        "Composition with `goal:clearance=0`",
        "the goal agents keeping no clearance, before the joint system",
        "`goal:clearance`",
        COMPOSITION_STEPS,
    ),
)
"""Earlier defaults' composition records for the appendix: file pattern, title, what differed, docs/choices.md row
and the step counts it covers."""


REACHABLE = ("true", "side", "one")
"""Goal setups whose goals can be reached (``far`` is 30 m away)."""


def _composition_average(rows: list[dict], scenario: str) -> dict[str, float]:
    """The plain mean over the splits of one scenario's per-split means."""
    mine = [r["metrics"] for r in rows if r["scenario"] == scenario]
    keys = {k for m in mine for k in m}
    return {k: sum(m[k] for m in mine if k in m) / sum(1 for m in mine if k in m) for k in keys}


def _composition_checks(name: str, row: dict, ours: dict, base: dict) -> str:
    """Issue 19's targets for one scenario against its baseline: ``yes`` or the criteria missed."""
    if row["baseline"] == name:
        return "baseline"
    if row["goals"] not in REACHABLE:
        return _unreachable_checks(ours, base)
    missed = []
    if ours["goal_dist"] > 0.15:
        missed.append("goal > 0.15 m")
    if ours["hist_fit"] > 1.5 * base["hist_fit"]:
        missed.append("history > 1.5 x")
    if "others_minjade" in ours and ours["others_minjade"] > 1.05 * base["others_minjade"]:
        missed.append("others > 1.05 x")
    if ours["col"] > 1.1 * base["col"] + 0.005:
        missed.append("collisions > 1.1 x")
    for key, label in (("speed_p95", "speed p95"), ("acc_p95", "acc. p95")):
        if _realism_gap(ours, key) > _realism_gap(base, key) + 0.1 * base[key]:
            missed.append(f"{label} further from the data")
    return "yes" if not missed else "no: " + ", ".join(missed)


def _unreachable_checks(ours: dict, base: dict) -> str:
    """The unreachable goal's targets: the history kept, most of the way walked towards the goal, and no
    speed beyond the goal term's ``max_speed`` + 15 % (the others' figures are shown, not targets)."""
    limit = 1.15 * GoalParams.model_fields["max_speed"].default
    missed = []
    if ours["hist_fit"] > 1.5 * base["hist_fit"]:
        missed.append("history > 1.5 x")
    if FAR - ours["goal_dist"] < 0.5 * ours["goal_travel"]:
        missed.append("not towards the goal")
    if ours["speed_p95"] > limit:
        missed.append(f"speed p95 > {limit:.2f} m/s")
    return "yes" if not missed else "no: " + ", ".join(missed)


def _realism_gap(metrics: dict, key: str) -> float:
    """How far a percentile of the samples is from the data's: a step away from the data in either direction."""
    return abs(metrics[key] - metrics[f"data_{key}"])


def composition_table(record: dict) -> list[str]:
    """One row per scenario of one ``composition.py`` record, averaged over the five splits."""
    rows, out = record["rows"], []
    out += [
        "| scenario | guidance | goals | history | goal distance (m) | history fit (m) | others' minJADE | "
        "collisions | obstacle hits | speed / acc. p95 (data) | s / window | targets met |",
        "|---" * 12 + "|",
    ]
    for name in dict.fromkeys(r["scenario"] for r in rows):
        row = next(r for r in rows if r["scenario"] == name)
        ours, base = _composition_average(rows, name), _composition_average(rows, row["baseline"])
        seconds = sum(r["seconds_per_window"] for r in rows if r["scenario"] == name) / len(SPLITS)
        others = f"{ours['others_minjade']:.3f}" if "others_minjade" in ours else "-"
        hits = f"{ours['obstacle_hit']:.2f}" if "obstacle_hit" in ours else "-"
        out.append(
            f"| {name} | `{row['guidance']}` | {row['goals']} | {row['corruption'] or 'clean'} | "
            f"{ours['goal_dist']:.3f} | {ours['hist_fit']:.3f} | {others} | {ours['col']:.3f} | {hits} | "
            f"{ours['speed_p95']:.2f} / {ours['acc_p95']:.2f} ({ours['data_speed_p95']:.2f} / "
            f"{ours['data_acc_p95']:.2f}) | {seconds:.2f} | {_composition_checks(name, row, ours, base)} |"
        )
    return out


def composition() -> list[str]:
    """The composition benchmark (``composition.py``) at each step count, and before the energy semantics."""
    records = {None: RESULTS / COMPOSITION_DEFAULT, **{s: RESULTS / COMPOSITION_RECORDS[s] for s in COMPOSITION_STEPS}}
    records = {s: json.loads(p.read_text()) for s, p in records.items() if p.exists()}
    if not records:
        return []
    first = next(iter(records.values()))
    out = [
        "## Composition: guidance terms together at their defaults (val)",
        "",
        "`benchmarks/composition.py` (docs/guidance.md): val windows of all five splits "
        f"({first['rows'][0]['windows']} a split), K = 20, each split's bundled model at the predictor's defaults; "
        "goal setups from the ground truth: `true` (every agent, its true final position), `side` (every agent, "
        "1 m sideways of it), `one` (the first agent only, 1 m sideways; the others are free), `far` (the first "
        "agent, 30 m ahead: unreachable in 4.8 s). Each scenario is compared with the same history term without a "
        "goal on the same windows, corruptions and seeds (`rec`, `missing`, `noisy`: marked `baseline`). Columns: "
        "the goal agents' mean final distance to their goals; the samples' mean distance to the observed history; "
        "minJADE of the agents without a goal; the collision rate (`col_mean`); 95th percentiles of speed (m/s) "
        "and acceleration (m/s²) over the samples' futures, the ground truth's in brackets; for the `one` setup, "
        "the share of the first agent's samples entering a disc half-way along its straight path to the goal "
        "(the `keepout_goal` scenario's obstacle: 0.2 x the path, within 0.1-0.5 m). Targets (issue 19): "
        "reachable goals ≤ 0.15 m, history ≤ 1.5 x, others' minJADE ≤ 1.05 x, collisions ≤ 1.1 x the "
        "baseline, and each percentile no further from the data's than the baseline's is, plus 10 % of the "
        "baseline's (the same as ≤ 1.1 x where both lie above the data; the baseline's futures are smoother "
        "than the data's, acceleration p95 0.2 against 0.67 m/s², and a sample closer to the data is not worse). "
        "The unreachable goal (`far`): the history kept (≤ 1.5 x), the agent walking towards the goal (its "
        "distance shrinks by at least half the way it walks) and speed p95 ≤ 1.15 x the goal term's `max_speed`; "
        "`gftd sample` prints a note that the goal is out of reach.",
        "",
    ]
    policy = SamplingPolicy.preset("default")
    for steps, record in records.items():
        earlier = _earlier([record], "date")
        out += [
            f"### {steps} steps{earlier}"
            if steps
            else f"### The default: clean windows at {policy.clean_steps} steps, the others at {policy.steps}{earlier}",
            "",
            f"Command `{clean_command(record['command'])}` at commit {record['commit']} on {record['date']}"
            + _run_remark(record["command"]),
            "",
            *composition_table(record),
            "",
        ]
    if (RESULTS / "composition_val_50_before.json").exists():
        out += [f'The same benchmark before issue 19\'s terms: {APPENDIX_LINK}, "Composition before issue 19".', ""]
    for pattern, title, differed, _, steps_run in PREVIOUS:
        if (RESULTS / pattern.format(steps=steps_run[0])).exists():
            out += [f'The same benchmark with {differed}: {APPENDIX_LINK}, "{title}".', ""]
    return out


def _run_remark(command: str) -> str:
    """The end of a composition record's command line: what its flags mean under today's defaults."""
    if "goal:clearance=0.4" in command:
        return CANDIDATE_RUN
    if "--corrections 100" in command:
        return DEFAULT_CORRECTIONS_RUN
    return "."


def composition_previous() -> list[str]:
    """The composition benchmark under the earlier defaults (:data:`PREVIOUS`), for the appendix."""
    out = []
    for pattern, title, differed, choice, steps_run in PREVIOUS:
        for steps in steps_run:
            path = RESULTS / pattern.format(steps=steps)
            if not path.exists():
                continue
            record = json.loads(path.read_text())
            out += [
                f"## {title}, {steps} steps",
                "",
                f'{differed[0].upper()}{differed[1:]}. Columns and targets as in BENCHMARKS.md, "Composition"; the '
                f"same windows and seeds as its {steps}-step table. `{clean_command(record['command'])}` at commit "
                f"{record['commit']}, {record['date']}. docs/choices.md ({choice}) compares them.",
                "",
                *composition_table(record),
                "",
            ]
    return out


def composition_before() -> list[str]:
    """The composition benchmark run on the code before issue 19 (the appendix)."""
    before = RESULTS / "composition_val_50_before.json"
    out = []
    if before.exists():
        record = json.loads(before.read_text())
        out += [
            "## Composition before issue 19: the previous terms (an unsquared goal norm and a constant step), 50 steps",
            "",
            'Columns and targets as in BENCHMARKS.md, "Composition". '
            f"`{record['command']}` at commit {record['commit']}, {record['date']}: `benchmarks/composition.py` "
            "copied into a checkout of that commit (the code before issue 19) as `composition_before.py`, without "
            "the `SamplerOptions(line_search=...)` argument that code lacks.",
            "",
            *composition_table(record),
            "",
        ]
    return out


FIG4 = "fig4"
"""The study page (``benchmarks/fig4.py``) shown with the paper tables on BENCHMARKS.md."""


def fig4() -> tuple[list[str], list[str]]:
    """Fig. 4's page for BENCHMARKS.md (its table and plot, without its inline command) and its commands."""
    page = RESULTS / f"{FIG4}.md"
    if not page.exists():
        return [], []
    body = [line for line in page.read_text().splitlines()[1:] if not line.startswith("From `")]
    source = RESULTS / "paper_test_fig4_defaults.json"
    commands, caption = [], ""
    if source.exists():
        record = json.loads(source.read_text())
        rows = [r for r in record["rows"] if r["condition"].startswith("fig4_")]
        commands = [clean_command(r.get("command", record["command"])) for r in rows]
        caption = (
            f" Test, {record['limit'] or 'every'} windows a scene, K = {record['samples']}, at the defaults of "
            f"{record['date'][:10]} (commit {record['commit']}; test runs: not recorded); plotted by "
            "`python benchmarks/fig4.py`."
        )
    title = ["### Fig. 4: minJADE / minJFDE against history noise σ (average of the scenes)", "", caption.strip()]
    lines = [line for i, line in enumerate([*title, *body, ""]) if line or i == 0 or [*title, *body][i - 1]]
    return lines, commands


def _header(title: str, rows: list[dict]) -> list[str]:
    lines = [
        f"# {title}",
        "",
        "Generated by `python benchmarks/report.py` from `benchmarks/results/*.json`; "
        "every number below was written by a committed script (minJADE / minJFDE in metres, "
        "best of K joint samples, as defined in `gftd_core/eval/metrics.py`).",
    ]
    if rows:
        lines += ["", f"Test rows: {_provenance(rows)}."]
    return [*lines, ""]


def benchmarks(record: dict | None) -> list[str]:
    """BENCHMARKS.md: the summary, the protocol, one table per paper table entry, the commands, composition."""
    rows = [] if record is None else record["rows"]
    shown = [r for r in rows if r["condition"] in set(_shown_conditions(rows))]
    lines = _header("gftd benchmarks", shown)
    lines += [
        "Contents: [summary](#summary-test-average-of-the-five-scenes) · [paper tables](#paper-tables-test) · "
        "[protocol](#protocol) · [commands](#commands) · "
        "[composition](#composition-guidance-terms-together-at-their-defaults-val) · "
        "[stress suite](#stress-suite-other-sites-kinds-of-scene-val) · [speed](#speed-2-core-cpu) · "
        f"everything else (superseded rows, the full command list, the evidence behind each choice, the val and "
        f"held-out sweeps, the studies) in {APPENDIX_LINK}.",
        "",
    ]
    figure, figure_commands = fig4()
    if rows:
        lines += summary(rows)
        lines += [
            "## Paper tables (test)",
            "",
            "Only the current configuration's rows: the `default` policy, the `kmeans` selector where it ran, and at "
            f'most one more row; every other variant is in {APPENDIX_LINK}, "All test rows".',
            "",
        ]
        for entry in ENTRIES:
            lines += entry_table(rows, entry)
    lines += figure
    lines += [*PROTOCOL.splitlines(), ""]
    if rows:
        lines += ["Where the rows on this page come from:", "", *provenance_table(rows), ""]
    lines += [
        "## Commands",
        "",
        "The commands that wrote the rows shown above, by row, as recorded (paths relative to the repository "
        "root). A command from before an option existed ran with that time's defaults; the row's name in its table "
        f"says how they differ from today's. Every command behind the test records: {APPENDIX_LINK}.",
        "",
        *shown_commands(rows),
        *([f"- Fig. 4: {'; '.join(f'`{c}`' for c in dict.fromkeys(figure_commands))}"] if figure_commands else []),
        "- this report: `cd benchmarks && python report.py`",
        "",
    ]
    lines += composition()
    lines += stress()
    lines += speed()
    return lines


SPEED_RECORDS = ("startup", "latency", "train_speed_dense")
"""The speed records (``benchmarks/startup.py``, ``latency.py``, ``train_speed.py --dense``), on the 2-core CPU."""


def _source(record: dict) -> str:
    commit = record.get("commit", "not recorded")
    probe = record.get("machine", {}).get("speed_probe")
    speed = f", speed probe {probe['matmul_gflops']:.0f} GFLOP/s" if probe else ""
    return f"`{clean_command(record['command'])}` ({record['date'][:10]}, commit {commit}{speed})"


def plugins_listing_rows(startup: dict) -> list[str]:
    """The ``gftd plugins`` row of the speed table, from the ``startup`` record's rows (``startup.py``)."""
    best = {r["command"]: r["best_s"] for r in startup["rows"]}
    stored, refresh = best["gftd plugins (the stored listing)"], best["gftd plugins --refresh (every plugin imported)"]
    return [
        f"| `gftd plugins`, whole process | {stored:.2f} s from the stored listing, no torch imported "
        f"(`gftd --help` {best['gftd --help']:.2f} s); {refresh:.2f} s with `--refresh`, every plugin imported | "
        "no torch |"
    ]


def _optional_record(name: str) -> dict | None:
    """``results/NAME.json``, or None where it was never written."""
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


EVAL_RECORD = "paper_test_default"
"""The record ``benchmarks/headline.sh`` writes: every `default` headline row, two one-thread processes sampling
alternate batches of each row."""


def evaluation_rows() -> list[str]:
    """The five-scene test evaluation of the `default` policy (its ``pred`` rows in :data:`EVAL_RECORD`): the
    compute seconds of every batch, summed, and half that as the wall time of two processes."""
    record = _optional_record(EVAL_RECORD)
    if record is None:
        return []
    rows = {r["split"]: r for r in record["rows"] if r["condition"] == "pred"}
    if sorted(rows) != sorted(SPLITS):
        return []
    total = sum(r["seconds"] for r in rows.values())
    share = rows["univ"]["seconds"] / total
    return [
        f"| five-scene K = 20 test evaluation, `default` policy: the headline run (`pred` rows of `{EVAL_RECORD}`) "
        f"| {total:.0f} s of batch compute summed, {total / 2:.0f} s a process on two one-thread processes, UNIV "
        f"{share * 100:.0f} % (`benchmarks/headline.sh`, {record['date'][:10]}, commit {record['commit']})"
        f"{_earlier([record], 'date')} | ≤ 300 s wall |"
    ]


def evaluation_wall_rows() -> list[str]:
    """The same evaluation timed end to end (``speed.py --full``: the ``default`` policy's ``pred`` row as
    ``headline.sh`` runs it, one-thread shard processes and the composing run); none without the record's
    ``full`` block, where it timed another configuration or the earlier bundled models."""
    full = (_optional_record("speed") or {}).get("full")
    if full is None or full.get("policy") != "default" or _earlier([full], "date"):
        return []
    share = full["univ"]["seconds"] / sum(full[s]["seconds"] for s in SPLITS)
    return [
        f"| the same rows run again to time them, wall clock of the whole run (`speed.py --full`) "
        f"| {full['total_seconds']:.0f} s on "
        f"{full['processes']} one-thread processes and the composing run, UNIV {share * 100:.0f} % of the batch "
        f"seconds, peak RSS {full['peak_rss_mib']:.0f} MiB ({full['date'][:10]}, commit {full['commit']}) | ≤ 300 s |"
    ]


def flop_floor_rows(agents: int = 26) -> list[str]:
    """The guided sampler's time at ``agents`` agents against its FLOP floor (``speed.py``: its FLOPs at the
    matmul rate measured in the same run), issue 24's ≤ 2 x; none without the record."""
    record = _optional_record("speed")
    if record is None:
        return []
    row = next((r for r in record["per_n"] if r["n"] == agents), None)
    if row is None:
        return []
    compiled = (
        f"; {record['matmul_gflops'] / row['compiled_gflops']:.2f} × through `torch.compile` "
        f"(`Sampler(compile=True)`, {row['compiled_gflops']:.1f} GFLOP/s)"
        if "compiled_gflops" in row
        else ""
    )
    return [
        f"| guided sampling against its FLOP floor ({agents} agents, one thread, {record['steps']} steps, `rec`) "
        f"| {record['matmul_gflops'] / row['gflops']:.2f} × eager: {row['gflops']:.1f} GFLOP/s against the "
        f"{record['matmul_gflops']:.1f} GFLOP/s fp32 matmul rate measured in the same run{compiled}; "
        f"{_source(record)}{_earlier([record], 'date')} | ≤ 2 × |"
    ]


def training_ratios(rows: list[dict]) -> str:
    """Each split's training rate over the dense denoiser's (``train_speed.py --dense``), and with ``--compile``
    where the record has it, with the range of its warm-up."""

    def ratios(key: str) -> str:
        return ", ".join(f"{r['split'].upper()} {r[key] / r['dense_windows_per_s']:.2f} ×" for r in rows)

    text = ratios("windows_per_s")
    if all("compiled_windows_per_s" in r for r in rows):
        warm = [r["compile_warmup_s"] for r in rows]
        text = (
            f"eager: {text}; `gftd train --compile`: {ratios('compiled_windows_per_s')}, "
            f"after a warm-up of {min(warm):.0f}-{max(warm):.0f} s"
        )
    return text


LATENCY_ROWS = (
    ("default", False, "≤ 0.1 s at 6, ≤ 0.5 s at 26"),
    ("default", True, "≤ 0.1 s at 6, ≤ 0.5 s at 26"),
    ("fast", False, "-"),
    ("fast", True, "-"),
)
"""The speed table's per-call rows: policy, ``compile`` and issue 24's target; a row the record lacks is left out."""


def speed() -> list[str]:
    """Whole-process time, per-call latency and training throughput against issue 24's targets."""
    paths = [RESULTS / f"{n}.json" for n in SPEED_RECORDS]
    if not all(p.exists() for p in paths):
        return []
    startup, latency, train = (json.loads(p.read_text()) for p in paths)
    best = {r["command"].split(" (")[0]: r["best_s"] for r in startup["rows"]}
    sample, dense = best["gftd sample"], best["dense reference, Alg. 1, all trained steps"]
    torch_import = best["python -c 'import torch'"]
    calls = {
        (r["policy"], r.get("compile", False), r["agents"]): r["best_s"] for r in latency["rows"] if r["threads"] == 2
    }
    lines = [
        "## Speed (2-core CPU)",
        "",
        "Best of several runs on a 2-core x86_64 VM, 2 threads, K = 20; targets from issue 24. The VM's speed drifts "
        "by 20-60 % within hours, so compare figures within one record (each record's note says how quiet it was; "
        "records since 2026-12-24 carry a speed probe, the one-thread rate of a node-layer matmul as they were made).",
        "",
        "| what | measured | target |",
        "|---|---|---|",
        f"| `gftd sample`, whole process (26-agent UNIV window, `rec`) | {sample:.2f} s: {dense / sample:.1f} × the "
        f"dense reference's {dense:.2f} s; `import torch` alone {torch_import:.2f} s "
        "| ≤ 2.5 s, i.e. ≥ 3.4 × the dense reference in the same run |",
    ]
    lines += plugins_listing_rows(startup)
    for policy, compiled, target in LATENCY_ROWS:
        key = (policy, compiled)
        shown = ", ".join(f"{calls[(*key, n)]:.3f} s at {n}" for n in (1, 6, 26, 60) if (*key, n) in calls)
        if shown:
            kind = "`Sampler(compile=True)`" if compiled else "`Sampler`"
            lines.append(f"| per call, kept {kind}, `{policy}` policy | {shown} agents | {target} |")
    lines += flop_floor_rows()
    lines += evaluation_rows()
    lines += evaluation_wall_rows()
    lines += [
        f"| training windows/s against the dense denoiser | {training_ratios(train['rows'])} | ≥ 1.5 × |",
        "",
        "`fast` is 10 steps with the x̂0 clamp (`gftd_core/policies/fast.toml`; docs/choices.md has its accuracy "
        "cost). `Sampler(compile=True)` calls the denoiser through `torch.compile`, timed call by call beside the "
        "eager sampler on the same scenes; its first calls trace and compile (docs/choices.md has the warm-up). "
        "The dense reference is `gftd_core.testing.gat_reference.dense_batched`. Commands: "
        + "; ".join(_source(r) for r in (startup, latency, train))
        + "."
        + _earlier_records([startup, latency, train]),
        "",
    ]
    return lines


def _earlier_records(records: list[dict]) -> str:
    """A sentence naming which of ``records`` timed the earlier bundled models (empty if none did)."""
    old = [clean_command(r["command"]).split(" --")[0] for r in records if _earlier([r], "date")]
    if not old:
        return ""
    return f" Timed with the earlier bundled models (edge width 128, before commit {MODELS_COMMIT}): {', '.join(old)}."


STRESS_RECORDS = ("stress_edge32_a", "stress_edge32_b", "stress_edge32_zara1_seed1", "stress_edge32_all")
"""The stress suite's records of the shipped models at the current default (``benchmarks/stress.py``), a later
record's model replacing an earlier one's: run on the runs' checkpoint files before they were bundled (the same
files; ``stress_edge32_b``'s ``zara1`` is the seed-0 run, replaced by ``stress_edge32_zara1_seed1``).
``stress_default_a``/``_b`` are the width-128 models under the same policy, ``stress_dense`` before the
interaction radius."""


def _stress_cell(case: dict) -> str:
    ours, cv = case["gftd"]["min_jade"], case["cv"]["min_jade"]
    return f"{ours:.3f} ({1 - ours / cv:+.1%})"


def stress() -> list[str]:
    """The stress suite (issue 22): minJADE per model and case, with the gain over constant velocity."""
    records = [
        json.loads((RESULTS / f"{n}.json").read_text()) for n in STRESS_RECORDS if (RESULTS / f"{n}.json").exists()
    ]
    models = {name: row for record in records for name, row in record["models"].items()}
    if not models:
        return []
    cases = list(next(iter(models.values()))["cases"])
    lines = [
        "## Stress suite: other sites' kinds of scene (val)",
        "",
        "`benchmarks/stress.py` transforms each model's val windows the way other recordings differ from ETH/UCY "
        "(its docstring defines the cases) and scores the default policy, K = 20: minJADE in m and, in brackets, "
        "the gain over constant velocity on the same scenes (target ≥ 15 %; and within 5 % of `plain` on the far, "
        "far-standing and rotated cases). Commands: "
        + "; ".join(f"`{clean_command(r['command'])}` ({r['date'][:10]}, commit {r['commit']})" for r in records)
        + ". A `--checkpoint` under `runs/` names the training run whose files were bundled unchanged.",
        "",
        "| case | " + " | ".join(f"`{m}`" for m in models) + " |",
        "|---|" + "---|" * len(models),
    ]
    verdicts = {name: judge(row) for name, row in models.items()}
    for case in cases:
        cells = [
            (_stress_cell(row["cases"][case]) + ("" if verdicts[name][case] else " **missed**"))
            if case in row["cases"]
            else "-"
            for name, row in models.items()
        ]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    lines += ["", *_stress_recheck(), *_stress_before(), ""]
    return lines


STRESS_RECHECK = {
    "the default": "stress_zara1_fast100_default",
    "every window at 50 steps": "stress_zara1_fast100_steps50",
}
"""A missed cell's model and cases on more windows, at the default and with ``--set clean_steps=null``."""


def _stress_recheck() -> list[str]:
    """One paragraph: the missed cell's cases on more windows, under each setting of :data:`STRESS_RECHECK`."""
    paths = {label: RESULTS / f"{name}.json" for label, name in STRESS_RECHECK.items()}
    if not all(p.exists() for p in paths.values()):
        return []
    parts, commands, windows, records = [], [], set(), []
    for label, path in paths.items():
        record = json.loads(path.read_text())
        records.append(record)
        for model, row in record["models"].items():
            cells = ", ".join(f"{case} {_stress_cell(c)}" for case, c in row["cases"].items())
            parts.append(f"{label}, `{model}`: {cells}")
            windows.add(row["windows"])
        commands.append(f"`{clean_command(record['command'])}`")
    earlier = _earlier(records, "date")
    return [
        f"A missed cell on more windows ({', '.join(map(str, sorted(windows)))} a model{earlier}): "
        + "; ".join(parts)
        + ". Commands: "
        + "; ".join(commands)
        + ".",
        "",
    ]


def _stress_before() -> list[str]:
    path = RESULTS / "stress_dense.json"
    if not path.exists():
        return []
    record = json.loads(path.read_text())
    parts = []
    for model, row in record["models"].items():
        cells = ", ".join(f"{case} {_stress_cell(c)}" for case, c in row["cases"].items())
        parts.append(f"`{model}`: {cells}")
    return [
        "Before issue 22 (the dense graph, `--radius 0`; the same windows, minJADE and gain over constant velocity): "
        + "; ".join(parts)
        + f". Command: `{clean_command(record['command'])}`."
    ]


def appendix(record: dict | None) -> list[str]:
    """BENCHMARKS_APPENDIX.md: everything BENCHMARKS.md leaves out."""
    rows = [] if record is None else record["rows"]
    lines = _header("gftd benchmarks: appendix", [])
    lines += [
        "The rows, commands, evidence and studies that [BENCHMARKS.md](BENCHMARKS.md) leaves out; the protocol "
        "and its known exceptions are there. Sections: all test rows with every superseded variant and what each "
        "cost; the headline variants against the paper; every command behind the test records; notes on test runs; "
        "how each setting was chosen; the val and held-out sweeps; composition before issue 19; then one section "
        "per study (`benchmarks/results/*.md`).",
        "",
    ]
    if record is not None:
        lines += section("All test rows", record)
        lines += headline_variants(rows)
        lines += ["## Every command behind the test rows", "", *_command_list(record["commands"]), ""]
        notes = {r["_record"]: r for r in rows}
        notes = sorted({n for n in notes})
        lines += _run_notes(notes)
    lines += [*EVIDENCE.splitlines(), ""]
    lines += val_choices()
    lines += holdout_choices()
    lines += composition_before()
    lines += composition_previous()
    for path in sorted(RESULTS.glob("*.md")):
        if path.stem == FIG4:  # on BENCHMARKS.md
            continue
        body = [strip_paths(line) for line in path.read_text().splitlines()[1:]]
        lines += [f"## {path.stem}", "", *body, ""]
    return lines


def _run_notes(names: list[str]) -> list[str]:
    """The hand-written ``test_runs_note`` of each test record that has one."""
    out = []
    for name in names:
        record = json.loads((RESULTS / f"{name}.json").read_text())
        if record.get("test_runs_note"):
            runs = record["test_runs"]
            runs = ", ".join(f"{k.upper()} {v}" for k, v in runs.items()) if isinstance(runs, dict) else runs
            out.append(f"- `{name}`: test runs {runs}. {record['test_runs_note']}")
    return ["## Notes on test runs", "", *out, ""] if out else []


def main() -> None:
    record = merged("test")
    OUT.write_text("\n".join(benchmarks(record)) + "\n")
    APPENDIX.write_text("\n".join(appendix(record)) + "\n")
    print(f"wrote {OUT} and {APPENDIX}")


if __name__ == "__main__":
    main()
