"""Progress on the command line: the studies' stage messages and, on a terminal, progress bars.

A study reports through its ``progress`` callback: ``progress(msg)``, one line per stage (the
default, ``lambda msg: None``, says nothing).  Its long loops count through :func:`bar`
(the Monte Carlo's vehicles, the MPC's solves, the lqr and failure studies' control periods) and
the benchmark's stages through :func:`stages`; both do nothing unless ``progress`` is a
:class:`Reporter` that draws bars.

The command line passes :func:`for_command_line`'s reporter: under ``--json`` it is quiet (no
message, no bar: stderr keeps the warnings and errors only); otherwise the messages go to stderr
as lines, and where stderr is a terminal and tqdm (the studies extra) is installed, the loops
show a bar there too, erased when the loop ends.  Piped or redirected, stderr gets the lines
only, never a bar's carriage returns.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from quadgen.model.extras import available, require


class Reporter:
    """The ``progress`` callback of the command line: messages to ``stream``, bars if ``bars``.

    ``quiet`` says nothing at all.  ``bars`` None: bars where ``stream`` is a terminal and tqdm
    is installed.  A bar is redrawn at most every ``interval`` seconds (tqdm's ``mininterval``).
    """

    def __init__(self, stream=None, *, quiet: bool = False, bars: bool | None = None, interval: float = 0.1):
        self.stream = sys.stderr if stream is None else stream
        self.quiet = quiet
        self.interval = interval
        if bars is None:
            bars = _is_terminal(self.stream) and available("tqdm")
        self.bars = bool(bars) and not quiet
        self._active = None  # the bar on screen, if any: messages are written above it

    def __call__(self, msg: str) -> None:
        if self.quiet:
            return
        if self._active is not None:
            self._active.write(msg, file=self.stream)
        else:
            print(msg, file=self.stream, flush=True)

    @contextmanager
    def bar(self, total: int, label: str, unit: str) -> Iterator[Callable[[int], None]]:
        """A tqdm bar of ``total`` ``unit`` on the stream; yields its ``update(n)``."""
        if not self.bars:
            yield _nothing
            return
        tqdm = require("tqdm", "a progress bar").tqdm
        with tqdm(
            total=total,
            desc=label,
            unit=f" {unit}",
            file=self.stream,
            leave=False,
            dynamic_ncols=True,
            mininterval=self.interval,
        ) as b:
            self._active = b
            try:
                yield b.update
            finally:
                self._active = None


def _nothing(n: int = 1) -> None:
    return None


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def for_command_line(as_json: bool) -> Reporter:
    """The reporter of a command: quiet under ``--json``, else lines (and bars on a terminal) on stderr."""
    return Reporter(sys.stderr, quiet=as_json)


@contextmanager
def bar(progress, total: int, label: str, unit: str = "it") -> Iterator[Callable[..., None]]:
    """Count a loop of ``total`` ``unit``: yields ``advance(n=1)``, a bar's update where
    ``progress`` is a :class:`Reporter` with bars, else a function that does nothing."""
    if not isinstance(progress, Reporter):
        yield _nothing
        return
    with progress.bar(total, label, unit) as update:
        yield lambda n=1: update(n)


@contextmanager
def stages(progress, total: int, label: str) -> Iterator[Callable[[str], None]]:
    """Count ``total`` stages: yields ``stage(msg)``, which reports ``msg`` through ``progress``
    and, with a bar, counts the stage before it as done."""
    with bar(progress, total, label, "stages") as advance:
        started = False

        def stage(msg: str) -> None:
            nonlocal started
            if started:
                advance()
            started = True
            progress(msg)

        yield stage
