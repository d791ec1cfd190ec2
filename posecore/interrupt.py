"""How every command stops on a signal (docs/design.md, "Signals"): SIGINT, SIGTERM and SIGHUP
raise `Interrupted` (a KeyboardInterrupt) in the main thread, so `finally` blocks and context
managers clean up as they would for Ctrl-C; the command then prints one line and exits 128 +
the signal number (130, 143, 129). A second signal during the clean-up is ignored.

`c2f.cli.main` runs every subcommand under `stop_signals()`; a command with its own clean-up
(`c2f synth` kills its workers) catches `Interrupted` itself and uses `exit_code`.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: signals that stop a command cleanly; the exit code is 128 + the signal number
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by one of STOP_SIGNALS."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_stop_signal(signum, frame) -> None:
    for s in STOP_SIGNALS:  # a second signal must not interrupt the clean-up
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


def install() -> dict:
    """Make STOP_SIGNALS raise Interrupted; returns the previous handlers (none off the main
    thread, where Python cannot set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _on_stop_signal) for s in STOP_SIGNALS}


def restore(previous: dict) -> None:
    for s, handler in previous.items():
        signal.signal(s, handler)


@contextlib.contextmanager
def stop_signals() -> Iterator[None]:
    """STOP_SIGNALS raise Interrupted inside the block; the handlers before it are restored."""
    previous = install()
    try:
        yield
    finally:
        restore(previous)


def signum_of(exc: BaseException) -> int:
    """The signal an Interrupted (or a plain KeyboardInterrupt: SIGINT) stands for."""
    return int(getattr(exc, "signum", signal.SIGINT))


def exit_code(exc: BaseException) -> int:
    """128 + the signal number of an Interrupted or KeyboardInterrupt."""
    return 128 + signum_of(exc)


def signal_name(exc: BaseException) -> str:
    return signal.Signals(signum_of(exc)).name
