r"""Progress with an ETA for long command-line work, quiet when the output is not a terminal.

One line on stderr, rewritten in place (``\\r``) at most every :data:`MIN_INTERVAL_S`::

    create-data val: 412/1296  32% | 0:07 elapsed, ETA 0:15

Shown only when stderr is a terminal, so logs, pipes, CI and tests stay clean;
``T2R_PROGRESS=1`` forces it on, ``T2R_PROGRESS=0`` off. Light: the standard library only.
"""

from __future__ import annotations

import os
import sys
import time
from typing import IO, Iterable, Iterator, Optional, TypeVar

from t2r_plugin.interruption import raise_if_stopped

T = TypeVar('T')

#: Least time between two redraws (s).
MIN_INTERVAL_S = 0.2


def progress_enabled(stream: Optional[IO] = None) -> bool:
    """Whether progress is drawn on ``stream`` (default stderr): ``T2R_PROGRESS`` or a tty."""
    forced = os.environ.get('T2R_PROGRESS', '').strip()
    if forced in ('0', '1'):
        return forced == '1'
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a file
        return False


def format_duration(seconds: float) -> str:
    """``h:mm:ss`` or ``m:ss``."""
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f'{hours}:{minutes:02d}:{secs:02d}' if hours else f'{minutes}:{secs:02d}'


class Progress:
    """A progress line: ``update`` after each unit of work, ``close`` at the end.

    Args:
        total: Units of work (None: unknown, no percentage and no ETA).
        desc: What is being done.
        stream: Where to draw (default stderr).
        enabled: Force on or off (default: :func:`progress_enabled`).

    Example:
        >>> with Progress(len(frames), 'create-data train') as bar:
        ...     for frame in frames:
        ...         convert(frame)
        ...         bar.update()
    """

    def __init__(
        self,
        total: Optional[int] = None,
        desc: str = '',
        stream: Optional[IO] = None,
        enabled: Optional[bool] = None,
    ) -> None:
        self.total = total
        self.desc = desc
        self.stream = sys.stderr if stream is None else stream
        self.enabled = progress_enabled(self.stream) if enabled is None else enabled
        self.done = 0
        self.start = time.monotonic()
        self._last_draw = 0.0
        self._width = 0

    def line(self) -> str:
        """The text of the progress line now."""
        elapsed = time.monotonic() - self.start
        text = f'{self.desc}: {self.done}' if self.desc else f'{self.done}'
        if self.total:
            share = min(1.0, self.done / self.total)
            text += f'/{self.total} {100 * share:3.0f}%'
        text += f' | {format_duration(elapsed)} elapsed'
        if self.total and 0 < self.done < self.total:
            text += f', ETA {format_duration(elapsed / self.done * (self.total - self.done))}'
        return text

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done and redraw (throttled)."""
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last_draw >= MIN_INTERVAL_S or (self.total and self.done >= self.total):
            self._draw()
            self._last_draw = now

    def _draw(self) -> None:
        text = self.line()
        pad = max(0, self._width - len(text))
        self._width = len(text)
        self.stream.write('\r' + text + ' ' * pad)
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line (nothing when disabled)."""
        if self.enabled:
            self._draw()
            self.stream.write('\n')
            self.stream.flush()
            self.enabled = False

    def __enter__(self) -> 'Progress':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def track(
    iterable: Iterable[T],
    desc: str = '',
    total: Optional[int] = None,
    stream: Optional[IO] = None,
    enabled: Optional[bool] = None,
) -> Iterator[T]:
    """Yield the items of ``iterable`` while drawing a :class:`Progress` line.

    Before each item it raises :class:`~t2r_plugin.errors.Interrupted` if a stop signal came
    whose exception did not get through (:func:`~t2r_plugin.interruption.raise_if_stopped`).

    Args:
        iterable: The work items.
        desc: What is being done.
        total: Number of items (default ``len(iterable)`` when it has one).
        stream: Where to draw (default stderr).
        enabled: Force on or off (default: :func:`progress_enabled`).
    """
    if total is None and hasattr(iterable, '__len__'):
        total = len(iterable)  # type: ignore[arg-type]
    bar = Progress(total, desc, stream, enabled)
    try:
        for item in iterable:
            raise_if_stopped()  # a stop whose exception was lost ends the loop here
            yield item
            bar.update()
    finally:
        bar.close()
