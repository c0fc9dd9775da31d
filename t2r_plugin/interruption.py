"""Stopping a command: the stop signals' handler, the stop it records, and holding signals back.

SIGINT (Ctrl-C), SIGTERM and SIGHUP stop ``t2r``: its handler (:func:`stop`) raises
:class:`~t2r_plugin.errors.Interrupted`, a ``KeyboardInterrupt``, so every ``finally`` and
``except BaseException`` cleanup of the atomic writers runs on the way out.

Python's own SIGINT handler (``KeyboardInterrupt``) is not enough, seen with ``t2r synth``
stopped right after it started, in the environment of a late test worker (Python 3.11.7; the
probe's interrupted synth: 2 of 80 runs lost the stop, 0 of 80 with this module):

* Python runs a handler at the next bytecode boundary of the main thread, which can be inside
  a weakref callback or a module's initialisation in C code that drops the exception or turns
  it into another (importlib's module-lock callback while PIL was imported; Cython's ABC
  registration while ``numpy.random`` was; numpy re-raises a failed import as ``ImportError``):
  the command went on writing 40,000 frames, or failed with the wrong error.
* After a ``KeyboardInterrupt`` during an import (seen raised in ``namedtuple``'s ``eval``
  while ``numpy.random`` was imported) the interpreter ended the process by SIGINT (status -2)
  although ``t2r`` had caught it and returned 130: CPython keeps an "unhandled Ctrl-C" mark
  that it sets for ``KeyboardInterrupt`` itself only (an exact-type check), not a subclass.
  Interrupting ``import numpy.random, PIL.Image`` at random moments: 1 run in 200 ended by
  SIGINT with Python's handler, none with :func:`stop`.

So :func:`stop` records the stop, then raises :class:`~t2r_plugin.errors.Interrupted` (a
subclass) for SIGINT too; the places that must not go on after a stop call
:func:`raise_if_stopped`: each step of :func:`~t2r_plugin.progress.track` (the long loops of
``synth``, ``create-data``, ``stats``, the evaluation), the points where outputs are swapped in
(:mod:`t2r_plugin.io.outputs`) and ``t2r`` when the command returns or fails. A stop whose
exception was lost still ends the command, before it changes an output, with the signal's
status.

Light: the standard library only.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable, Iterator, List, Optional

from t2r_plugin.errors import Interrupted

__all__ = [
    'STOP_SIGNALS',
    'stop',
    'stop_requested',
    'clear_stop',
    'raise_if_stopped',
    'install_stop_handlers',
    'ignore_stop_signals',
    'signals_held',
]

#: The signals that stop a command (SIGHUP where the platform has it).
STOP_SIGNALS = tuple(
    s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, 'SIGHUP', None)) if s
)

# The first stop signal received since the last clear_stop(), or None.
_first_stop: Optional[int] = None


def stop(signum: int, frame=None) -> None:
    """The stop signals' handler: record the stop, then raise :class:`Interrupted`.

    Args:
        signum: The signal number.
        frame: The interrupted frame (unused; the handler signature).

    Raises:
        Interrupted: Always.
    """
    global _first_stop
    if _first_stop is None:
        _first_stop = signum
    raise Interrupted(signum)


def stop_requested() -> Optional[int]:
    """The first stop signal received since :func:`clear_stop`, or None."""
    return _first_stop


def clear_stop() -> None:
    """Forget the stops received (a command starts with none)."""
    global _first_stop
    _first_stop = None


def raise_if_stopped() -> None:
    """Raise :class:`Interrupted` again if a stop signal came, wherever its exception went.

    Raises:
        Interrupted: For the first stop signal received since :func:`clear_stop`.
    """
    if _first_stop is not None:
        raise Interrupted(_first_stop)


def install_stop_handlers() -> Callable[[], None]:
    """Make SIGINT, SIGTERM and SIGHUP call :func:`stop`; returns what restores the handlers.

    Only in the main thread (elsewhere handlers cannot be set: nothing changes), and SIGINT
    only where it has Python's own handler (an application that set its own keeps it).
    """
    saved = {}
    if threading.current_thread() is threading.main_thread():
        for signum in STOP_SIGNALS:
            current = signal.getsignal(signum)
            if signum == signal.SIGINT and current is not signal.default_int_handler:
                continue
            saved[signum] = signal.signal(signum, stop)

    def restore() -> None:
        for signum, handler in saved.items():
            signal.signal(signum, handler)

    return restore


def ignore_stop_signals() -> None:
    """Ignore SIGINT, SIGTERM and SIGHUP from now on (in the main thread; elsewhere nothing)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold back SIGINT / SIGTERM / SIGHUP for the block (delivered when it ends).

    Used around the renames that swap outputs in, so that an interruption cannot leave half
    of them, and around making a temporary file or folder until its name is kept for the
    cleanup. In the main thread the stop signals' Python handlers are replaced by one that
    records the signal, and the handler the signal had is called with it when the block ends
    (:func:`stop` raises :class:`Interrupted`, Python's SIGINT handler ``KeyboardInterrupt``;
    where a signal had its default action it is raised again). A signal mask alone is not
    enough: a process-directed signal goes to any thread that does not block it (torch's and
    the test runner's threads), and Python then runs the handler in the main thread all the
    same. Elsewhere (another thread, no POSIX masks) the calling thread's mask is set, or the
    block just runs.
    """
    if threading.current_thread() is not threading.main_thread():
        mask = getattr(signal, 'pthread_sigmask', None)
        if mask is None:
            yield
            return
        old = mask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            yield
        finally:
            mask(signal.SIG_SETMASK, old)
        return
    pending: List[int] = []
    saved = {}
    for signum in STOP_SIGNALS:
        if signal.getsignal(signum) is not None:  # None: set outside Python, left as it is
            saved[signum] = signal.signal(signum, lambda s, frame: pending.append(s))
    try:
        yield
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(pending):  # each signal once, in the order they came
            handler = saved[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)
