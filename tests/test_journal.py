"""Evaluation journals: a stopped evaluation resumes where it stopped, independent shards share one."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_cli
from test_evaluation import linear_window

from gftd_core.data.batching import Batch
from gftd_core.eval.evaluation import evaluate
from gftd_core.eval.journal import Journal
from gftd_core.host.errors import DataError


class Noisy:
    """Samples drawn from the batch's generator (so they depend on its seed), counting its calls;
    raises on call ``stop_at`` (a process killed mid-evaluation)."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.calls, self.stop_at = 0, stop_at

    def predict(self, batch: Batch, samples: int, generator: torch.Generator) -> torch.Tensor:
        self.calls += 1
        if self.calls == self.stop_at:
            raise KeyboardInterrupt
        shape = (batch.size, samples, batch.max_agents, 12, 2)
        noise = torch.randn(shape, generator=generator, dtype=batch.future.dtype)
        return batch.future.unsqueeze(1) + 0.3 * noise


WINDOWS = [linear_window(n, frame=70 + 10 * i) for i, n in enumerate([1, 2, 3, 2, 4, 1, 3])]
KEY = {"row": "pred", "commit": "abc"}


def _run(predictor: Noisy, journal: Journal | None = None, shard: tuple[int, int] = (0, 1)) -> dict[str, float]:
    return evaluate(predictor, WINDOWS, samples=4, seed=5, batch_size=2, shard=shard, journal=journal).metrics


def test_a_stopped_evaluation_resumes_with_the_same_metrics(tmp_path: Path) -> None:
    plain = _run(Noisy())
    with pytest.raises(KeyboardInterrupt):
        _run(Noisy(stop_at=3), Journal(tmp_path, KEY))
    assert len(list(tmp_path.glob("batch_*.npz"))) == 2  # the two batches that finished
    assert not list(tmp_path.glob(".*tmp*"))
    resumed = Noisy()
    result = evaluate(resumed, WINDOWS, samples=4, seed=5, batch_size=2, journal=Journal(tmp_path, KEY))
    assert result.metrics == plain
    assert resumed.calls == 2 and result.resumed_batches == 2  # four batches in all
    assert result.seconds > 0


def test_independent_shards_fill_one_journal(tmp_path: Path) -> None:
    plain = _run(Noisy())
    first, second = Noisy(), Noisy()
    _run(first, Journal(tmp_path, KEY), shard=(0, 2))
    _run(second, Journal(tmp_path, KEY), shard=(1, 2))
    assert first.calls == 2 and second.calls == 2
    composer = Noisy()
    assert _run(composer, Journal(tmp_path, KEY)) == plain
    assert composer.calls == 0


def test_a_journal_of_another_run_is_refused(tmp_path: Path) -> None:
    _run(Noisy(), Journal(tmp_path, KEY))
    with pytest.raises(DataError, match="journal of another run \\(differs in commit\\)"):
        _run(Noisy(), Journal(tmp_path, {**KEY, "commit": "def"}))
    with pytest.raises(DataError, match="differs in seed"):
        evaluate(Noisy(), WINDOWS, samples=4, seed=6, batch_size=2, journal=Journal(tmp_path, KEY))
    with pytest.raises(DataError, match="differs in batches, windows, windows_sha256"):
        evaluate(Noisy(), WINDOWS[:-1], samples=4, seed=5, batch_size=2, journal=Journal(tmp_path, KEY))


def test_an_unreadable_entry_is_a_one_line_error(tmp_path: Path) -> None:
    _run(Noisy(), Journal(tmp_path, KEY))
    entry = sorted(tmp_path.glob("batch_*.npz"))[1]
    entry.write_bytes(b"not a zip")
    with pytest.raises(DataError, match=f"{entry.name}: unreadable journal entry"):
        _run(Noisy(), Journal(tmp_path, KEY))


def test_keeping_predictions_needs_no_journal(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="journal"):
        evaluate(Noisy(), WINDOWS, samples=2, keep_predictions=True, journal=Journal(tmp_path, KEY))


