"""Where and how a command runs: the device, generators on it, the distributed backend, threads, compiling.

Importing this module does not import torch (``gftd --help`` and ``gftd data ...`` stay quick); every
function that needs torch imports it when called.

Devices. :func:`resolve_device` turns ``cpu``, ``cuda``, ``cuda:N``, ``mps`` or ``auto`` (CUDA if
available, else Apple's MPS, else the CPU) into a :class:`torch.device`, and refuses a device this
machine lacks with a one-line :class:`~gftd_core.host.errors.DeviceError`. Under ``torchrun`` a bare
``cuda`` becomes ``cuda:LOCAL_RANK``, one GPU per process. :func:`distributed_backend` picks the
process-group backend from the device a process actually computes on (NCCL for CUDA, gloo
otherwise), never from whether CUDA merely exists.

Generators. :func:`generator_for` seeds a :class:`torch.Generator`. With ``portable=True`` (what the
CLI, the API and the evaluation use) the generator lives on the CPU and every draw is moved to the
model's device (:func:`gftd_core.host.sampler.agent_noise`): one seed then gives the same noise, so the
same samples up to float rounding, on every device, which is what lets CPU and GPU metrics be
compared. ``portable=False`` puts the generator on the device itself (no host round trip; its stream
is reproducible on that device only, as CUDA's Philox differs from the CPU's Mersenne Twister).

Threads. :func:`default_threads` is the number of cores this process may use (its CPU affinity and
cgroup quota) divided among the processes ``torchrun`` started on the machine, and at most torch's
own default; :func:`set_threads` applies it or an explicit count (docs/choices.md, "Threads").

Compiling. ``GFTD_COMPILE`` (``0``, ``1`` or unset) is checked by :func:`check_compile_env`;
:func:`configure_compile_cache` points inductor's on-disk cache at a persistent per-user folder, so the
fused edge kernel (:mod:`gftd_core.model.edge_kernels`) is compiled once per machine.

Start-up. :func:`collector_paused` keeps Python's cyclic garbage collector off while a command imports
torch and the plugins, then freezes what they loaded (the CLI's lazy commands and its first plugin load).
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gftd_core.host.errors import DeviceError, ParameterError

if TYPE_CHECKING:
    import torch

DEVICE_CHOICES = ("cpu", "cuda", "mps", "auto")
"""What ``--device`` accepts (``cuda:N`` too)."""

COMPILE_ENV = "GFTD_COMPILE"
"""Environment variable: ``0`` keeps the edge hidden layer on the eager path, ``1`` compiles the fused
kernel at the first large call, unset compiles it once a run has shown itself long (edge_kernels)."""

CACHE_ENV = "GFTD_CACHE_DIR"
"""Environment variable: the folder of gftd's caches (default ``$XDG_CACHE_HOME/gftd``, else ``~/.cache/gftd``)."""

_torch_default_threads: list[int] = []
"""torch's own thread count, read once before gftd changes it."""


def _cuda_available() -> bool:
    import torch

    return bool(torch.cuda.is_available())


def _mps_available() -> bool:
    import torch

    backend = getattr(torch.backends, "mps", None)
    return bool(backend is not None and backend.is_available())


def resolve_device(device: str | torch.device | None = None) -> torch.device:
    """``device`` as a :class:`torch.device`, checked against this machine (None: the CPU).

    ``auto`` is CUDA if available, else MPS, else the CPU. A device the machine lacks raises
    :class:`DeviceError` naming what is available. Under ``torchrun`` (``LOCAL_RANK`` set) a bare
    ``cuda`` is this process's GPU, ``cuda:LOCAL_RANK``.
    """
    import torch

    if device is None:
        return torch.device("cpu")
    name = str(device).strip().lower()
    if name == "auto":
        name = "cuda" if _cuda_available() else "mps" if _mps_available() else "cpu"
    try:
        chosen = torch.device(name)
    except (RuntimeError, ValueError):
        raise DeviceError(f"--device {device}: expected one of {', '.join(DEVICE_CHOICES)} (or cuda:N)") from None
    if chosen.type == "cuda":
        if not _cuda_available():
            raise DeviceError(
                f"--device {device}: CUDA is not available on this machine (torch {torch.__version__}"
                f"{', built without CUDA' if torch.version.cuda is None else ', no GPU visible'}); "
                "use --device cpu or --device auto"
            )
        count = torch.cuda.device_count()
        index = chosen.index if chosen.index is not None else int(os.environ.get("LOCAL_RANK", "0"))
        if index >= count:
            raise DeviceError(f"--device {device}: cuda:{index} asked, this machine has {count} GPU(s)")
        return torch.device("cuda", index)
    if chosen.type == "mps" and not _mps_available():
        raise DeviceError(f"--device {device}: Apple's MPS is not available on this machine; use --device cpu or auto")
    if chosen.type not in ("cpu", "cuda", "mps", "meta"):
        raise DeviceError(f"--device {device}: expected one of {', '.join(DEVICE_CHOICES)} (or cuda:N)")
    return chosen


def generator_for(device: str | torch.device | None, seed: int, portable: bool = True) -> torch.Generator:
    """A generator seeded with ``seed`` for sampling on ``device`` (see the module doc for ``portable``)."""
    import torch

    where = torch.device("cpu") if portable or device is None else torch.device(device)
    if where.type == "meta":
        where = torch.device("cpu")
    return torch.Generator(device=where).manual_seed(int(seed))


