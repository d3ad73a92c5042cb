"""Scene-held-out validation: choose settings for an unseen scene without touching ``test``.

A split's ``val`` part is a later slice of the very recordings it trains on, so it cannot say
how a setting transfers to a new scene, which is what every ``test`` part is. This script
builds, for one split, a *pseudo* leave-one-out split inside its own training data: one or
more training recordings move out of ``train``/``val`` into a pseudo ``test`` part, a model
is trained on the rest with the bundled checkpoint's own configuration, and ``paper.py``
then scores candidate settings on the held-out recordings. The split's real ``test`` part
is never read.

    python benchmarks/holdout.py build --split eth --hold biwi_hotel --tag eth-hotel
    python benchmarks/holdout.py train --tag eth-hotel --epochs 100     # resumes if interrupted
    GFTD_DATA_ROOT=runs/holdout/eth-hotel/data python benchmarks/paper.py --part test --splits eth \\
        --checkpoint runs/holdout/eth-hotel/model/best --conditions pred --limit 200 --name holdout_eth-hotel

Everything it writes lives under ``runs/holdout/<tag>/`` (ignored by git): ``data/`` holds
symbolic links into the real data root, ``model/`` the training run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import _record

from gftd_core.data.root import resolve_data_root

RUNS = Path(__file__).resolve().parents[1] / "runs" / "holdout"
BUNDLED = Path(__file__).resolve().parents[1] / "gftd_core" / "checkpoints"


def _recording(path: Path) -> str:
    """``biwi_hotel`` for ``biwi_hotel_train.txt`` / ``biwi_hotel_val.txt``."""
    return path.stem.rsplit("_", 1)[0]


def build(split: str, hold: list[str], tag: str) -> Path:
    """Link ``split``'s train/val files into ``runs/holdout/<tag>/data/<split>/``, ``hold`` moved to ``test``."""
    source = resolve_data_root(_record.data_root())
    target = RUNS / tag / "data" / split
    files = {part: sorted((source / split / part).glob("*.txt")) for part in ("train", "val")}
    known = {_recording(p) for p in files["train"]}
    unknown = sorted(set(hold) - known)
    if unknown:
        sys.exit(f"holdout: {', '.join(unknown)} not among {split}/train recordings ({', '.join(sorted(known))})")
    for part in ("train", "val", "test"):
        (target / part).mkdir(parents=True, exist_ok=True)
        for old in (target / part).glob("*.txt"):
            old.unlink()
    for part, paths in files.items():
        for path in paths:
            (target / ("test" if _recording(path) in hold else part) / path.name).symlink_to(path.resolve())
    (RUNS / tag / "holdout.json").write_text(json.dumps({"split": split, "hold": hold, "source": str(source)}))
    return target


def train_config(tag: str) -> Path:
    """The bundled checkpoint's training configuration for the tag's split, written as TOML."""
    meta = json.loads((RUNS / tag / "holdout.json").read_text())
    config = json.loads((BUNDLED / meta["split"] / "model.json").read_text())["config"]
    config.pop("data_root", None)
    path = RUNS / tag / "train.toml"
    path.write_text(_toml(config))
    return path


def _toml(config: dict) -> str:
    denoiser = config.pop("denoiser")
    lines = [f"{key} = {json.dumps(value)}" for key, value in config.items() if value is not None]
    lines += ["", "[denoiser]", f"name = {json.dumps(denoiser['name'])}", "[denoiser.params]"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in denoiser["params"].items()]
    return "\n".join(lines) + "\n"


def train(tag: str, epochs: int | None) -> None:
    """``gftd train`` on the pseudo split, resuming from ``model/last`` when present."""
    meta = json.loads((RUNS / tag / "holdout.json").read_text())
    command = [
        "gftd", "train", "--split", meta["split"], "--config", str(train_config(tag)), "--no-progress",
        "--data-root", str(RUNS / tag / "data"), "--out", str(RUNS / tag / "model"), "--resume",
    ]  # fmt: skip
    command += ["--epochs", str(epochs)] if epochs else []
    subprocess.run(command, check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="make the pseudo split's data folder")
    b.add_argument("--split", required=True)
    b.add_argument("--hold", required=True, help="comma-separated recordings, e.g. biwi_hotel")
    b.add_argument("--tag", required=True)
    t = sub.add_parser("train", help="train on the pseudo split (resumes)")
    t.add_argument("--tag", required=True)
    t.add_argument("--epochs", type=int, default=None)
    args = parser.parse_args()
    if args.command == "build":
        print(build(args.split, args.hold.split(","), args.tag))
    else:
        train(args.tag, args.epochs)


if __name__ == "__main__":
    main()