def _bench(tiny_checkpoint: Path, out: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str, str]:
    root = tiny_checkpoint.parents[1] / "eth_ucy"
    return run_cli(
        [
            "bench", "paper", "--part", "val", "--splits", "eth", "--conditions", "pred", "--limit", "3",
            "--samples", "2", "--checkpoint", str(tiny_checkpoint), "--data-root", str(root), "--out", str(out),
            "--name", "paper_val_j", *extra,
        ],
        capsys,
    )  # fmt: skip


def test_bench_shards_then_composes_the_same_row(tiny_checkpoint: Path, tmp_path: Path, capsys) -> None:
    code, _, err = _bench(tiny_checkpoint, tmp_path / "plain", capsys)
    assert code == 0, err
    plain = json.loads((tmp_path / "plain" / "paper_val_j.json").read_text())["rows"][0]
    assert not (tmp_path / "plain" / "journal" / "paper_val_j" / "pred@eth").exists()  # removed with the row
    out = tmp_path / "sharded"
    for share in ("0/2", "1/2"):
        code, stdout, err = _bench(tiny_checkpoint, out, capsys, "--shard", share)
        assert code == 0, err
        assert "run again without --shard" in stdout and not (out / "paper_val_j.json").exists()
    code, _, err = _bench(tiny_checkpoint, out, capsys)
    assert code == 0, err
    row = json.loads((out / "paper_val_j.json").read_text())["rows"][0]
    assert row["metrics"] == plain["metrics"] and row["cv"] == plain["cv"]
    assert row["resumed_batches"] >= 1 and plain["resumed_batches"] == 0
    assert not list((out / "journal" / "paper_val_j").iterdir())


@pytest.mark.parametrize("share", ["2/2", "a/b", "1", "-1/2"])
def test_a_bad_shard_is_a_one_line_error(share: str, tmp_path: Path, capsys) -> None:
    code, _, err = run_cli(["bench", "paper", "--name", "x", "--out", str(tmp_path), "--shard", share], capsys)
    assert code == 2 and "--shard" in err and len(err.strip().splitlines()) == 1


def test_entries_hold_the_per_window_values(tmp_path: Path) -> None:
    journal = Journal(tmp_path, KEY)
    journal.open({"windows": 2})
    journal.save(0, [0, 1], {"min_jade": np.array([0.1, 0.2])}, 1.5)
    values, seconds = journal.load(0, [0, 1])
    assert seconds == 1.5 and values["min_jade"].tolist() == [0.1, 0.2]
    assert journal.load(1, [2]) is None
    with pytest.raises(DataError, match="other windows"):
        journal.load(0, [1, 2])


def test_uncommitted_changes_are_part_of_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from gftd_core.bench import uncommitted_changes

    monkeypatch.chdir(tmp_path)
    assert uncommitted_changes() is None  # not a repository
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*git, "init", "-q"], check=True)
    (tmp_path / "a.py").write_text("x = 1\n")
    subprocess.run([*git, "add", "a.py"], check=True)
    subprocess.run([*git, "commit", "-qm", "a"], check=True)
    assert uncommitted_changes() is None
    (tmp_path / "a.py").write_text("x = 2\n")
    first = uncommitted_changes()
    (tmp_path / "a.py").write_text("x = 3\n")
    assert first is not None and uncommitted_changes() not in (None, first)


def test_result_records_leave_the_code_clean(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A record a run writes under benchmarks/results changes neither ``+dirty`` nor the journal key."""
    from gftd_core.bench import commit, uncommitted_changes

    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    records = tmp_path / "benchmarks" / "results"
    records.mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    subprocess.run([*git, "init", "-q"], check=True)
    (tmp_path / "a.py").write_text("x = 1\n")
    (records / "r.json").write_text("{}\n")
    subprocess.run([*git, "add", "a.py", "benchmarks/results/r.json"], check=True)
    subprocess.run([*git, "commit", "-qm", "a"], check=True)
    (records / "r.json").write_text('{"rows": []}\n')
    monkeypatch.chdir(records.parent)  # benchmark scripts run from benchmarks/
    assert not commit().endswith("+dirty") and uncommitted_changes() is None
    (tmp_path / "a.py").write_text("x = 2\n")
    assert commit().endswith("+dirty") and uncommitted_changes() is not None
