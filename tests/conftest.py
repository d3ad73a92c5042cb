"""Shared fixtures: fake installed plugin distributions on a temporary sys.path."""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import torch
from torch._dynamo.utils import counters

from gftd_core.cli.app import main
from gftd_core.host.loading import load_registries
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer


@pytest.fixture(autouse=True)
def _own_cache_dir(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test gets an empty gftd cache folder (the stored ``gftd plugins`` listing): the user's stays untouched
    and no test reads another's listing."""
    monkeypatch.setenv("GFTD_CACHE_DIR", str(tmp_path_factory.mktemp("gftd-cache")))


@pytest.fixture
def install_fake_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., Path]:
    """Write ``module.py`` plus a ``.dist-info`` with a ``gftd`` entry point.

    Returns the site folder; the distribution is visible to importlib.metadata
    for the rest of the test only.
    """
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delenv("GFTD_BLOCK_PLUGINS", raising=False)

    def install(ep_name: str, module: str, source: str, dist: str = "fake-plugin", version: str = "0.3") -> Path:
        (site / f"{module}.py").write_text(textwrap.dedent(source))
        info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
        info.mkdir(exist_ok=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
        eps = info / "entry_points.txt"
        old = eps.read_text() if eps.exists() else "[gftd]\n"
        eps.write_text(old + f"{ep_name} = {module}\n")
        return site

    return install


def write_synthetic_scene(path: Path, agents: int = 4, frames: int = 40, seed: int = 0) -> None:
    """A Social-GAN style file: ``agents`` walkers on straight, slightly noisy lines."""
    import numpy as np

    rng = np.random.default_rng(seed)
    lines = []
    for a in range(agents):
        start, vel = rng.uniform(-5, 5, 2), rng.uniform(-1.5, 1.5, 2)
        first = int(rng.integers(0, 10))
        for f in range(first, frames):
            x, y = start + vel * 0.4 * f + rng.normal(0, 0.02, 2)
            lines.append((f * 10, a + 1, x, y))
    lines.sort()
    path.write_text("".join(f"{f:.1f}\t{p:.1f}\t{x:.3f}\t{y:.3f}\n" for f, p, x, y in lines))


@pytest.fixture
def fresh_dynamo() -> Iterator[None]:
    """Dynamo's compiled graphs and counters emptied before and after a test (the ``torch.compile`` tests)."""
    torch._dynamo.reset()
    counters.clear()
    yield
    torch._dynamo.reset()


@pytest.fixture
def synthetic_root(tmp_path: Path) -> Path:
    """A tiny ETH/UCY-layout data root (split ``eth``: train, val, test)."""
    root = tmp_path / "eth_ucy"
    for seed, part in enumerate(["train", "val", "test"]):
        folder = root / "eth" / part
        folder.mkdir(parents=True)
        write_synthetic_scene(folder / f"scene_{part}.txt", agents=5 if part == "train" else 3, seed=seed)
    return root


TINY_CONFIG = """
split = "eth"
pca_k = 4
diffusion_steps = 10
epochs = 2
batch_size = 8
val_every = 1
ema_decay = 0.9

[denoiser]
name = "gat"
params = { hidden = 16, layers = 1, time_embed_dim = 8 }
"""


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_CONFIG)
    return path


TINY_EPOCHS = 20


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny GAT model (10 diffusion steps) trained for 20 epochs on the synthetic data root (~1 s).

    Cached under the session's base temp folder, so modules that import this
    fixture share one training run.
    """
    base = tmp_path_factory.getbasetemp() / "tiny_checkpoint"
    best = base / "run" / "best"
    if (best / "model.json").exists():
        return best
    root = base / "eth_ucy"
    for seed, part in enumerate(["train", "val", "test"]):
        folder = root / "eth" / part
        folder.mkdir(parents=True)
        write_synthetic_scene(folder / f"scene_{part}.txt", agents=5 if part == "train" else 3, seed=seed)
    config = base / "tiny.toml"
    config.write_text(TINY_CONFIG)
    make_trainer(config, root, base / "run", f"epochs={TINY_EPOCHS}", "lr=0.01").fit()
    return best


def make_trainer(config: Path, root: Path, out: Path, *overrides: str) -> Trainer:
    """A :class:`Trainer` of ``config`` and ``key=value`` ``overrides`` on the data root ``root``, writing ``out``."""
    regs = load_registries()
    cfg = load_config(config, list(overrides), data_root=str(root))
    source = regs.dataset.create("eth_ucy", root=cfg.data_root, split=cfg.split)
    return Trainer(cfg, source.windows("train"), source.windows("val"), regs, out)


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``gftd ARGS`` in-process through ``main``: exit code, stdout, stderr."""
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    out = capsys.readouterr()
    code = exit_info.value.code
    return (0 if code is None else int(code)), out.out, out.err
