"""Copy trained runs into the package (gftd_core/checkpoints/<split>/) with a model card each.

    python scripts/bundle_checkpoints.py [--runs runs] [--val benchmarks/results/paper_val.json]
    python scripts/bundle_checkpoints.py --splits eth --run eth=runs/eth_speed1.5   # replace one model
    python scripts/bundle_checkpoints.py --refresh-radius   # the cards' radius note, from each model.json

The card is generated from the run's own files (model.json, last/train.json,
train.log) and from benchmark results, never written by hand.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from gftd_core.data.root import EVERY_SCENE, SPLITS

ROOT = Path(__file__).resolve().parents[1]
DEST = ROOT / "gftd_core" / "checkpoints"


def _curve(history: list[dict]) -> list[str]:
    marks = sorted({1, 10, 25, 50, 100, len(history)} & set(range(1, len(history) + 1)))
    rows = ["| epoch | train ε-loss | val ε-loss (EMA) |", "|---|---|---|"]
    for epoch in marks:
        h = history[epoch - 1]
        val = f"{h['val_loss']:.4f}" if "val_loss" in h else "-"
        rows.append(f"| {epoch} | {h['train_loss']:.4f} | {val} |")
    return rows


def _val_rows(split: str, results: list[Path]) -> list[str]:
    rows = []
    for path in results:
        if not path.exists():
            continue
        record = json.loads(path.read_text())
        for r in record["rows"]:
            if r["split"] == split and record.get("part") == "val":
                m, c = r["metrics"], r["cv"]
                rows.append(
                    f"| {r.get('condition', '-')} | `{r['guidance']}` | {record.get('steps') or 'default'} "
                    f"| {record.get('limit') or 'all'} "
                    f"| {m['min_jade']:.3f} / {m['min_jfde']:.3f} | {c['min_jade']:.3f} / {c['min_jfde']:.3f} |"
                )
    if not rows:
        return ["(no val evaluation recorded yet)"]
    return [
        "| condition | guidance | steps | windows | minJADE / minJFDE | CV baseline |",
        "|---|---|---|---|---|---|",
        *rows,
    ]


def _purpose(split: str, meta: dict) -> str:
    chosen = f"(epoch {meta['epoch']}, val loss {meta['val_loss']:.4f})"
    if split == EVERY_SCENE:
        return (
            "The model for scenes outside the benchmark (`gftd sample`'s default for them): trained on the train "
            f"part of every ETH/UCY recording, best checkpoint chosen by the EMA ε-loss on every val part {chosen}. "
            "It has seen the first 80 % of every benchmark test recording, so it is never scored on a test part."
        )
    return (
        f"Leave-one-out model for held-out scene **{split}**: trained on `{split}/train`, best checkpoint chosen by "
        f"the EMA ε-loss on `{split}/val` {chosen}; never saw `{split}/test`."
    )


def _radius(meta: dict) -> list[str]:
    sampled = meta["denoiser"]["params"].get("radius")
    trained = meta["config"]["denoiser"]["params"].get("radius")
    if sampled == trained:
        return []
    return [
        f"Trained with the paper's dense graph; samples with an interaction radius of {sampled} m (agents farther "
        "apart do not attend to each other; chosen on val and the stress suite, docs/choices.md, issue 22).",
        "",
    ]


def _same_model(speed: dict | None, meta: dict) -> bool:
    """Whether the throughput record timed this model's denoiser (a record without one timed another)."""
    return speed is not None and speed.get("denoiser") == meta["config"]["denoiser"]


def _portable(meta: dict) -> dict:
    """``meta`` without the trainer's local data folder (a bundled model reads ``GFTD_DATA_ROOT``)."""
    return {**meta, "config": {**meta["config"], "data_root": None}}


def card(split: str, meta: dict, train: dict, speed: dict | None, results: list[Path]) -> str:
    cfg, history = meta["config"], train["history"]
    wall = sum(h["seconds"] for h in history)
    lines = [
        f"# gftd model card: `{split}`",
        "",
        _purpose(split, meta),
        "",
        *_radius(meta),
        "## Configuration",
        "",
        "```json",
        json.dumps(cfg, indent=1),
        "```",
        "",
        f"PCA: k = {meta['pca']['k']} components fitted on the train part's normalised 20-frame trajectories. "
        f"Data hashes: `{json.dumps(meta['data'])}`. Versions: `{json.dumps(meta['versions'])}`.",
        "",
        "## Training",
        "",
        f"{len(history)} epochs, {wall / 60:.1f} min wall on the 2-core development machine "
        f"(two runs in parallel, 1 thread each, with other work on the machine; "
        f"mean {wall / len(history):.1f} s/epoch).",
        "",
        *_curve(history),
        "",
    ]
    if speed:
        lines += [
            f"Throughput measured alone by `{speed['command']}`: {speed['windows_per_s']:.0f} windows/s, "
            f"{speed['seconds_per_epoch']:.1f} s per epoch ({speed['train_windows']} train windows).",
            "",
        ]
    lines += ["## Validation (minJADE / minJFDE in m, K = 20)", "", *_val_rows(split, results), ""]
    return "\n".join(lines)


def refresh_radius(split: str) -> None:
    """Rewrite a bundled card's interaction-radius paragraph from its ``model.json`` (the run may be gone)."""
    out = DEST / split
    meta = json.loads((out / "model.json").read_text())
    blocks = (out / "MODEL_CARD.md").read_text().split("\n\n")
    blocks = [b for b in blocks if not b.startswith("Trained with the paper's dense graph")]
    note = _radius(meta)
    (out / "MODEL_CARD.md").write_text("\n\n".join([*blocks[:2], *note[:1], *blocks[2:]]))
    print(f"refreshed {split}'s card")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default=str(ROOT / "runs"))
    parser.add_argument("--val", action="append", default=[], help="paper.py result files with val rows")
    parser.add_argument("--splits", default=",".join(SPLITS), help="which bundled models to replace")
    parser.add_argument("--run", action="append", default=[], help="SPLIT=DIR: a run other than RUNS/SPLIT")
    parser.add_argument("--refresh-radius", action="store_true", help="only rewrite the cards' radius paragraph")
    args = parser.parse_args()
    if args.refresh_radius:
        for split in args.splits.split(","):
            refresh_radius(split)
        return
    runs = {split: Path(args.runs) / split for split in (*SPLITS, EVERY_SCENE)} | {
        split: Path(folder) for split, folder in (item.split("=", 1) for item in args.run)
    }
    speed_path = ROOT / "benchmarks" / "results" / "train_speed.json"
    speed = json.loads(speed_path.read_text()) if speed_path.exists() else None
    for split in args.splits.split(","):
        run = runs[split]
        meta = _portable(json.loads((run / "best" / "model.json").read_text()))
        train = json.loads((run / "last" / "train.json").read_text())
        out = DEST / split
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy2(run / "best" / "model.safetensors", out / "model.safetensors")
        (out / "model.json").write_text(json.dumps(meta, indent=1) + "\n")
        row = next((r for r in speed["rows"] if r["split"] == split), None) if _same_model(speed, meta) else None
        if row:
            row = {**row, "command": speed["command"]}
        (out / "MODEL_CARD.md").write_text(card(split, meta, train, row, [Path(p) for p in args.val]))
        print(f"bundled {split} -> {out}")


if __name__ == "__main__":
    main()
