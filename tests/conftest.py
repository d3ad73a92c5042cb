"""Shared fixtures: fake installed plugin distributions on a temporary sys.path."""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path

import pytest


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
