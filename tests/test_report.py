"""benchmarks/report.py: BENCHMARKS.md's first screen holds the summary, its tables stay short, no machine paths."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
report = pytest.importorskip("report")


@pytest.fixture(scope="module")
def record():
    found = report.merged("test")
    if found is None:
        pytest.skip("no committed test records")
    return found


@pytest.fixture(scope="module")
def page(record) -> list[str]:
    return report.benchmarks(record)


def _tables(lines: list[str], start: str, end: str) -> list[list[str]]:
    """The method rows of every table between the headings ``start`` and ``end``."""
    body = lines[lines.index(start) : lines.index(end)]
    tables, current = [], None
    for line in body:
        if line.startswith("| method |"):
            current = []
            tables.append(current)
        elif line.startswith("|---"):
            continue
        elif current is not None and line.startswith("| "):
            current.append(line)
        else:
            current = None
    return tables


def test_the_summary_is_on_the_first_screen(page):
    first = page[:40]
    heading = next(i for i, line in enumerate(first) if line.startswith("## Summary"))
    assert any("`default` policy" in line for line in first[heading:])
    assert any(line.startswith("| target") for line in first[heading:]), "the summary table ends past line 40"
    assert page[0] == "# gftd benchmarks" and any(line.startswith("Test rows: K = ") for line in first)


def test_no_paper_table_has_more_than_five_method_rows(page):
    tables = _tables(page, "## Paper tables (test)", "## Protocol")
    assert tables, "no paper table on BENCHMARKS.md"
    assert all(len(rows) <= report.MAX_METHOD_ROWS for rows in tables), [len(r) for r in tables]
    assert all(rows[-1].startswith("| paper |") for rows in tables)


def test_no_superseded_label_on_the_paper_tables(page):
    tables = _tables(page, "## Paper tables (test)", "## Protocol")
    assert not any(tag in row for rows in tables for row in rows for tag in ("@curve-off", "@J4", "@fullJ", "@rec"))


def test_no_machine_paths(record, page):
    text = "\n".join(page + report.appendix(record))
    assert str(ROOT) not in text and f"{ROOT.parent}/" not in text


def test_every_test_row_is_in_the_appendix(record):
    text = "\n".join(report.appendix(record))
    missing = {r["condition"] for r in record["rows"]} - set(re.findall(r"^\| gftd `[^`]*` \(([^)]*)\)", text, re.M))
    assert not missing


def test_within_five_percent_needs_both_metrics():
    assert report._within((0.40, 0.78), (0.395, 0.752))
    assert not report._within((0.40, 0.80), (0.395, 0.752))
    assert not report._within((0.42, 0.70), (0.395, 0.752))


def test_commands_lose_machine_paths():
    command = f"python {ROOT}/benchmarks/paper.py --part test --name x"
    assert report.clean_command(command) == "python benchmarks/paper.py --part test --name x"
    assert report.clean_command("python /elsewhere/repo/benchmarks/paper.py --name x") == (
        "python benchmarks/paper.py --name x"
    )
    assert report.clean_command("python paper.py --name x") == "python benchmarks/paper.py --name x"
    kept = "python paper.py --checkpoint ../runs/{split}/best"
    assert report.clean_command(kept) == kept


def test_the_evaluation_row_halves_the_summed_batch_seconds(tmp_path, monkeypatch):
    rows = [{"condition": "pred", "split": s, "seconds": 100.0} for s in report.SPLITS]
    rows[2]["seconds"] = 400.0  # UNIV: 400 of 800
    rows.append({"condition": "goal", "split": "eth", "seconds": 5000.0})
    record = {"rows": rows, "date": "2026-12-24T00:00:00+00:00", "commit": "abc1234"}
    (tmp_path / f"{report.EVAL_RECORD}.json").write_text(json.dumps(record))
    monkeypatch.setattr(report, "RESULTS", tmp_path)
    (line,) = report.evaluation_rows()
    assert "| 800 s of batch compute summed, 400 s a process on two one-thread processes, UNIV 50 %" in line
    del rows[0]
    (tmp_path / f"{report.EVAL_RECORD}.json").write_text(json.dumps(record))
    assert report.evaluation_rows() == []  # a scene missing: no row


def _speed_record(tmp_path, full: dict) -> None:
    (tmp_path / "speed.json").write_text(json.dumps({"per_n": [], "full": full}))


def test_the_wall_clock_row_shows_only_a_default_policy_run_of_the_current_models(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "RESULTS", tmp_path)
    assert report.evaluation_wall_rows() == []  # no record
    full = {s: {"seconds": 10.0} for s in report.SPLITS} | {"univ": {"seconds": 60.0}}
    full |= {"total_seconds": 191.4, "processes": 2, "peak_rss_mib": 494.0, "commit": "abc1234"}
    _speed_record(tmp_path, full | {"date": "2026-12-24T16:30:00+00:00"})
    assert report.evaluation_wall_rows() == []  # a policy-free paper.py run (records before the policy)
    _speed_record(tmp_path, full | {"date": "2026-12-24T16:30:00+00:00", "policy": "default"})
    (line,) = report.evaluation_wall_rows()
    assert "| 191 s on 2 one-thread processes and the composing run, UNIV 60 % of the batch seconds" in line
    assert line.endswith("| ≤ 300 s |")
    _speed_record(tmp_path, full | {"date": "2026-12-13T15:00:00+00:00", "policy": "default"})
    assert report.evaluation_wall_rows() == []  # timed the earlier bundled models


def test_the_flop_floor_row_shows_the_compiled_ratio_where_the_record_has_it(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "RESULTS", tmp_path)
    assert report.flop_floor_rows() == []  # no record
    row = {"n": 26, "gflops": 25.0}
    record = {"per_n": [row], "steps": 50, "matmul_gflops": 50.0, "command": "python speed.py --threads 1"}
    record |= {"date": "2026-12-24T17:00:00+00:00", "commit": "abc1234", "machine": {}}
    (tmp_path / "speed.json").write_text(json.dumps(record))
    (line,) = report.flop_floor_rows()
    assert "| 2.00 × eager: 25.0 GFLOP/s against the 50.0 GFLOP/s" in line and "compile" not in line
    row["compiled_gflops"] = 40.0
    (tmp_path / "speed.json").write_text(json.dumps(record))
    (line,) = report.flop_floor_rows()
    assert "; 1.25 × through `torch.compile` (`Sampler(compile=True)`, 40.0 GFLOP/s);" in line
    assert line.endswith("| ≤ 2 × |")
