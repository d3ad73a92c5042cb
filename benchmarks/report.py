"""Build BENCHMARKS.md from benchmarks/results/*.json (never edit BENCHMARKS.md by hand).

python benchmarks/report.py            # writes ../BENCHMARKS.md
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from composition import FAR
from paper import CONDITIONS

from gftd_core.data.root import SPLITS
from gftd_core.predict.policy import SamplingPolicy
from gftd_guidance.terms import GoalParams

RESULTS = Path(__file__).resolve().parent / "results"
OUT = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"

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
exact sampler's row (run under the previous frame rule), and rows summarising more samples by K (``KMEANS``).
At 75 % missing the previous frame rule's row stands
for the current one: no window there has the 4 observed frames the noise estimate needs, so the rules agree."""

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


PROTOCOL = """## Protocol

Models: the bundled checkpoints (`gftd_core/checkpoints/<split>/`, one per held-out scene, selected by val
ε-loss). Every choice was made on `val` (table "Choices made on val" below); `test` only reports:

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
  made on held-out scenes"; the ETH test part is never read). Single-agent windows, 100 per scene
  (`holdout_*_temperature_fine`): minJADE 0.149 / 0.135 / 0.137 / 0.145 on HOTEL and 0.263 / 0.251 /
  0.231 / 0.255 on ZARA at 0.75 / 0.9 / 1 / 1.1; windows of 2 agents or more kept 0.75 (2-3 agents:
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


def summary(rows: list[dict]) -> list[str]:
    """One line per paper table entry: our headline row's average against the paper's and the target."""
    out = [
        "## Summary: test averages against the paper",
        "",
        "The headline rows of each entry, at the current defaults and (`@exact`) with the exact sampler of Alg. 1",
        "(tables below for every scene and variant), and for Table I with the `kmeans` selector (`@select=...`: the",
        "means of 20 k-means clusters of 60 samples, beyond Alg. 1); within 5 % means minJADE at most 1.05 x the",
        "paper's.",
        "",
        "| table | row | ours | paper | within 5 % | target | target met |",
        "|---|---|---|---|---|---|---|",
    ]
    for table, labels, target in HEADLINE:
        found = [(c, _average({s: r["metrics"] for s, r in _by_split(rows, c).items()})) for c in labels]
        for condition, ours in [(c, avg) for c, avg in found if avg is not None]:
            paper = PAPER[condition.split("@")[0]][-1]
            near = "yes" if ours[0] <= 1.05 * paper[0] else "no"
            met = "-" if target is None else ("yes" if ours[0] <= target[0] and ours[1] <= target[1] else "no")
            goal = "-" if target is None else f"≤ {target[0]:.3f} / {target[1]:.3f}"
            out.append(
                f"| {table} | `{condition}` | {ours[0]:.3f} / {ours[1]:.3f} | {paper[0]:.3f} / {paper[1]:.3f} | "
                f"{near} | {goal} | {met} |"
            )
    out += [
        "",
        "Table II: `goal` is the paper's method, the soft attraction term (an energy with a 0.1 m tolerance, "
        "docs/guidance.md); `goalpin` projects the endpoint onto the goal after every step, so its final error is "
        "zero by construction: a hard conditioner, not the paper's result.",
    ]
    return [*out, ""]


def section(name: str, record: dict) -> list[str]:
    rows = record["rows"]
    out = [
        f"## {name}: part `{record['part']}`",
        "",
        f"Command `{record['command']}` at commit {record['commit']} on {record['date']}; "
        f"{record['machine']['cpu_count']} cores ({record['machine']['processor']}), torch "
        f"{record['machine']['torch']}; K = {record['samples']}, "
        f"steps = {record['steps'] or 'model default'}, "
        f"window subset = {record['limit'] or 'all'}.",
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
    return label[len(row["condition"]) :] + _frame_rule_label(row, frame) + _guidance_label(row)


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


def merged(part: str) -> dict | None:
    """All ``paper_<part>*.json`` records merged: rows by condition and split, newest wins."""
    records = [json.loads(p.read_text()) for p in sorted(RESULTS.glob(f"paper_{part}*.json"))]
    records = [rec for rec in records if any(r["table"] in TITLES for r in rec["rows"])]  # Fig. 4: its own page
    if not records:
        return None
    for rec in records:  # written before agent frames were an option: the observed frame, a row of its own
        if "agent_frame" not in rec:
            for r in rec["rows"]:
                r["condition"] = r["condition"] if "@" in r["condition"] else f"{r['condition']}@observed"
        for r in rec["rows"]:
            r["condition"] = _without_current_guidance_tag(r)
            r["condition"] += _legacy_label(r, r.get("agent_frame", rec.get("agent_frame")))
    rows = {(r["condition"], r["split"]): r for rec in sorted(records, key=lambda x: x["date"]) for r in rec["rows"]}
    newest = max(records, key=lambda x: x["date"])
    commands = sorted({r.get("command", rec["command"]) for rec in records for r in rec["rows"]})
    return {**newest, "command": "`; `".join(commands), "rows": list(rows.values())}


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
        "scored on them (their `train` and `val` files); the split's own `test` part is never read.",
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
    records = {s: RESULTS / f"composition_val_{s}.json" for s in COMPOSITION_STEPS}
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
    for steps, record in records.items():
        out += [
            f"### {steps} steps",
            "",
            f"Command `{record['command']}` at commit {record['commit']} on {record['date']}.",
            "",
            *composition_table(record),
            "",
        ]
    before = RESULTS / "composition_val_50_before.json"
    if before.exists():
        record = json.loads(before.read_text())
        out += [
            "### Before: the previous terms (an unsquared goal norm and a constant step), 50 steps",
            "",
            f"`{record['command']}` at commit {record['commit']}, {record['date']}: `benchmarks/composition.py` "
            "copied into a checkout of that commit (the code before issue 19) as `composition_before.py`, without "
            "the `SamplerOptions(line_search=...)` argument that code lacks.",
            "",
            *composition_table(record),
            "",
        ]
    return out


def main() -> None:
    lines = [
        "# gftd benchmarks",
        "",
        "Generated by `python benchmarks/report.py` from `benchmarks/results/*.json`; "
        "every number below was written by a committed script (minJADE / minJFDE in metres, "
        "best of K joint samples, as defined in `gftd_core/eval/metrics.py`).",
        "",
    ]
    lines.append(PROTOCOL)
    record = merged("test")
    if record is not None:
        lines += summary(record["rows"])
    lines += composition()
    if record is not None:
        lines += section("paper tables, test", record)
    lines += val_choices()
    lines += holdout_choices()
    for path in sorted(RESULTS.glob("*.md")):
        lines += [f"## {path.stem}", "", *path.read_text().splitlines()[1:], ""]
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
