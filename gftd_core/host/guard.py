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
Time the process spends stopped (``SIGSTOP``, Ctrl-Z) does not count: a ``SIGCONT`` starts the call's
limit over. Because Python runs a ``SIGCONT`` handler after a ``SIGALRM`` delivered with it, a timer that
fires on a call that used under half its limit in CPU time waits one grace period (at most
:data:`GRACE` s) for such a ``SIGCONT`` before it stops the call.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from gftd_core.host.errors import GftdError, ParameterError, PluginError

TIMEOUT_ENV = "GFTD_PLUGIN_TIMEOUT"
DEFAULT_TIMEOUT = 60.0
"""Seconds one plugin call may take: far beyond any term's loss or any import, short of a hang."""
GRACE = 1.0
"""Seconds a fired timer waits for a ``SIGCONT`` on a call that was not computing (see the module doc)."""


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


@dataclass
class _Alarm:
    """The installed handler's state: the limit, the call it is armed for (empty: none), the process CPU
    time when it was armed, whether a ``SIGCONT`` arrived since, and whether its grace period runs."""

    seconds: float
    what: str = ""
    hint: str = ""
    cpu_start: float = 0.0
    resumed: bool = False
    waiting: bool = False

    def arm(self) -> None:
        """Start the call's limit afresh: the timer, the CPU-time mark and the flags."""
        self.cpu_start, self.resumed, self.waiting = time.process_time(), False, False
        signal.setitimer(signal.ITIMER_REAL, self.seconds)


_alarm: _Alarm | None = None


def _on_alarm(signum: int, frame: Any) -> None:
    alarm = _alarm
    if alarm is not None and alarm.what:
        if alarm.resumed:  # the process was stopped and continued during the call: the limit starts over
            alarm.arm()
            return
        if not alarm.waiting and time.process_time() - alarm.cpu_start < alarm.seconds / 2:
            alarm.waiting = True  # not computing: stopped (a SIGCONT is on its way) or blocked
            signal.setitimer(signal.ITIMER_REAL, min(GRACE, alarm.seconds))
            return
    seconds, what, hint = (alarm.seconds, alarm.what, alarm.hint) if alarm else (0.0, "a plugin call", "")
    raise PluginTimeout(f"{what} took longer than {seconds:g} s ({TIMEOUT_ENV} sets the limit, 0: none){hint}")


def _on_continue(signum: int, frame: Any) -> None:
    if _alarm is not None and _alarm.what:
        _alarm.resumed = True


@contextmanager
def plugin_session() -> Iterator[_Alarm | None]:
    """Install the ``SIGALRM`` handler once for the plugin calls of the body (the sampler's loop makes
    hundreds: installing a handler costs more than arming the timer); None where no limit applies."""
    global _alarm
    if _alarm is not None:  # an outer session holds it
        yield _alarm
        return
    seconds = plugin_timeout()
    if seconds is None or not _alarm_free():
        yield None
        return
    _alarm = _Alarm(seconds)
    signal.signal(signal.SIGALRM, _on_alarm)
    own_continue = signal.getsignal(signal.SIGCONT) in (signal.SIG_DFL, None)
    if own_continue:
        signal.signal(signal.SIGCONT, _on_continue)
    try:
        yield _alarm
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        if own_continue:
            signal.signal(signal.SIGCONT, signal.SIG_DFL)
        _alarm = None


@contextmanager
def time_limit(what: str, hint: str = "") -> Iterator[None]:
    """Stop the body with :class:`PluginTimeout` (``"<what> took longer than S s..."``) past the limit."""
    with plugin_session() as alarm:
        if alarm is None or alarm.what:  # no limit, or an enclosing call is timed already
            yield
            return
        alarm.what, alarm.hint = what, hint
        alarm.arm()
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            alarm.what = alarm.hint = ""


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
