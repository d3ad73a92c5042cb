"""Per-file metrics of an evaluation: the rows ``gftd eval`` prints under its totals.

Each file's metrics are those of :func:`~gftd_core.eval.evaluation.evaluate` computed over that
file's windows only (joint metrics: the mean over its windows; marginal ones: agent-weighted), so
the windows-weighted mean of the files' minJADE is the total's.
"""

from __future__ import annotations

from gftd_core.eval.evaluation import EvalResult, _metrics


def metrics_by_file(result: EvalResult) -> dict[str, dict[str, float]]:
    """``{file: metrics}`` for each file (window ``scene``) of ``result``, in order of first window."""
    groups: dict[str, list[int]] = {}
    for index, window in enumerate(result.windows):
        groups.setdefault(window.scene, []).append(index)
    return {
        scene: _metrics({key: values[indices] for key, values in result.per_window.items()})
        for scene, indices in groups.items()
    }
