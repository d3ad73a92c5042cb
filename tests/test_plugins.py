"""Discovery through the ``gftd`` entry-point group, blocking, broken plugins."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from gftd_core.host.errors import DuplicateComponentError, PluginError
from gftd_core.host.loading import load_registries

GOOD = """
from pydantic import BaseModel, ConfigDict
from gftd_core.host.hookspecs import hookimpl

class P(BaseModel):
    model_config = ConfigDict(extra="forbid")
    v_max: float = 2.0

def make(v_max):
    '''Penalise fast agents.'''
    return ("fast", v_max)

@hookimpl
def register_guidance(register):
    register("fast", make, P)
"""


def test_builtins_come_through_entry_points():
    regs = load_registries()
    assert "noise" in regs.corruption and "missing" in regs.corruption
    comp = regs.corruption.get("noise")
    assert comp.provider.distribution == "gftd" and comp.provider.plugin == "guidance"
    assert regs.dataset.get("eth_ucy").provider.plugin == "core"


def test_a_third_party_distribution_is_found_with_its_version(install_fake_plugin):
    install_fake_plugin("fastplug", "fastplug_mod", GOOD, dist="gftd-fast", version="1.2.3")
    comp = load_registries().guidance.get("fast")
    assert (comp.provider.distribution, comp.provider.version) == ("gftd-fast", "1.2.3")
    assert comp.create(v_max=3.0) == ("fast", 3.0)


def test_blocked_plugins_are_skipped(install_fake_plugin, monkeypatch):
    install_fake_plugin("fastplug", "fastplug_mod2", GOOD)
    monkeypatch.setenv("GFTD_BLOCK_PLUGINS", "fastplug, keepout")
    assert "fast" not in load_registries().guidance
    assert "fast" not in load_registries(blocked={"fastplug"}).guidance
    monkeypatch.setenv("GFTD_BLOCK_PLUGINS", "fastplug, other")  # a typo is an error, not a silent no-op
    with pytest.raises(PluginError, match="names no plugin called other"):
        load_registries()


def test_a_plugin_that_fails_to_import_is_named(install_fake_plugin):
    install_fake_plugin("broken", "broken_mod", "import not_a_module_anywhere\n")
    with pytest.raises(PluginError, match="plugin 'broken' .*failed to import.*GFTD_BLOCK_PLUGINS=broken"):
        load_registries()


def test_a_plugin_raising_in_its_hook_is_named(install_fake_plugin):
    src = (
        "from gftd_core.host.hookspecs import hookimpl\n"
        "@hookimpl\ndef register_guidance(register):\n    raise KeyError('x')\n"
    )
    install_fake_plugin("raiser", "raiser_mod", src)
    with pytest.raises(PluginError, match="plugin 'raiser' raised in register_guidance"):
        load_registries()


def test_misspelt_hooks_are_caught(install_fake_plugin):
    src = "from gftd_core.host.hookspecs import hookimpl\n@hookimpl\ndef register_guidence(register):\n    pass\n"
    install_fake_plugin("typo", "typo_mod", src)
    with pytest.raises(PluginError, match="register_guidence"):
        load_registries()


def test_a_clash_with_a_builtin_names_both(install_fake_plugin):
    src = GOOD.replace('register("fast"', 'register("noise"').replace("register_guidance", "register_corruptions")
    install_fake_plugin("clash", "clash_mod", src, dist="gftd-clash")
    with pytest.raises(DuplicateComponentError, match="gftd-clash.*|.*gftd-clash"):
        load_registries()


def test_local_plugin_files_load_from_a_folder(tmp_path):
    folder = tmp_path / "local"
    folder.mkdir()
    (folder / "myterm.py").write_text(GOOD)
    comp = load_registries(plugins_dirs=[folder]).guidance.get("fast")
    assert comp.provider.plugin == "myterm" and comp.provider.version == "local"
    with pytest.raises(PluginError, match="does not exist"):
        load_registries(plugins_dirs=[tmp_path / "missing"])


def test_core_never_imports_gftd_guidance():
    core = Path(__file__).resolve().parents[1] / "gftd_core"
    for path in core.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any(n.split(".")[0] == "gftd_guidance" for n in names), f"{path} imports gftd_guidance"
    code = (
        "import pkgutil, importlib, sys, gftd_core\n"
        "for m in pkgutil.walk_packages(gftd_core.__path__, 'gftd_core.'):\n"
        "    importlib.import_module(m.name)\n"
        "assert not any(k.startswith('gftd_guidance') for k in sys.modules), 'gftd_guidance imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# -- plugin calls: the time limit ----------------------------------------------------------------------


def test_the_time_limit_stops_a_call_and_leaves_sigalrm_as_it_was(monkeypatch):
    import signal
    import time

    from gftd_core.host.guard import PluginTimeout, plugin_call, plugin_session

    monkeypatch.setenv("GFTD_PLUGIN_TIMEOUT", "0.2")
    with pytest.raises(PluginTimeout, match=r"guidance 'slow' took longer than 0\.2 s"):
        with plugin_session(), plugin_call("guidance 'slow'"):
            time.sleep(5)
    assert signal.getsignal(signal.SIGALRM) == signal.SIG_DFL
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    with plugin_call("guidance 'quick'"):  # a call that ends in time, alone: no timer left behind
        pass
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


STOPPED_CALL = """
import time
from gftd_core.host.guard import plugin_call, plugin_session
with plugin_session(), plugin_call("guidance 'paused'"):
    print("started", flush=True)
    time.sleep(1.5)
print("finished", flush=True)
"""


@pytest.mark.parametrize("stopped", [True, False])
def test_time_spent_stopped_does_not_count_against_the_limit(stopped: bool):
    """A call under a 0.5 s limit, sleeping 1.5 s: stopped (SIGSTOP) for most of it and continued, it
    finishes; left alone, it is stopped by the limit (so the test can fail)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "GFTD_PLUGIN_TIMEOUT": "0.5"}
    child = subprocess.Popen([sys.executable, "-c", STOPPED_CALL], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=env)  # fmt: skip
    assert child.stdout.readline().strip() == "started"
    if stopped:
        child.send_signal(signal.SIGSTOP)
        time.sleep(1.0)
        child.send_signal(signal.SIGCONT)
    out, err = child.communicate(timeout=30)
    if stopped:
        assert child.returncode == 0 and out.strip() == "finished", err
    else:
        assert child.returncode != 0 and "guidance 'paused' took longer than 0.5 s" in err


def test_a_programs_own_sigalrm_handler_is_left_alone(monkeypatch):
    import signal

    from gftd_core.host.guard import plugin_call

    monkeypatch.setenv("GFTD_PLUGIN_TIMEOUT", "0.2")
    mine = signal.signal(signal.SIGALRM, lambda *_: None)
    try:
        handler = signal.getsignal(signal.SIGALRM)
        with plugin_call("guidance 'x'"):
            assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0), "no timer armed under a foreign handler"
        assert signal.getsignal(signal.SIGALRM) is handler
    finally:
        signal.signal(signal.SIGALRM, mine)
