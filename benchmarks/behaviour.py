"""Behaviour fingerprint of the package: four outputs that a refactor must leave identical (issue 20).

    python benchmarks/behaviour.py --name behaviour_before        # record
    python benchmarks/behaviour.py --check behaviour_before       # record again and compare to the digit

The four: ``gftd eval --method gftd --split hotel --part val --limit 60 --json``, the same with
``--guidance rec,repaint``, bare ``gftd sample`` (the bundled demo scene) written as JSON, and the
mean loss of one training epoch on a fixed seed (HOTEL, one thread). The evaluations read val: records
before ``behaviour_session3_end`` scored the first 60 HOTEL test windows (``--part`` defaulted to test),
which a fingerprint has no reason to look at. Every command runs in a
subprocess on one thread, so the record is the CLI's output as a user gets it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import _record

EVAL = [
    "gftd",
    "eval",
    "--method",
    "gftd",
    "--split",
    "hotel",
    "--part",
    "val",
    "--limit",
    "60",
    "--threads",
    "1",
    "--json",
]
TRAIN_SETTINGS = ["--set", "threads=1", "--set", "seed=0", "--set", "max_agents_per_batch=256"]


def _run(command: list[str]) -> str:
    root = _record.data_root()
    env = {**os.environ, **({"GFTD_DATA_ROOT": root} if root else {})}
    done = subprocess.run(command, capture_output=True, text=True, check=False, env=env)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    return done.stdout


def _json_tail(text: str) -> dict:
    """The JSON object a ``--json`` command printed last."""
    return json.loads(text[text.index("{") :])


def _train_loss(workdir: Path) -> dict[str, str]:
    """The epoch line of the training log, ``key=value`` fields but the wall time."""
    out = workdir / "run"
    _run(["gftd", "train", "--split", "hotel", "--epochs", "1", "--out", str(out), "--no-progress", *TRAIN_SETTINGS])
    [line] = [line for line in (out / "train.log").read_text().splitlines() if " epoch=" in line]
    fields = dict(item.split("=", 1) for item in line.split() if "=" in item)
    return {k: v for k, v in fields.items() if k != "seconds"}


def fingerprint() -> dict:
    """The four outputs, as strings and parsed JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        sample = work / "sample.json"
        _run(["gftd", "sample", "--out", str(sample), "--no-progress"])
        return {
            "eval": _json_tail(_run(EVAL)),
            "eval_repaint": _json_tail(_run([*EVAL, "--guidance", "rec,repaint"])),
            "sample": json.loads(sample.read_text()),
            "train_epoch": _train_loss(work),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="behaviour")
    parser.add_argument("--check", help="a record's name to compare with; exit 1 on any difference")
    args = parser.parse_args()
    now = fingerprint()
    if args.check:
        before = json.loads((_record.RESULTS / f"{args.check}.json").read_text())["fingerprint"]
        differ = [key for key in now if now[key] != before[key]]
        print("identical" if not differ else f"differ: {', '.join(differ)}")
        sys.exit(1 if differ else 0)
    out = _record.RESULTS / f"{args.name}.json"
    out.write_text(json.dumps({**_record.header(), "fingerprint": now}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
