"""Ctrl-C and SIGTERM: stop a long command promptly, and tell the user's signal from a
``KeyboardInterrupt`` raised by code.

CasADi checks Python's signals during an IPOPT solve and turns the ``KeyboardInterrupt``
into a failed solve (status ``NonIpopt_Exception_Thrown``) instead of letting it through;
a dataset build would then record the lap as failed and go on. While :func:`stop_on_signals`
is active, SIGINT and SIGTERM set a flag (and raise ``KeyboardInterrupt`` as usual, which
cuts the solve short), and every solve calls :func:`raise_if_interrupted` right after
IPOPT returns, so the interrupt reaches the command and nothing is stored from the solve.

>>> user_interrupted()
False
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

_received: list[int] = []
"""Signals received while :func:`stop_on_signals` was active (the process's own record)."""


def user_interrupted() -> bool:
    """Whether the user (SIGINT or SIGTERM) asked the running command to stop."""
    return bool(_received)


def interrupt_signal() -> int | None:
    """The first signal received, or None."""
    return _received[0] if _received else None


def raise_if_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` when a signal came in (call it after every solver call).

    Raises:
        KeyboardInterrupt: SIGINT or SIGTERM was received.
    """
    if _received:
        raise KeyboardInterrupt


def _on_signal(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM record themselves and raise KeyboardInterrupt.

    Outside the main thread (where Python cannot install handlers) it does nothing. The
    previous handlers and an empty record are restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    _received.clear()
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _received.clear()
