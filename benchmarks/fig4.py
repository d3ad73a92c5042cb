"""Paper Fig. 4: GFTD versus GFTD + RePaint as the history noise σ grows (test, five scenes).

Reads the ``fig4_*`` rows of ``benchmarks/results/paper_test_fig4_defaults.json`` (written by
``paper.py --conditions fig4_gftd_0.0,...,fig4_repaint_0.2 --name paper_test_fig4_defaults``) and writes
``benchmarks/results/fig4.png`` and ``fig4.md``: minJADE and minJFDE averaged over the scenes
at each σ, with the constant-velocity baseline under the same noise.

    python benchmarks/fig4.py
"""

from __future__ import annotations

import json
import re
from collections import defaultdict

import _record
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SOURCE = _record.RESULTS / "paper_test_fig4_defaults.json"
METHODS = {"gftd": "GFTD", "repaint": "GFTD + RePaint"}
ROW = r"fig4_(gftd|repaint)_([0-9.]+)"
"""The rows ``paper.py`` writes for Fig. 4 at the current defaults (the predictor's temperature rules); rows
with a tag (``@T1``: temperature 1 for every window, the previous default) are not plotted. The previous
file, ``paper_test_fig4.json``, keeps the ``@T1`` rows and, unlabelled, older ones from before that label."""


def curves(rows: list[dict]) -> dict[str, dict[float, dict[str, float]]]:
    """``{method: {σ: {metric: mean over scenes}}}``, methods ``gftd``, ``repaint`` and ``cv``."""
    sums: dict[str, dict[float, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        match = re.fullmatch(ROW, row["condition"])
        if match:
            sums[match[1]][float(match[2])].append(row["metrics"])
            if match[1] == "gftd":
                sums["cv"][float(match[2])].append(row["cv"])
    return {
        method: {
            sigma: {k: sum(m[k] for m in ms) / len(ms) for k in ("min_jade", "min_jfde")} | {"scenes": len(ms)}
            for sigma, ms in sorted(by_sigma.items())
        }
        for method, by_sigma in sums.items()
    }


def method_names(rows: list[dict]) -> dict[str, str]:
    """Each method's legend name with the guidance its plotted rows used, e.g. ``GFTD (gauss:weight=0.1)``."""
    used: dict[str, set[str]] = defaultdict(set)
    for row in rows:
        match = re.fullmatch(ROW, row["condition"])
        if match:
            used[match[1]].add(row["guidance"])
    return {m: f"{name} ({' / '.join(sorted(used[m]))})" for m, name in METHODS.items()}


def main() -> None:
    record = json.loads(SOURCE.read_text())
    data = curves(record["rows"])
    names = method_names(record["rows"])
    commands = "`; `".join(sorted({r.get("command", record["command"]) for r in record["rows"]}))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), dpi=110)
    for ax, metric, label in zip(axes, ("min_jade", "min_jfde"), ("minJADE (m)", "minJFDE (m)"), strict=True):
        for method, name in (*names.items(), ("cv", "constant velocity")):
            sigmas = list(data[method])
            ax.plot(sigmas, [data[method][s][metric] for s in sigmas], "o-" if method != "cv" else "s--", label=name)
        ax.set_xlabel("history noise σ (m)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Fig. 4: average over scenes, test, K = {record['samples']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(_record.RESULTS / "fig4.png")
    lines = [
        "# Fig. 4: noise sweep",
        "",
        f"From `{commands}` (the last at {record['commit']} on {record['date']}; window subset per scene: "
        f"{record['limit'] or 'all'}); plotted by `python benchmarks/fig4.py`.",
        "",
        "![Fig. 4](benchmarks/results/fig4.png)",
        "",
        "| σ (m) | " + " | ".join([*names.values(), "constant velocity"]) + " | scenes |",
        "|---|---|---|---|---|",
    ]
    for sigma in data["gftd"]:
        cells = [
            f"{data[m][sigma]['min_jade']:.3f} / {data[m][sigma]['min_jfde']:.3f}" if sigma in data[m] else "-"
            for m in (*METHODS, "cv")
        ]
        lines.append(f"| {sigma:g} | " + " | ".join(cells) + f" | {data['gftd'][sigma]['scenes']} |")
    (_record.RESULTS / "fig4.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {_record.RESULTS / 'fig4.png'} and fig4.md")


if __name__ == "__main__":
    main()
