"""SIGTERM and SIGINT as a request to stop at the training loop's next safe point.

Raised where it lands, a KeyboardInterrupt can tear a library's set-up: dm_control creates its GL context on the
first render, and an interrupt inside it leaves a half-built `MjrContext` (a traceback from its `__del__`) and can
make Python end with -SIGINT whatever exit code was asked for. So a process that trains calls `defer()` first
thing: each signal is then only noted, and `check()` raises it as KeyboardInterrupt(<signal name>) where the loop
calls it, between env steps of training and of evaluation, never inside a write, a render or an import. The same
signal again before the loop reached a safe point raises at once (Ctrl-C twice: a way out of anything that hangs).

Without `defer()` (tests, notebooks) the signals keep Python's defaults and `check()` does nothing.
"""

from __future__ import annotations

import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested: list[int] = []  # signals noted and not yet raised; process-wide, as signal handlers are


def _note(signum, frame) -> None:
    if signum in _requested:
        _requested.clear()
        raise KeyboardInterrupt(signal.Signals(signum).name)
    _requested.append(signum)


def defer() -> None:
    """From now on SIGINT and SIGTERM wait for the next `check()` (main thread only, as `signal.signal`)."""
    _requested.clear()
    for sig in SIGNALS:
        signal.signal(sig, _note)


def restore() -> None:
    """Python's defaults again: SIGINT raises where it lands, SIGTERM ends the process."""
    _requested.clear()
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def check() -> None:
    """A safe point: raise the first signal noted since the last one raised, as KeyboardInterrupt(<its name>)."""
    if _requested:
        name = signal.Signals(_requested[0]).name
        _requested.clear()
        raise KeyboardInterrupt(name)
