"""``gftd bench paper``: the paper's tables over a policy, written as the records the report reads."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from conftest import run_cli

from gftd_core.bench import CONDITIONS, add_row, condition_guidance, machine
from gftd_core.host import compiling

SCHEMA = {"condition", "table", "split", "guidance", "corruption", "seconds", "temperature", "agent_frame", "metrics"}
"""Row keys ``benchmarks/paper.py`` writes and ``benchmarks/report.py`` reads (among others)."""


def _bench(tiny_checkpoint: Path, out: Path, policy: str, capsys: pytest.CaptureFixture[str], *extra: str) -> dict:
    root = tiny_checkpoint.parents[1] / "eth_ucy"
    code, stdout, err = run_cli(
        [
            "bench", "paper", "--policy", policy, "--part", "val", "--splits", "eth",
            "--conditions", "pred,missing0.5", "--limit", "2", "--samples", "3",
            "--checkpoint", str(tiny_checkpoint), "--data-root", str(root), "--out", str(out),
            "--name", f"paper_val_{policy}", *extra,
        ],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert f"wrote {out / f'paper_val_{policy}.json'}" in stdout
    return json.loads((out / f"paper_val_{policy}.json").read_text())


def test_bench_paper_writes_one_row_per_condition_and_split(tiny_checkpoint, tmp_path, capsys):
    record = _bench(tiny_checkpoint, tmp_path, "default", capsys)
    assert {"command", "commit", "machine", "date", "part", "samples", "limit", "agent_frame"} <= set(record)
    assert record["part"] == "val" and record["policy"] == "default" and record["limit"] == 2
    assert record["command"].startswith("gftd bench paper --policy default --part val")
    assert str(tmp_path) not in record["command"]  # no folder of this machine
    rows = {(r["condition"], r["split"]): r for r in record["rows"]}
    assert set(rows) == {("pred", "eth"), ("missing0.5", "eth")}
    for row in rows.values():
        assert SCHEMA <= set(row) and row["policy"] == "default" and "test_runs" not in row
        assert row["metrics"]["windows"] == 2 and "min_col_pred" in row["metrics"]
        assert row["cv"]["windows"] == 2
    assert rows["pred", "eth"]["guidance"] == CONDITIONS["pred"].guidance
    params = rows["pred", "eth"]["guidance_params"]
    assert [name for name, _ in params] == ["gauss"] and params[0][1]["weight"] == 0.05
    assert "floor" in params[0][1]  # every parameter, the defaults filled in
    assert rows["missing0.5", "eth"]["corruption"] == "missing:ratio=0.5"


def test_the_paper_preset_samples_the_papers_own_guidance(tiny_checkpoint, tmp_path, capsys):
    record = _bench(tiny_checkpoint, tmp_path, "paper", capsys)
    rows = {r["condition"]: r for r in record["rows"]}
    assert rows["pred"]["guidance"] == "rec" and rows["pred"]["agent_frame"] == "observed"
    assert rows["pred"]["temperature"] == 1.0 and rows["pred"]["policy"] == "paper"
    assert condition_guidance(CONDITIONS["repaint"], "paper").guidance == "rec,repaint"
    assert condition_guidance(CONDITIONS["repaint"], "default") == CONDITIONS["repaint"]
    assert condition_guidance(CONDITIONS["goal"], "paper").guidance == "rec,goal:clearance=0"  # the paper's term


def test_set_and_select_change_the_policy_of_every_row(tiny_checkpoint, tmp_path, capsys):
    extra = ("--set", "temperature=1.0", "--select", "kmeans:candidates=4")
    record = _bench(tiny_checkpoint, tmp_path, "default", capsys, *extra)
    assert record["command"].startswith(
        "gftd bench paper --policy default --set temperature=1.0 --select kmeans:candidates=4 --part val"
    )
    assert record["settings"]["temperature"] == 1.0 and record["settings"]["select"] == "kmeans:candidates=4"
    assert all(r["select"] == "kmeans:candidates=4" for r in record["rows"])
    # rows of their own: the report must not merge them into the policy's plain rows of the same condition
    assert {r["condition"] for r in record["rows"]} == {
        f"{c}@temperature=1.0@select=kmeans:candidates=4" for c in ("pred", "missing0.5")
    }
    code, _, err = run_cli(["bench", "paper", "--name", "paper_val_x", "--set", "guidance=rec"], capsys)
    assert code == 2 and "--set guidance: each table condition samples its own guidance" in err


@pytest.mark.usefixtures("fresh_dynamo")
def test_compile_samples_the_eager_rows_in_journals_of_their_own(tiny_checkpoint, tmp_path, capsys, monkeypatch):
    """``--compile`` reaches the predictor (dynamo's cheap ``eager`` backend here), says so in the rows and the
    command, and refuses to resume an eager run's batches: the two agree to float rounding only."""
    monkeypatch.setattr(compiling, "BACKEND", "eager")
    eager = _bench(tiny_checkpoint, tmp_path, "default", capsys)
    args = ["bench", "paper", "--part", "val", "--splits", "eth", "--conditions", "pred", "--limit", "2"]
    args += ["--checkpoint", str(tiny_checkpoint), "--data-root", str(tiny_checkpoint.parents[1] / "eth_ucy")]
    args += ["--out", str(tmp_path), "--name", "paper_val_default", "--samples", "3"]
    assert run_cli([*args, "--shard", "0/2"], capsys)[0] == 0  # an eager run's journal, left unfinished
    code, _, err = run_cli([*args, "--compile"], capsys)
    assert code != 0 and "differs in compile" in err and len(err.strip().splitlines()) == 1
    shutil.rmtree(tmp_path / "journal")
    traced = _bench(tiny_checkpoint, tmp_path, "default", capsys, "--compile")
    assert traced["command"].endswith("--compile --name paper_val_default")
    assert "--compile" not in eager["command"]
    rows = [r for r in traced["rows"] if r["compile"]]
    assert len(rows) == len(eager["rows"]) == 2 and not any(r["compile"] for r in eager["rows"])
    for want, got in zip(eager["rows"], rows, strict=True):
        for key in ("min_jade", "min_jfde"):
            assert got["metrics"][key] == pytest.approx(want["metrics"][key], rel=1e-4, abs=1e-5)


def test_records_carry_a_speed_probe_and_keep_the_thread_count():
    """Every record's machine says how fast it ran then; probing on one thread leaves the caller's count."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        probe = machine()["speed_probe"]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert set(probe) == {"matmul_gflops", "sigmoid_gvalues"} and all(v > 0 for v in probe.values())


def test_test_rows_count_their_runs():
    record: dict = {"rows": [{"condition": "pred", "split": "eth"}]}  # a row from before the count: unknown
    assert add_row(record, {"condition": "pred", "split": "eth"}, "test")["test_runs"] is None
    assert add_row(record, {"condition": "goal", "split": "eth"}, "test")["test_runs"] == 1
    assert add_row(record, {"condition": "goal", "split": "eth"}, "test")["test_runs"] == 2
    assert "test_runs" not in add_row(record, {"condition": "goal", "split": "eth"}, "val")
    assert len(record["rows"]) == 2


@pytest.mark.parametrize(
    "args,match",
    [(["--conditions", "tableV"], "--conditions"), (["--splits", "mars"], "--splits"), (["--part", "train"], "--part")],
)
def test_bad_choices_are_one_line_errors(args, match, tmp_path, capsys):
    code, _, err = run_cli(["bench", "paper", "--name", "x", "--out", str(tmp_path), *args], capsys)
    assert code != 0 and match in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
