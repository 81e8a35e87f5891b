"""Ctrl-C and SIGTERM: stop a long command promptly, and tell the user's signal from a
``KeyboardInterrupt`` raised by code.

CasADi checks Python's signals during an IPOPT solve and turns the ``KeyboardInterrupt``
into a failed solve (status ``NonIpopt_Exception_Thrown``) instead of letting it through;
a dataset build would then record the lap as failed and go on. While :func:`stop_on_signals`
is active, SIGINT and SIGTERM set a flag (and raise ``KeyboardInterrupt`` as usual, which
cuts the solve short), and every solve calls :func:`raise_if_interrupted` right after
IPOPT returns, so the interrupt reaches the command and nothing is stored from the solve.

A signal that lands while C code runs a Python callback (numba compiling a kernel calls
back into llvmlite) raises the ``KeyboardInterrupt`` inside the callback, where the C
caller swallows it and Python prints it as "Exception ignored". Within the block such an
interrupt is not printed: it is raised again a moment later (SIGALRM), from Python code.

Nor is it raised while ``exec`` or ``eval`` runs source text (dataclasses, named tuples and
numba make functions so): a ``KeyboardInterrupt`` out of source text sets CPython's
"unhandled interrupt" mark even when the command catches it, and ``python -m`` then ends the
process with SIGINT at exit instead of its status. It is raised a moment later, once out.

>>> user_interrupted()
False
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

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


_REDELIVER_S = 0.01
"""How long after a swallowed interrupt it is raised again: long enough to leave the callback."""


_owner: list[int] = []
"""The process that installed the handlers (a forked copy inherits them, not the role)."""


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if _owner and os.getpid() != _owner[0]:
        _as_a_copy(signum)
        return
    _received.append(signum)
    if _in_source_text(frame):
        signal.setitimer(signal.ITIMER_REAL, _REDELIVER_S)
        return
    raise KeyboardInterrupt


def _in_source_text(frame: FrameType | None) -> bool:
    """Whether ``frame`` runs inside the top level of source text given to exec() or eval()
    (``<string>`` and the like), below the program's own first frame (``python -c``'s)."""
    while frame is not None and frame.f_back is not None:
        code = frame.f_code
        if code.co_name == "<module>" and code.co_filename.startswith("<"):
            return True
        frame = frame.f_back
    return False


def _as_a_copy(signum: int) -> None:
    # A forked worker holds these handlers until its own set-up replaces them. The command
    # that made it answers the user's Ctrl-C; a SIGTERM from it ends the copy at once and
    # without a traceback, as it would a process that never had the handler.
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)


def _on_redelivery(signum: int, frame: FrameType | None) -> None:
    if _in_source_text(frame):
        signal.setitimer(signal.ITIMER_REAL, _REDELIVER_S)  # not yet: still in source text
        return
    raise KeyboardInterrupt  # the user's signal is on record already


def _unraisable_hook(previous: Callable[[Any], object]) -> Callable[[Any], None]:
    def hook(unraisable: Any) -> None:  # sys.UnraisableHookArgs
        if _received and issubclass(unraisable.exc_type, KeyboardInterrupt):
            signal.setitimer(signal.ITIMER_REAL, _REDELIVER_S)  # again, once out of the callback
            return
        previous(unraisable)
    return hook


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM wait, blocked, and arrive as it ends.

    For the import of a compiled library that runs Python code from C++ (torch's, through
    pybind11): a ``KeyboardInterrupt`` raised there is not caught on the C++ side, which
    ends the process by ``std::terminate`` instead of the command's interrupt. Threads the
    library starts meanwhile keep the signals blocked, so they arrive in this one.
    """
    held = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM record themselves and raise KeyboardInterrupt
    (again, if C code swallowed it in a callback).

    Outside the main thread (where Python cannot install handlers) it does nothing. The
    previous handlers and an empty record are restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _owner[:] = [os.getpid()]
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, _on_redelivery)
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable_hook(previous_hook)
    _received.clear()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        sys.unraisablehook = previous_hook
        for s, handler in previous.items():
            signal.signal(s, handler)
        _received.clear()
        _owner.clear()
