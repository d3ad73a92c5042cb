"""Training the unconditional full-trajectory DDPM (paper §III-C, §V Implementation Details).

The ε-objective E‖ε - ε_θ(z_t, t, E)‖² (paper Eq. "DDPM training obj") with
Min-SNR-γ weighting λ(t) = min(γ, SNR(t)) / SNR(t) (Hang et al. 2023), Adam,
a cosine learning-rate decay, an EMA of the weights, periodic validation on
``val`` keeping the best checkpoint, and exact resume at epoch boundaries
(every epoch's shuffling and noise come from generators seeded by
``(seed, epoch, rank)``, so no stream state is lost). Runs unchanged under
``torchrun`` with DistributedDataParallel, each rank taking every
``world``-th batch. With ``compile = true`` the loss is called through
:class:`~gftd_core.host.compiling.CompiledCall` (``torch.compile``, forward and backward).

Devices: ``Trainer(..., device=)`` puts the denoiser, its EMA, the optimiser state and every batch on
one device (``cpu``, ``cuda``, ``mps``, ``auto``; :func:`~gftd_core.host.runtime.resolve_device`). The
augmentation, shuffling, timesteps and noise are still drawn from the CPU generators above and moved
there, so a seed makes the same run on every device up to float rounding; :func:`setup_distributed`
chooses the process-group backend from that device (NCCL for CUDA, gloo otherwise).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn

from gftd_core.data.batching import Batch, bucket_batches, collate
from gftd_core.data.pca import TrajectoryPCA, local_trajectories
from gftd_core.data.windows import OBS_LEN, PRED_LEN, SEQ_LEN, Window
from gftd_core.host.compiling import CompiledCall
from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.host.loading import Registries
from gftd_core.host.runtime import distributed_backend, resolve_device
from gftd_core.host.schedule import NoiseSchedule
from gftd_core.model.checkpoint import (
    FORMAT,
    FORMAT_VERSION,
    CheckpointError,
    check_dtypes,
    first_reason,
    read_tensors,
    recover,
    versions,
    write_checkpoint,
)
from gftd_core.model.trajectory import TrajectoryModel
from gftd_core.train.config import TrainConfig
from gftd_core.train.resume import check_resume, read_train_info

log = logging.getLogger("gftd.train")


def min_snr_weight(snr: Tensor, gamma: float | None) -> Tensor:
    """λ(t) = min(γ, SNR(t)) / SNR(t) for ε-prediction; 1 when γ is None."""
    if gamma is None:
        return torch.ones_like(snr)
    return torch.clamp(snr, max=gamma) / snr


class DiffusionLoss(nn.Module):
    """Min-SNR-γ weighted ε-loss of one batch, masked for padding agents."""

    def __init__(self, denoiser: Denoiser, schedule: NoiseSchedule, gamma: float | None) -> None:
        super().__init__()
        self.denoiser = denoiser
        self.schedule = schedule
        self.gamma = gamma

    def forward(self, z0: Tensor, edges: Tensor, mask: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        z_t = self.schedule.q_sample(z0, t, noise)
        eps = self.denoiser(z_t, t, self.denoiser.prepare(SceneContext(edges, mask), 1))
        m = mask.unsqueeze(-1).to(z0.dtype)
        per_window = ((eps - noise) ** 2 * m).sum((1, 2)) / (m.sum((1, 2)) * z0.shape[-1]).clamp_min(1)
        weight = min_snr_weight(self.schedule.snr[t], self.gamma)
        return (weight * per_window).mean()


@dataclass
class TrainState:
    """What resumes a run: epoch reached, best validation loss, loss history."""

    epoch: int = 0
    best_val: float = math.inf
    history: list[dict[str, float]] = field(default_factory=list)


def speed_scaled(windows: list[Window], scale: tuple[float, float], gen: torch.Generator) -> list[Window]:
    """Each window scaled about its mean position by a log-uniform factor in ``scale`` (augmentation)."""
    low, high = math.log(scale[0]), math.log(scale[1])
    factors = torch.exp(low + (high - low) * torch.rand(len(windows), generator=gen, dtype=torch.float64))
    out = []
    for window, factor in zip(windows, factors.tolist(), strict=True):
        centre = window.traj.reshape(-1, 2).mean(axis=0)
        out.append(replace(window, traj=centre + factor * (window.traj - centre)))
    return out


def speed_ramped(windows: list[Window], ramp: float, gen: torch.Generator) -> list[Window]:
    """Each window re-timed by ``τ(t) = t + β (t - t₀)² / 2`` about the current frame ``t₀`` (augmentation).

    The speed at frame ``t`` becomes ``1 + β (t - t₀)`` times the original, with ``β`` uniform in
    ``±ramp / 12`` per window, so the last frame's speed changes by at most ``ramp``.
    Positions at ``τ(t)`` are interpolated linearly between frames and, past either end,
    extrapolated at the end step's velocity; the current position is unchanged.
    """
    t = np.arange(SEQ_LEN, dtype=np.float64) - (OBS_LEN - 1)
    betas = (2 * torch.rand(len(windows), generator=gen, dtype=torch.float64) - 1) * ramp / PRED_LEN
    out = []
    for window, beta in zip(windows, betas.tolist(), strict=True):
        tau = t + beta * t**2 / 2 + (OBS_LEN - 1)
        low = np.clip(np.floor(tau).astype(int), 0, SEQ_LEN - 2)
        frac = (tau - low)[None, :, None]
        traj = window.traj
        out.append(replace(window, traj=traj[:, low] + frac * (traj[:, low + 1] - traj[:, low])))
    return out


def data_hash(windows: list[Window]) -> str:
    digest = hashlib.sha256()
    for w in windows:
        digest.update(w.scene.encode())
        digest.update(w.traj.astype("float32").tobytes())
    return digest.hexdigest()[:16]


def fit_pca(train: list[Window], k: int) -> TrajectoryPCA:
    return TrajectoryPCA.fit(local_trajectories(train), k)


def build_model(config: TrainConfig, pca: TrajectoryPCA, registries: Registries) -> TrajectoryModel:
    params = {**config.denoiser.params, "latent_dim": pca.k}
    denoiser = registries.denoiser.create(config.denoiser.name, **params)
    return TrajectoryModel(denoiser, pca, NoiseSchedule.named(config.schedule, config.diffusion_steps))


def _rank_world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def lr_at(config: TrainConfig, progress: float) -> float:
    """Cosine decay from ``lr`` to ``lr * lr_final_fraction`` over the run."""
    lo = config.lr * config.lr_final_fraction
    return lo + 0.5 * (config.lr - lo) * (1 + math.cos(math.pi * min(progress, 1.0)))


FUSED_ADAM_ON_CPU = (2, 4)
"""The first torch version with a fused Adam kernel for CPU tensors."""


def adam_kernel(device: torch.device) -> dict[str, bool]:
    """Adam's implementation: the fused kernel (one pass over all parameters) on CUDA, and on CPU from torch
    2.4, else the multi-tensor one; both compute Adam's update, to float32 rounding (CPU's default is a
    per-tensor loop)."""
    fused = device.type == "cuda" or (device.type == "cpu" and torch.__version__ >= FUSED_ADAM_ON_CPU)
    return {"fused": True} if fused else {"foreach": True}


class Trainer:
    """One training run writing ``out/last``, ``out/best`` and ``out/train.log``."""

    def __init__(
        self,
        config: TrainConfig,
        train: list[Window],
        val: list[Window],
        registries: Registries,
        out: Path,
        device: str | torch.device | None = None,
    ) -> None:
        self.config, self.train, self.val, self.out = config, train, val, Path(out)
        self.rank, self.world = _rank_world()
        self.device = resolve_device(device)
        torch.manual_seed(config.seed)
        self.pca = fit_pca(train, config.pca_k)
        self.model = build_model(config, self.pca, registries).to(self.device)
        schedule = self.model.schedule.to(self.device)  # the loss indexes it with device timesteps
        self.loss = DiffusionLoss(self.model.denoiser, schedule, config.min_snr_gamma)
        self.step_loss: Callable[..., Tensor] = self.loss
        if self.world > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.step_loss = nn.parallel.DistributedDataParallel(self.loss, device_ids=ids)
        if config.compile:
            fallback = "training continues without it (compile=false)"
            self.step_loss = CompiledCall(self.step_loss, "the training loss", fallback)
        self.opt = torch.optim.Adam(
            self.loss.parameters(), lr=config.lr, weight_decay=config.weight_decay, **adam_kernel(self.device)
        )
        live = self.model.denoiser.state_dict()
        self.ema = {k: v.detach().clone() for k, v in live.items()}
        floats = [k for k, v in live.items() if v.dtype.is_floating_point]
        self._ema_floats = ([live[k] for k in floats], [self.ema[k] for k in floats])
        self._ema_others = [(live[k], self.ema[k]) for k in live if k not in floats]
        """(live, EMA) tensors, floating ones as two lists for the multi-tensor update, the others as pairs.
        The live ones are ``state_dict``'s views of the parameters and buffers, which the optimiser and
        ``load_state_dict`` change in place; the EMA tensors too are only ever written in place (resume
        copies into them), so they stay bound for the whole run."""
        self.state = TrainState()
        self.lr_epochs = config.epochs
        """The epochs the cosine decay spans: ``epochs``, or fewer in a run resumed with more epochs (their
        added epochs train at the final rate; :mod:`gftd_core.train.resume`)."""
        self.hashes = {"train": data_hash(train), "val": data_hash(val)}
        self._val_batches = [
            self.model.batch_on_device(collate([val[i] for i in b])) for b in bucket_batches(val, 64, max_agents=2048)
        ]

    # -- one epoch ---------------------------------------------------------------
    def batches(self, epoch: int) -> list[list[int]]:
        gen = torch.Generator().manual_seed(self.config.seed * 100003 + epoch)
        chunks = bucket_batches(
            self.train,
            self.config.batch_size,
            shuffle=True,
            generator=gen,
            max_agents=self.config.max_agents_per_batch,
        )
        usable = len(chunks) - len(chunks) % self.world
        return chunks[self.rank : usable : self.world]

    def _noise(self, z0: Tensor, gen: torch.Generator) -> tuple[Tensor, Tensor]:
        """Timesteps and ε of one batch, drawn from the CPU generator ``gen`` and moved to ``z0``'s device."""
        t = torch.randint(0, self.model.schedule.steps, (z0.shape[0],), generator=gen, device=gen.device)
        return t.to(z0.device), torch.randn(z0.shape, generator=gen, device=gen.device).to(z0.device)

    def train_step(self, batch: Batch, gen: torch.Generator, progress: float) -> float:
        batch = self.model.batch_on_device(batch)
        z0 = self.model.encode(batch)
        t, noise = self._noise(z0, gen)
        for group in self.opt.param_groups:
            group["lr"] = lr_at(self.config, progress)
        loss = self.step_loss(z0, batch.edges, batch.agent_mask, t, noise)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip is not None:
            nn.utils.clip_grad_norm_(self.loss.parameters(), self.config.grad_clip, foreach=True)
        self.opt.step()
        self._update_ema()
        return float(loss.detach())

    @torch.no_grad()
    def _update_ema(self) -> None:
        """ema ← d·ema + (1 - d)·θ for the denoiser's floating tensors in two multi-tensor calls (the values of
        a loop over them); tensors of other dtypes are copied."""
        live, ema = self._ema_floats
        torch._foreach_mul_(ema, self.config.ema_decay)
        torch._foreach_add_(ema, live, alpha=1 - self.config.ema_decay)
        for value, ema_tensor in self._ema_others:
            ema_tensor.copy_(value)

    def train_epoch(self, epoch: int, on_batch: Callable[[float], None] | None = None) -> float:
        self.loss.train()
        chunks = self.batches(epoch)
        gen = torch.Generator().manual_seed((self.config.seed * 100003 + epoch) * 64 + self.rank)
        total = 0.0
        for j, chunk in enumerate(chunks):
            progress = (epoch + j / max(len(chunks), 1)) / self.lr_epochs
            windows = [self.train[i] for i in chunk]
            if self.config.speed_scale is not None:
                windows = speed_scaled(windows, self.config.speed_scale, gen)
            if self.config.speed_ramp is not None:
                windows = speed_ramped(windows, self.config.speed_ramp, gen)
            value = self.train_step(collate(windows), gen, progress)
            total += value
            if on_batch is not None:
                on_batch(value)
        return total / max(len(chunks), 1)

    # -- validation ----------------------------------------------------------------
    @torch.no_grad()
    def validate(self) -> float:
        """EMA-weight ε-loss on ``val`` with fixed timesteps and noise (comparable across epochs)."""
        raw = {k: v.clone() for k, v in self.model.denoiser.state_dict().items()}
        self.model.denoiser.load_state_dict(self.ema)
        self.loss.eval()
        gen = torch.Generator().manual_seed(12345)
        losses = []
        for b in self._val_batches:
            z0 = self.model.encode(b)
            losses.append(float(self.loss(z0, b.edges, b.agent_mask, *self._noise(z0, gen))))
        self.model.denoiser.load_state_dict(raw)
        return sum(losses) / max(len(losses), 1)

    # -- checkpoints -----------------------------------------------------------------
    def model_meta(self, epoch: int, val_loss: float | None) -> dict[str, Any]:
        spec = self.config.denoiser
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config": self.config.model_dump(),
            "pca": self.pca.to_dict(),
            "schedule": {"name": self.config.schedule, "steps": self.config.diffusion_steps},
            "denoiser": {"name": spec.name, "params": {**spec.params, "latent_dim": self.pca.k}},
            "data": {"split": self.config.split, "sha256_16": self.hashes},
            "versions": versions(),
            "epoch": epoch,
            "val_loss": val_loss,
        }

    def _train_files(self) -> dict[str, Any]:
        tensors: dict[str, Tensor] = {f"model.{k}": v for k, v in self.model.denoiser.state_dict().items()}
        tensors.update({f"ema.{k}": v for k, v in self.ema.items()})
        opt = self.opt.state_dict()
        for idx, entry in opt["state"].items():
            for key, value in entry.items():
                tensors[f"opt.{idx}.{key}"] = torch.as_tensor(value)
        tensors["rng.torch"] = torch.get_rng_state()
        info = {
            "epoch": self.state.epoch,
            "best_val": self.state.best_val,
            "history": self.state.history,
            "param_groups": opt["param_groups"],
            "config": self.config.model_dump(),
            "lr_epochs": self.lr_epochs,
        }
        return {"train.safetensors": tensors, "train.json": info}

    def save(self, name: str, val_loss: float | None, with_train_state: bool) -> None:
        if self.rank != 0:
            return
        files: dict[str, Any] = {
            "model.safetensors": self.ema,
            "model.json": self.model_meta(self.state.epoch, val_loss),
        }
        if with_train_state:
            files.update(self._train_files())
        write_checkpoint(self.out / name, files)

    def resume(self) -> bool:
        """Continue from ``out/last`` if it exists; returns whether it did.

        ``last/train.json`` is checked and the configuration must be the run's, but for more epochs
        (:func:`~gftd_core.train.resume.check_resume`); the weights must hold the model's dtypes.
        """
        recover(self.out / "best")  # a crash while swapping best/ leaves it as .best.old-*
        folder = recover(self.out / "last")
        if not (folder / "train.json").exists():
            return False
        info = read_train_info(folder / "train.json")
        lr_epochs = check_resume(info, self.config, folder)
        hashes = info.get("files_sha256")
        tensors = read_tensors(
            folder / "train.safetensors", hashes.get("train.safetensors") if isinstance(hashes, dict) else None
        )
        try:
            self._load_train_state(info, tensors)
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(
                f"{folder}: cannot resume from it ({type(exc).__name__}: {first_reason(exc)}); "
                "was it written with another configuration? Use another --out or drop --resume"
            ) from None
        self.lr_epochs = lr_epochs
        return True

    def _load_train_state(self, info: dict[str, Any], tensors: dict[str, Tensor]) -> None:
        where = self.out / "last" / "train.safetensors"
        check_dtypes({k[6:]: v for k, v in tensors.items() if k.startswith("model.")}, self.ema, where)
        check_dtypes({k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}, self.ema, where)
        self.model.denoiser.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        ema = {k[4:]: v.to(self.device) for k, v in tensors.items() if k.startswith("ema.")}
        if ema.keys() != self.ema.keys() or any(ema[k].shape != v.shape for k, v in self.ema.items()):
            raise ValueError("the EMA weights do not fit the model")
        for k, v in ema.items():
            self.ema[k].copy_(v)
        state: dict[int, dict[str, Tensor]] = {}
        for key, value in tensors.items():
            if key.startswith("opt."):
                _, idx, name = key.split(".", 2)
                state.setdefault(int(idx), {})[name] = value
        self.opt.load_state_dict({"state": state, "param_groups": info["param_groups"]})
        torch.set_rng_state(tensors["rng.torch"])
        self.state = TrainState(int(info["epoch"]), float(info["best_val"]), list(info["history"]))

    # -- the run -----------------------------------------------------------------------
    def fit(
        self,
        on_batch: Callable[[float], None] | None = None,
        on_epoch: Callable[[dict[str, float]], None] | None = None,
    ) -> TrainState:
        while self.state.epoch < self.config.epochs:
            epoch, start = self.state.epoch, time.perf_counter()
            train_loss = self.train_epoch(epoch, on_batch)
            record: dict[str, float] = {
                "epoch": epoch + 1,
                "train_loss": train_loss,
                "lr": lr_at(self.config, (epoch + 1) / self.lr_epochs),
            }
            self.state.epoch = epoch + 1
            last = self.state.epoch == self.config.epochs
            if self.rank == 0 and (self.state.epoch % self.config.val_every == 0 or last):
                record["val_loss"] = self.validate()
                if record["val_loss"] < self.state.best_val:
                    self.state.best_val = record["val_loss"]
                    self.save("best", record["val_loss"], with_train_state=False)
            record["seconds"] = time.perf_counter() - start
            self.state.history.append(record)
            self.save("last", record.get("val_loss"), with_train_state=True)
            if on_epoch is not None and self.rank == 0:
                on_epoch(record)
        return self.state


def setup_distributed(device: str | torch.device | None = None) -> bool:
    """Initialise the process group when launched by ``torchrun`` (WORLD_SIZE > 1).

    The backend follows ``device``, the device this process computes on (None: the CPU): NCCL for
    CUDA, with this process's GPU made current, gloo for the CPU and MPS. CUDA merely being present
    does not choose NCCL, whose collectives take GPU tensors only.
    """
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or dist.is_initialized():
        return False
    backend = distributed_backend(device)
    if backend == "nccl":
        torch.cuda.set_device(torch.device(device))
    dist.init_process_group(backend)
    return True
