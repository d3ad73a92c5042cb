"""What ``gftd train --resume`` checks before it continues a run: the saved train state and configuration.

``last/train.json`` must hold a whole ``epoch`` within the run's epochs, one ``history`` record per
epoch done, a numeric ``best_val`` and the optimiser's ``param_groups``: a file edited into other types
or values is refused, naming the field. The configuration asked for must be the run's, but for
:data:`RESUME_FREE` (where the data lies, how many CPU threads train, whether through ``torch.compile``)
and ``epochs``, which may grow: the added epochs train at the final learning rate, the cosine decay
keeping the length it was planned with (``lr_epochs`` in ``train.json``). Fewer epochs, or any other
difference, is a one-line error naming the fields.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from gftd_core.model.checkpoint import CheckpointError, read_json
from gftd_core.train.config import TrainConfig

RESUME_FREE = ("data_root", "threads", "compile")
"""Settings that may differ between a run and its resume."""
SHOWN = 3
"""How many differing settings a refusal names before ``and N more``."""


def _short(value: Any) -> str:
    return json.dumps(value)[:40]


def _refuse(path: Path, what: str, value: Any) -> None:
    raise CheckpointError(
        f"{path}: {what}, got {_short(value)}; the file was edited or damaged: restore it, "
        "or start anew with --overwrite"
    )


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def read_train_info(path: Path) -> dict[str, Any]:
    """``train.json`` with its fields checked (module doc); a bad field is a :class:`CheckpointError`."""
    info = read_json(path)
    epoch, best, history = info.get("epoch"), info.get("best_val"), info.get("history")
    if not _whole(epoch) or epoch < 0:
        _refuse(path, "epoch must be a whole number >= 0", epoch)
    if isinstance(best, bool) or not isinstance(best, (int, float)) or math.isnan(best):
        _refuse(path, "best_val must be a number", best)
    if not isinstance(history, list) or not all(isinstance(r, dict) for r in history):
        _refuse(path, "history must be a list of per-epoch records", history)
    if len(history) != epoch:
        _refuse(path, f"history must hold one record per epoch done ({epoch})", f"{len(history)} records")
    groups = info.get("param_groups")
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        _refuse(path, "param_groups must be a list of tables", groups)
    config = info.get("config", {})
    if not isinstance(config, dict):
        _refuse(path, "config must be a table of settings", config)
    planned = info.get("lr_epochs", config.get("epochs"))
    if planned is not None and (not _whole(planned) or planned < 1):
        _refuse(path, "lr_epochs must be a whole number >= 1", planned)
    if _whole(config.get("epochs")) and epoch > config["epochs"]:
        _refuse(path, f"epoch is beyond the run's {config['epochs']} epochs", epoch)
    return info


def _plain(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` as JSON reads it back (tuples as lists), so saved and asked settings compare."""
    return json.loads(json.dumps(config))


def config_differences(saved: dict[str, Any], asked: TrainConfig) -> list[str]:
    """The settings ``asked`` changes from the run's ``saved`` ones, as ``name X in the run, Y asked``.

    Settings the run did not record count as their defaults; :data:`RESUME_FREE` are skipped and more
    epochs are allowed (module doc).
    """
    wanted, defaults = _plain(asked.model_dump()), _plain(TrainConfig().model_dump())
    out = []
    for key, value in wanted.items():
        before = saved.get(key, defaults.get(key))
        if key in RESUME_FREE or before == value:
            continue
        if key == "epochs" and _whole(before) and value > before:
            continue
        why = " (a run's epochs can grow, not shrink)" if key == "epochs" else ""
        out.append(f"{key} {_short(before)} in the run, {_short(value)} asked{why}")
    return out


def check_resume(info: dict[str, Any], asked: TrainConfig, folder: Path) -> int:
    """Refuse resuming ``folder`` (``info``: its checked ``train.json``) with another configuration than
    the run's; the epochs the learning-rate decay spans (``lr_epochs``, which more epochs keep)."""
    if "config" not in info:  # written before runs recorded their configuration: nothing to compare
        return asked.epochs
    saved = info["config"]
    diffs = config_differences(saved, asked)
    if diffs:
        more = f", and {len(diffs) - SHOWN} more" if len(diffs) > SHOWN else ""
        raise CheckpointError(
            f"{folder}: --resume asks for another configuration than the run's ({'; '.join(diffs[:SHOWN])}{more}); "
            "resume with the run's --config and options (its train.json records them), "
            "or start anew with --overwrite or another --out"
        )
    return int(info.get("lr_epochs", saved.get("epochs", asked.epochs)))


def check_before_resume(out: Path, asked: TrainConfig) -> None:
    """The checks of :meth:`~gftd_core.train.trainer.Trainer.resume` that need no data, on ``out/last``
    when it exists: ``gftd train --resume`` runs them before reading the data (another ``--split`` may
    have none)."""
    folder = Path(out) / "last"
    if (folder / "train.json").exists() or (folder / "train.json").is_symlink():
        check_resume(read_train_info(folder / "train.json"), asked, folder)
