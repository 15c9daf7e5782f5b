"""Stop signals as Ctrl-C: ``SIGTERM`` stops a command the way ``SIGINT`` does.

A scheduler, ``timeout`` and ``docker stop`` send ``SIGTERM``. What was learned and collected
is then kept and saved. Inside :func:`stop_signals_as_interrupts`, ``SIGTERM`` raises
:class:`Stopped`, a ``KeyboardInterrupt``. ``learn`` keeps the episodes in progress, and
``sb3-eil train`` and ``sb3-eil teleop`` save the model. The command exits with ``128 +`` the
signal's number (:func:`exit_status`), as shells report it: 130 for Ctrl-C, 143 for SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from types import FrameType
from typing import Any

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
    """What stopped the command, for messages: ``interrupted`` (Ctrl-C) or ``stopped by SIGTERM``.

    :param error: the interrupt
    """
    signum = getattr(error, "signum", signal.SIGINT)
    return "interrupted" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"


def exit_status(error: KeyboardInterrupt) -> int:
    """``128 +`` the number of the signal behind an interrupt: 130 for Ctrl-C, 143 for SIGTERM.

    :param error: the interrupt
    """
    return 128 + int(getattr(error, "signum", signal.SIGINT))


def _raise_stopped(signum: int, frame: FrameType | None) -> None:
    raise Stopped(signum)


@contextmanager
def _handled(signums: tuple[int, ...], handler: Any) -> Iterator[None]:
    """Within the block, ``signums`` go to ``handler``; the handlers before are put back after it.

    Outside the main thread, where Python cannot set handlers, it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, handler) for signum in signums}
    try:
        yield
    finally:
        for signum, before in previous.items():
            # None: a handler set outside Python (SDL's, when pygame's display was opened first)
            signal.signal(signum, signal.SIG_DFL if before is None else before)


def stop_signals_as_interrupts() -> AbstractContextManager[None]:
    """Within the block, :data:`STOP_SIGNALS` raise :class:`Stopped`, as Ctrl-C raises ``KeyboardInterrupt``."""
    return _handled(STOP_SIGNALS, _raise_stopped)


def stop_signals_ignored() -> AbstractContextManager[None]:
    """Within the block, Ctrl-C and the stop signals are ignored, so a second one cannot cut a save short."""
    return _handled((signal.SIGINT, *STOP_SIGNALS), signal.SIG_IGN)
