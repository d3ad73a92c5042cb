"""Calls into plugin code: a time limit, and failures as one-line :class:`PluginError`.

Plugin code runs inside the host at four places: its import, its registration hooks, a guidance
term's loss and a condition operator's ``apply`` at every sampling step. :func:`plugin_call` wraps
each. An exception (``SystemExit`` too) becomes a :class:`PluginError` naming the component, chained
to the original so that the Python API keeps its traceback; a call that runs past the time limit is
stopped with :class:`PluginTimeout`.

Environment: ``GFTD_PLUGIN_TIMEOUT``, seconds a single call may take (default
:data:`DEFAULT_TIMEOUT`; ``0`` turns the limit off). The limit is a POSIX interval timer
(``SIGALRM``), so it applies in the main thread on systems that have one and only while no other
``SIGALRM`` handler is installed; code stuck inside one C call is stopped when that call returns.
"""

from __future__ import annotations

import math
import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from gftd_core.host.errors import GftdError, ParameterError, PluginError

TIMEOUT_ENV = "GFTD_PLUGIN_TIMEOUT"
DEFAULT_TIMEOUT = 60.0
"""Seconds one plugin call may take: far beyond any term's loss or any import, short of a hang."""


class PluginTimeout(PluginError):
    """A plugin call ran past ``GFTD_PLUGIN_TIMEOUT`` seconds."""


def plugin_timeout() -> float | None:
    """The per-call limit from ``GFTD_PLUGIN_TIMEOUT`` (None: no limit)."""
    raw = os.environ.get(TIMEOUT_ENV, "").strip()
    if not raw:
        return DEFAULT_TIMEOUT
    try:
        seconds = float(raw)
    except ValueError:
        seconds = math.nan
    if not math.isfinite(seconds) or seconds < 0:
        raise ParameterError(f"{TIMEOUT_ENV}={raw!r:.40}: expected seconds (a number >= 0; 0 turns the limit off)")
    return seconds or None


def _alarm_free() -> bool:
    """Whether this thread may arm ``SIGALRM``: POSIX, the main thread, no handler but the default."""
    if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        return False
    return signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)


@contextmanager
def time_limit(what: str, hint: str = "") -> Iterator[None]:
    """Stop the body with :class:`PluginTimeout` (``"<what> took longer than S s..."``) past the limit."""
    seconds = plugin_timeout()
    if seconds is None or not _alarm_free():  # no limit, or an outer call (or the user) holds the alarm
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise PluginTimeout(f"{what} took longer than {seconds:g} s ({TIMEOUT_ENV} sets the limit, 0: none){hint}")

    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)


@contextmanager
def plugin_call(what: str, hint: str = "") -> Iterator[None]:
    """Run the body as plugin code called ``what`` (``"guidance 'speed' at step t=40"``).

    A :class:`GftdError` passes through; any other exception, ``SystemExit`` included, becomes
    ``PluginError("<what> raised <Type>: <message><hint>")``; past the time limit, :class:`PluginTimeout`.
    """
    with time_limit(what, hint):
        try:
            yield
        except GftdError:
            raise
        except (Exception, SystemExit) as exc:
            message = " ".join(str(exc).split())[:200]
            raise PluginError(f"{what} raised {type(exc).__name__}: {message}{hint}") from exc
