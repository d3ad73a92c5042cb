"""``gftd plugins`` from its stored listing: the same output, no plugin import, rebuilt whenever a plugin changes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gftd_core.cli import state
from gftd_core.cli.app import main
from gftd_core.host import listing

PLUGIN = """
from gftd_core.plugin import Term, hookimpl


class {cls}(Term):
    \"\"\"A term of the listing tests.\"\"\"

    name = "{name}"

    def loss(self, ctx):
        return ctx.world.sum() * 0


@hookimpl
def register_guidance(register):
    register({cls}.name, {cls})
"""


def _run(*args: str) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(list(args))
    assert exit_.value.code in (0, None)


def _listing(capsys: pytest.CaptureFixture[str], *args: str) -> list[dict]:
    _run(*args, "plugins", "--json")
    return json.loads(capsys.readouterr().out)


def _forbid_loading(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(self: state.CliState) -> None:
        raise AssertionError("the plugins were loaded")

    monkeypatch.setattr(state.CliState, "registries", refuse)


def test_a_second_listing_is_read_back_without_loading_a_plugin(capsys, monkeypatch) -> None:
    first = _listing(capsys)
    _forbid_loading(monkeypatch)
    assert _listing(capsys) == first
    _run("plugins")  # the table too
    assert "rec" in capsys.readouterr().out


def test_refresh_loads_the_plugins_again(capsys, monkeypatch) -> None:
    _listing(capsys)
    _forbid_loading(monkeypatch)
    with pytest.raises(AssertionError, match="loaded"):
        _run("plugins", "--refresh")


def test_an_edited_plugin_file_rebuilds_the_listing(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "local.py").write_text(PLUGIN.format(cls="First", name="first_term"))
    names = {r["name"] for r in _listing(capsys, "--plugins-dir", str(folder))}
    assert "first_term" in names
    (folder / "local.py").write_text(PLUGIN.format(cls="Second", name="second_term_longer"))
    names = {r["name"] for r in _listing(capsys, "--plugins-dir", str(folder))}
    assert "second_term_longer" in names and "first_term" not in names
    assert "second_term_longer" not in {r["name"] for r in _listing(capsys)}  # without the folder


def test_a_newly_installed_plugin_is_listed(install_fake_plugin, capsys) -> None:
    before = {r["name"] for r in _listing(capsys)}
    install_fake_plugin("mine", "listing_fake_mod", PLUGIN.format(cls="Fake", name="fake_listed"))
    after = {r["name"] for r in _listing(capsys)}
    assert after == before | {"fake_listed"}


def test_blocking_a_plugin_changes_the_listing(capsys, monkeypatch) -> None:
    assert "keepout" in {r["name"] for r in _listing(capsys)}
    monkeypatch.setenv("GFTD_BLOCK_PLUGINS", "keepout")
    assert "keepout" not in {r["name"] for r in _listing(capsys)}


def test_an_unwritable_cache_folder_only_costs_the_imports(tmp_path: Path, capsys, monkeypatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("GFTD_CACHE_DIR", str(blocker / "cache"))
    assert _listing(capsys) == _listing(capsys)
    assert listing.cached_rows(listing.fingerprint()) is None


def test_a_damaged_cache_file_is_rebuilt(capsys) -> None:
    first = _listing(capsys)
    listing.cache_file().write_text("{not json")
    assert _listing(capsys) == first
    assert listing.cached_rows(listing.fingerprint()) == first


def test_the_stored_listing_needs_no_torch(tmp_path: Path) -> None:
    """The whole point: a repeated ``gftd plugins`` in a fresh process does not import torch."""
    probe = (
        "import sys\nfrom gftd_core.cli.app import main\n"
        "try:\n    main(['plugins', '--json'])\nexcept SystemExit:\n    pass\n"
        "print('torch' in sys.modules, file=sys.stderr)"
    )
    env = {**os.environ, "GFTD_CACHE_DIR": str(tmp_path / "cache")}
    runs = [subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[0].stderr[-500:]
    assert [r.stderr.strip().splitlines()[-1] for r in runs] == ["True", "False"]
    assert runs[0].stdout == runs[1].stdout
