"""Start-up: what ``gftd`` imports before it needs torch, and when the fused edge kernel compiles."""

from __future__ import annotations

import functools
import gc
import importlib
import subprocess
import sys

import pytest

from gftd_core.cli import app as cli_app
from gftd_core.host import runtime
from gftd_core.model import edge_kernels


def _imports_torch(code: str) -> bool:
    probe = f"import sys\n{code}\nprint('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1] == "True"


def test_the_command_line_and_the_data_modules_import_without_torch() -> None:
    """``gftd --help`` lists every command without importing one; ``gftd data ...`` reads files with numpy."""
    assert not _imports_torch("import gftd_core.cli.app")
    assert not _imports_torch("import gftd_core.host.runtime, gftd_core.data.root, gftd_core.data.fetch")
    assert not _imports_torch("import gftd_core.data.windows, gftd_core.data.sgan")
    assert _imports_torch("from gftd_core.data import Batch")  # the package's names still import, on access


def test_help_lists_the_lazy_commands_without_importing_them(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli_app.main(["--help"])
    out = capsys.readouterr().out
    for name in cli_app.LAZY_COMMANDS:
        assert name in out


@pytest.mark.parametrize("name", list(cli_app.LAZY_COMMANDS))
def test_each_lazy_commands_line_is_the_start_of_its_own_help(name: str) -> None:
    module, attribute, short = cli_app.LAZY_COMMANDS[name]
    command = cli_app.load_command(name, getattr(importlib.import_module(module), attribute))
    assert command.name == name
    assert " ".join((command.help or "").split()).startswith(short.rstrip(".")), (name, command.help)


def test_imports_run_with_the_collector_off_and_the_first_freezes_what_it_loaded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The lazy import pauses the cyclic collector (not under torchrun), freezes the imported objects
    (the first time in a process) and turns it back on, also when the import fails; a collector
    switched off stays off."""
    gc.unfreeze()
    monkeypatch.setattr(runtime, "_FREEZE_IMPORTS", [True])  # as the gftd console entry point sets it
    try:
        monkeypatch.setenv("WORLD_SIZE", "2")
        with runtime.collector_paused():
            assert gc.isenabled(), "a torchrun process leaves the collector alone"
        assert gc.get_freeze_count() == 0
        monkeypatch.delenv("WORLD_SIZE")
        with runtime.collector_paused():
            assert not gc.isenabled()
            loaded = [[i] for i in range(10)]
        frozen = gc.get_freeze_count()
        assert gc.isenabled() and frozen >= len(loaded)
        with runtime.collector_paused():
            more = [[i] for i in range(10)]
        assert gc.get_freeze_count() == frozen and more  # frozen once a process
        with pytest.raises(ModuleNotFoundError), runtime.collector_paused():
            importlib.import_module("gftd_core.no_such_module")
        assert gc.isenabled()
        gc.disable()
        with runtime.collector_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
        gc.unfreeze()


def test_a_command_imported_from_the_console_leaves_the_collector_on() -> None:
    probe = (
        "import gc, sys\nfrom gftd_core.cli.app import main\nsys.argv = ['gftd', 'sample', '--help']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(gc.isenabled(), gc.get_freeze_count() > 0, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "True True True"


def test_compiling_waits_until_a_run_has_shown_itself_long(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(runtime.COMPILE_ENV, raising=False)
    monkeypatch.setattr(edge_kernels, "_compiled", functools.cache(lambda slope: None))
    monkeypatch.setattr(edge_kernels, "_eager_work", [0])
    big = edge_kernels.COMPILE_AFTER_ELEMENTS // 3 + 1
    assert [edge_kernels.worth_compiling(big) for _ in range(4)] == [False, False, False, True]
    monkeypatch.setattr(edge_kernels, "_eager_work", [0])
    monkeypatch.setenv(runtime.COMPILE_ENV, "1")
    assert edge_kernels.worth_compiling(1)  # GFTD_COMPILE=1: at the first large call


def test_the_compile_cache_is_a_persistent_folder(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv("TORCHINDUCTOR_CACHE_DIR", raising=False)
    monkeypatch.setenv(runtime.CACHE_ENV, str(tmp_path / "cache"))
    assert runtime.configure_compile_cache() == tmp_path / "cache" / "inductor"
    assert (tmp_path / "cache" / "inductor").is_dir()
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "mine"))
    assert runtime.configure_compile_cache() == tmp_path / "mine"  # the user's choice stays
