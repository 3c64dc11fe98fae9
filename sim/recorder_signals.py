"""Closing the log properly on SIGINT and SIGTERM.

Nothing is installed at import: the command line wraps a run in
:func:`install_signal_handlers`. On SIGINT or SIGTERM the handler closes the recorder
(which writes the summary section, so the file is intact and indexed), puts the previous
handlers back and hands the signal on to them: SIGINT then raises ``KeyboardInterrupt`` as
usual (Python exits with the conventional status 130 / ``-SIGINT``), and SIGTERM under the
default disposition ends the process with status 143 / ``-SIGTERM``. A signal the process
ignores (``SIG_IGN``, e.g. SIGINT in a job started with ``&`` by a non-interactive shell) is
left as it is, and does not close the recorder: the run goes on and writes on.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Protocol

HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_Handler = Callable[[int, FrameType | None], object] | int | signal.Handlers | None


class Closable(Protocol):
    """Anything with an idempotent ``close`` (a :class:`~mcwalk.sim.recorder.Recorder`)."""

    def close(self) -> None:
        """Close it; a second call does nothing."""


@contextmanager
def install_signal_handlers(recorder: Closable) -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM close ``recorder`` before they take effect.

    Must be entered from the main thread (Python delivers signals there only).

    Args:
        recorder: What to close on a signal.

    Yields:
        Nothing; the previous handlers are restored on leaving the block.
    """
    previous: dict[int, _Handler] = {sig: signal.getsignal(sig) for sig in HANDLED_SIGNALS}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]

    def handle(signum: int, frame: FrameType | None) -> None:
        recorder.close()
        restore()
        handler = previous[signum]
        if callable(handler):
            handler(signum, frame)  # SIGINT: default_int_handler raises KeyboardInterrupt
        else:
            signal.raise_signal(signum)  # SIG_DFL: die of the signal, conventional status

    for sig in HANDLED_SIGNALS:
        # Only where the signal would end the run: an ignored one (SIG_IGN) or one handled
        # from C (None) keeps its disposition, and the recorder stays open.
        if previous[sig] == signal.SIG_DFL or callable(previous[sig]):
            signal.signal(sig, handle)
    try:
        yield
    finally:
        restore()