def distributed_backend(device: str | torch.device | None) -> str:
    """``nccl`` for a CUDA device, ``gloo`` for every other (the device a process computes on)."""
    return "nccl" if device is not None and str(device).startswith("cuda") else "gloo"


def move_tensors(obj: Any, device: torch.device) -> Any:
    """A copy of the dataclass ``obj`` with every tensor field on ``device`` (``obj`` itself if all are there).

    Cached tensors beside the fields (a ``functools.cached_property`` value in ``__dict__``) move too,
    so a batch's edge features are not recomputed.
    """
    import dataclasses

    import torch

    names = [f.name for f in dataclasses.fields(obj)]
    moved = {
        n: getattr(obj, n).to(device)
        for n in names
        if isinstance(getattr(obj, n), torch.Tensor) and getattr(obj, n).device != device
    }
    if not moved:
        return obj
    copy = dataclasses.replace(obj, **moved)
    for key, value in vars(obj).items():
        if key not in names and isinstance(value, torch.Tensor):
            vars(copy)[key] = value.to(device)
    return copy


def _cgroup_cpus() -> float | None:
    """The cgroup v2 CPU quota of this process in cores (None: unlimited or unknown)."""
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
    except (OSError, ValueError):
        return None
    return None if quota == "max" else int(quota) / int(period)


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity, bounded by a cgroup quota."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    quota = _cgroup_cpus()
    if quota is not None:
        cores = min(cores, max(1, math.ceil(quota)))
    return max(1, cores)


def default_threads() -> int:
    """The intra-op thread count that does not oversubscribe the machine (docs/choices.md, "Threads").

    ``OMP_NUM_THREADS`` when set (torch read it already; ``torchrun`` sets 1); else the usable cores
    divided by ``LOCAL_WORLD_SIZE`` (the processes ``torchrun`` runs on this machine), at least 1 and
    at most torch's own default (its count of physical cores).
    """
    import torch

    if not _torch_default_threads:
        _torch_default_threads.append(torch.get_num_threads())
    omp = os.environ.get("OMP_NUM_THREADS", "")
    if omp.isdigit() and int(omp) >= 1:
        return int(omp)
    procs = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1") or 1))
    return max(1, min(_torch_default_threads[0], usable_cores() // procs))


def set_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads to ``threads`` (None: :func:`default_threads`); returns the count."""
    import torch

    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool) or threads < 1):
        raise ParameterError(f"--threads {threads!r}: expected a positive integer")
    count = default_threads() if threads is None else threads
    if torch.get_num_threads() != count:
        torch.set_num_threads(count)
    return count


def check_compile_env() -> None:
    """A one-line error for a ``GFTD_COMPILE`` other than ``0`` or ``1``."""
    flag = os.environ.get(COMPILE_ENV)
    if flag is not None and flag not in ("0", "1"):
        raise ParameterError(f"{COMPILE_ENV}={flag}: expected 0 (plain torch) or 1 (the fused edge kernel)")


def cache_dir() -> Path:
    """gftd's cache folder: ``$GFTD_CACHE_DIR``, else ``$XDG_CACHE_HOME/gftd``, else ``~/.cache/gftd``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gftd"


def configure_compile_cache() -> Path:
    """Point torch inductor's on-disk cache at ``cache_dir()/inductor`` unless ``TORCHINDUCTOR_CACHE_DIR``
    is set; returns the folder in use.

    Inductor caches compiled graphs (its FX-graph and AOT-autograd caches, on by default) under that
    folder; its default, ``/tmp/torchinductor_$USER``, is emptied with ``/tmp``, and a persistent folder
    makes the fused edge kernel a compilation once per machine and torch version, not per boot.
    """
    if not os.environ.get("TORCHINDUCTOR_CACHE_DIR"):
        folder = cache_dir() / "inductor"
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:  # a read-only home: inductor's own default stays
            return Path(os.environ.get("TMPDIR", "/tmp"))
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(folder)
    return Path(os.environ["TORCHINDUCTOR_CACHE_DIR"])


_FREEZE_IMPORTS: list[bool] = [False]
"""Whether :func:`collector_paused` freezes: set by the ``gftd`` console entry point (:func:`freeze_imports`)."""


def freeze_imports() -> None:
    """Let :func:`collector_paused` freeze what the imports loaded: for a process that is ``gftd`` itself
    (the console entry point), not one that runs commands in-process (a test session, a notebook)."""
    _FREEZE_IMPORTS[0] = True


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """Run imports (a command's module, torch and the plugins with it) with the cyclic collector off.

    Importing torch allocates about a million long-lived objects, and the collector's full passes
    over them while they arrive free almost nothing. Afterwards, in the ``gftd`` process itself
    (:func:`freeze_imports`) and once, :func:`gc.freeze` moves everything alive to the permanent
    generation, so the command's own collections, and the full one at interpreter exit, skip the
    imported modules too; a process that runs commands in-process only pauses. A process ``torchrun``
    started (``WORLD_SIZE`` > 1) leaves the collector alone: a gloo rank there could abort at exit
    ("terminate called without an active exception", in
    ``tests/test_training.py::test_torchrun_two_cpu_processes``). The collector is switched back on (if
    it was on) whatever the imports raised.
    """
    if os.environ.get("WORLD_SIZE", "1").strip() not in ("", "0", "1"):
        yield
        return
    enabled, first = gc.isenabled(), _FREEZE_IMPORTS[0] and gc.get_freeze_count() == 0
    gc.disable()
    try:
        yield
    finally:
        if first:
            gc.freeze()
        if enabled:
            gc.enable()
