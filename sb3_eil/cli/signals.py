"""Stop signals as Ctrl-C: ``SIGTERM`` (a scheduler, ``timeout``, ``docker stop``) stops a command
the way ``SIGINT`` does, so what was learned and collected is kept and saved.

Inside :func:`stop_signals_as_interrupts`, ``SIGTERM`` raises :class:`Stopped`, a
``KeyboardInterrupt``: ``learn`` keeps the episodes in progress, ``sb3-eil train`` and ``sb3-eil
teleop`` save the model, and the command exits with ``128 +`` the signal's number
(:func:`exit_status`), as shells report a process ended by it: 130 for Ctrl-C, 143 for SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

#: The signals handled as Ctrl-C besides SIGINT (Python's own ``KeyboardInterrupt``).
STOP_SIGNALS = (signal.SIGTERM,)


class Stopped(KeyboardInterrupt):
    """A stop signal received (``SIGTERM``), raised as Ctrl-C's ``KeyboardInterrupt`` is.

    :param signum: the signal's number
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def stopped_how(error: KeyboardInterrupt) -> str:
    """What stopped the command, for messages: ``interrupted`` (Ctrl-C) or ``stopped by SIGTERM``."""
    signum = getattr(error, "signum", signal.SIGINT)
    return "interrupted" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"


def exit_status(error: KeyboardInterrupt) -> int:
    """``128 +`` the number of the signal behind an interrupt (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + int(getattr(error, "signum", signal.SIGINT))


def _raise_stopped(signum: int, frame: FrameType | None) -> None:
    raise Stopped(signum)


@contextmanager
def stop_signals_as_interrupts() -> Iterator[None]:
    """Within the block, :data:`STOP_SIGNALS` raise :class:`Stopped`; the handlers before are put
    back after it. Outside the main thread (where Python cannot set handlers) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _raise_stopped) for signum in STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            # None: a handler set outside Python (SDL's, when pygame's display was opened first)
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def ignore_stop_signals() -> None:
    """Ignore Ctrl-C and the stop signals from here on: a second one must not cut a save short."""
    for signum in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(signum, signal.SIG_IGN)
