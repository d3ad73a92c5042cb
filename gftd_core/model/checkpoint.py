"""Checkpoints: safetensors weights + JSON metadata, written atomically, never unpickled.

A checkpoint is a folder::

    model.safetensors   inference (EMA) weights of the denoiser
    model.json          format, config, PCA, schedule, denoiser spec, data hashes,
                        versions, metrics, files_sha256 (hashes of the weights)
    train.safetensors   (training runs only) raw weights, optimizer tensors, RNG states
    train.json          (training runs only) epoch, optimizer scalars, loss history

Folders are written to a temporary sibling and swapped in with renames, so a
crash leaves either the old or the new checkpoint, never a mix.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor

from gftd_core import __version__
from gftd_core.data.fetch import sha256_file
from gftd_core.data.pca import TrajectoryPCA
from gftd_core.data.windows import SEQ_LEN
from gftd_core.host.errors import GftdError
from gftd_core.host.loading import Registries
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.model.trajectory import TrajectoryModel

FORMAT = "gftd-checkpoint"
FORMAT_VERSION = 1
PICKLE_MAGIC = (b"\x80", b"PK\x03\x04")


class CheckpointError(GftdError):
    """A checkpoint is missing, corrupt, foreign or inconsistent."""


def versions() -> dict[str, str]:
    return {"gftd": __version__, "torch": torch.__version__, "python": platform.python_version()}


def _file_mode() -> int:
    """The mode ``open()`` gives a new file under this process's umask (0644 under the usual 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_checkpoint(folder: Path, files: dict[str, dict[str, Tensor] | dict[str, Any]]) -> None:
    """Write ``{name: tensors or json}`` into ``folder`` atomically (tmp folder + rename).

    Every JSON file gets ``files_sha256``, the hashes of the safetensors files
    beside it, which loading checks.
    """
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp-{os.getpid()}")
    old = folder.with_name(f".{folder.name}.old-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    hashes = {}
    for name, content in files.items():
        if name.endswith(".safetensors"):
            save_file({k: v.detach().contiguous().cpu() for k, v in content.items()}, str(tmp / name))
            (tmp / name).chmod(_file_mode())  # safetensors writes 0600: a shared checkpoint must be readable
            hashes[name] = sha256_file(tmp / name)
    for name, content in files.items():
        if not name.endswith(".safetensors"):
            (tmp / name).write_text(json.dumps({**content, "files_sha256": hashes}, indent=1))
    for name in files:
        with open(tmp / name, "rb") as fh:
            os.fsync(fh.fileno())
    if folder.exists():
        folder.rename(old)
    tmp.rename(folder)
    shutil.rmtree(old, ignore_errors=True)


def recover(folder: Path) -> Path:
    """The usable copy of ``folder`` after a crash mid-swap (the old one if the new is gone)."""
    folder = Path(folder)
    if folder.exists():
        return folder
    olds = sorted(folder.parent.glob(f".{folder.name}.old-*"))
    if olds:
        olds[-1].rename(folder)
    return folder


def check_file(path: Path) -> None:
    """Refuse a checkpoint file that is missing, a folder, a symbolic link leading nowhere (a loop, or a
    missing target) or unreadable, in one line naming it."""
    if path.is_symlink() and not path.exists():
        raise CheckpointError(f"{path} is a symbolic link that leads nowhere (a loop or a missing target)")
    if path.is_dir():
        raise CheckpointError(f"{path} is a folder; a checkpoint file is expected there")
    if not path.exists():
        raise CheckpointError(f"{path} is missing")
    if not os.access(path, os.R_OK):
        raise CheckpointError(f"{path} is not readable (permission denied)")


def check_dtypes(state: dict[str, Tensor], reference: dict[str, Tensor], path: Path) -> None:
    """Refuse weights whose dtypes differ from the model's (int32 weights, say), naming the file and a tensor."""
    wrong = [k for k, v in state.items() if k in reference and v.dtype != reference[k].dtype]
    if wrong:
        name = wrong[0]
        more = f" (and {len(wrong) - 1} more tensors)" if len(wrong) > 1 else ""
        got, want = (str(t.dtype).removeprefix("torch.") for t in (state[name], reference[name]))
        raise CheckpointError(f"{path}: tensor {name} is {got}, the model's is {want}{more}; not a gftd checkpoint")


def _refuse_pickle(path: Path) -> None:
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head.startswith(PICKLE_MAGIC[0]) or head.startswith(PICKLE_MAGIC[1]):
        raise CheckpointError(
            f"{path} looks like a pickle/torch.save file; gftd never unpickles files "
            "(they can run code): give a gftd checkpoint folder (model.json + model.safetensors)"
        )


def read_json(path: Path) -> dict[str, Any]:
    check_file(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise CheckpointError(f"{path} is not valid JSON ({why})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object")
    return data


def read_tensors(path: Path, expected_sha: str | None = None) -> dict[str, Tensor]:
    check_file(path)
    _refuse_pickle(path)
    if expected_sha is not None and sha256_file(path) != expected_sha:
        raise CheckpointError(f"{path} does not match the sha256 recorded in its JSON (corrupt or truncated)")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path} is not a readable safetensors file ({exc})") from None


def bundled_names() -> list[str]:
    root = resources.files("gftd_core") / "checkpoints"
    return sorted(p.name for p in root.iterdir() if (p / "model.json").is_file()) if root.is_dir() else []


def resolve(name_or_path: str | Path) -> Path:
    """A bundled model name (``eth``) or a checkpoint folder / its ``model.json``."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise CheckpointError(f"checkpoint: expected a bundled model name or a folder, got {name_or_path!r:.60}")
    path = Path(name_or_path)
    if path.is_symlink() and not path.exists():
        check_file(path)
    if path.is_file():
        _refuse_pickle(path)
        path = path.parent
    if path.is_dir():
        return path
    if str(name_or_path) in bundled_names():
        return Path(str(resources.files("gftd_core") / "checkpoints" / str(name_or_path)))
    raise CheckpointError(
        f"checkpoint '{name_or_path}' is neither a folder nor a bundled model; bundled: "
        f"{', '.join(bundled_names()) or 'none'}"
    )


def first_reason(exc: Exception) -> str:
    """The first specific line of a multi-line torch error (``size mismatch for ...``)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return (lines[1] if len(lines) > 1 else lines[0] if lines else type(exc).__name__)[:300]


def load_model(
    name_or_path: str | Path, registries: Registries, device: str | torch.device | None = None
) -> tuple[TrajectoryModel, dict[str, Any]]:
    """Load a checkpoint into a :class:`TrajectoryModel` (eval mode) and its metadata.

    ``device`` is torch's ``map_location``: ``cpu``, ``cuda``, ``cuda:N``, ``mps`` or ``auto``
    (:func:`~gftd_core.host.runtime.resolve_device`; None: the CPU). The weights are read and checked on
    the CPU (safetensors, never unpickled) and the model is then moved there whole: the denoiser's
    weights and the PCA (:meth:`TrajectoryModel.to`). A device the machine lacks is a one-line
    :class:`~gftd_core.host.errors.DeviceError` before anything is read.
    """
    from gftd_core.host.runtime import resolve_device

    target = resolve_device(device)
    folder = resolve(name_or_path)
    meta = read_json(folder / "model.json")
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{folder / 'model.json'} is not a gftd checkpoint (format={meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{folder}: unsupported checkpoint format_version {meta.get('format_version')}")
    where = folder / "model.json"
    try:
        pca = TrajectoryPCA.from_dict(meta["pca"])
        spec, sched = meta["denoiser"], meta["schedule"]
        if int(sched["steps"]) < 2:
            raise ValueError(f"schedule steps must be >= 2, got {sched['steps']}")
        schedule = NoiseSchedule.named(sched["name"], int(sched["steps"]))
        name, params = spec["name"], spec["params"]
        if not isinstance(name, str) or not isinstance(params, dict):
            raise TypeError("denoiser must be {'name': str, 'params': {...}}")
    except (KeyError, TypeError, ValueError, GftdError) as exc:
        raise CheckpointError(f"{where}: malformed ({type(exc).__name__}: {exc})") from None
    arrays = {"mean": pca.mean, "components": pca.components, "std": pca.std}
    bad = [k for k, v in arrays.items() if not bool(v.isfinite().all())]
    if bad or pca.frames != SEQ_LEN:
        why = f"PCA {', '.join(bad)} hold NaN or inf" if bad else f"the PCA covers {pca.frames} frames, not {SEQ_LEN}"
        raise CheckpointError(f"{where}: malformed ({why})")
    try:
        denoiser = registries.denoiser.create(name, **params)
    except GftdError as exc:
        raise CheckpointError(f"{where}: {exc}") from None
    if denoiser.latent_dim != pca.k:
        raise CheckpointError(
            f"{folder}: the PCA has k={pca.k} components but the denoiser expects latent_dim={denoiser.latent_dim}"
        )
    hashes = meta.get("files_sha256")
    state = read_tensors(
        folder / "model.safetensors", hashes.get("model.safetensors") if isinstance(hashes, dict) else None
    )
    check_dtypes(state, denoiser.state_dict(), folder / "model.safetensors")
    try:
        denoiser.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"{folder / 'model.safetensors'} does not fit the denoiser ({first_reason(exc)})"
        ) from None
    nonfinite = [k for k, v in state.items() if v.is_floating_point() and not bool(v.isfinite().all())]
    if nonfinite:
        raise CheckpointError(f"{folder / 'model.safetensors'}: weights {', '.join(nonfinite[:3])} hold NaN or inf")
    denoiser.eval()
    model = TrajectoryModel(denoiser, pca, schedule)
    return (model.to(target) if target.type != "cpu" else model), meta
