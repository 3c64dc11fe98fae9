"""One recorded closed-loop run: open the log, run the loop with a :class:`RunRecorder`, close.

This is what ``mcwalk run``, ``mcwalk replay --verify`` and ``mcwalk bench loop`` share. The
log is closed whatever happens: at the end of the run (after ``/status`` and ``/summary``),
on an exception (the file then has no ``/summary``, but is indexed and valid), and on
SIGINT or SIGTERM when the caller wraps the run in
:func:`mcwalk.sim.recorder_signals.install_signal_handlers`.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.recorder import Recorder
from mcwalk.sim.run_provenance import run_attachments, run_metadata
from mcwalk.sim.run_recording import RecordingRates, RunRecorder

LOG_DIR = Path("logs")

Progress = Callable[[float, float], None]
"""Called with (simulated time, total time to simulate), both in [s]."""


def default_log_path(scenario: str, planner: str, directory: Path = LOG_DIR) -> Path:
    """``logs/<UTC time>_<scenario>_<planner>.mcap``, with ``-2``, ``-3``... if it exists."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scenario)
    base = directory / f"{stamp}_{safe}_{planner}"
    path, n = base.with_suffix(".mcap"), 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}.mcap")
    return path


def open_run_recorder(loop: ClosedLoop, path: Path, rates: RecordingRates | None = None,
                      overwrite: bool = False) -> RunRecorder:
    """Create the log of ``loop``'s run (metadata and attachments written and flushed)."""
    rates = rates or RecordingRates()
    path.parent.mkdir(parents=True, exist_ok=True)
    recorder = Recorder(path, metadata=run_metadata(loop, asdict(rates)),
                        attachments=run_attachments(loop.scenario), overwrite=overwrite)
    return RunRecorder(recorder, rates)


@dataclass(frozen=True)
class RunResult:
    """A finished run.

    Attributes:
        summary: The ``run --json`` fields (``log`` last when recorded).
        log: The MCAP file, or ``None`` for an unrecorded run.
        recording_s: Wall time spent recording, in [s] (0 unrecorded).
        final_qpos: MuJoCo ``qpos`` at the end of the run.
    """

    summary: dict[str, Any]
    log: Path | None
    recording_s: float
    final_qpos: np.ndarray


def run_loop(loop: ClosedLoop, observer: RunRecorder | None = None,
             progress: Progress | None = None) -> RunResult:
    """Run ``loop``; with an observer, record it and close the log at the end.

    The summary's ``wall_time_s`` includes the recording; ``recording_s`` says how much of
    it the recorder took.
    """
    try:
        summary = loop.run(observer=observer, progress=progress)
        if observer is None:
            return RunResult(summary, None, 0.0, loop.data.qpos.copy())
        summary["log"] = str(observer.recorder.path)
        observer.finish(loop, summary)
    finally:
        if observer is not None:
            observer.recorder.close()
    return RunResult(summary, observer.recorder.path, observer.elapsed_s, loop.data.qpos.copy())


class ProgressBar:
    """A rich progress bar on stderr that appears only once a run has lasted ``delay_s``.

    Args:
        label: Text before the bar.
        delay_s: Wall time before the bar shows, in [s] (short runs stay silent).
    """

    def __init__(self, label: str, delay_s: float = 2.0) -> None:
        self.label = label
        self.delay_s = delay_s
        self._start = time.perf_counter()
        self._progress: Any = None
        self._task: Any = None

    def __call__(self, t: float, total: float) -> None:
        """Show simulated time ``t`` of ``total``, in [s]."""
        if self._progress is None:
            if time.perf_counter() - self._start < self.delay_s:
                return
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("{task.description}"), BarColumn(),
                TextColumn("{task.completed:.1f}/{task.total:.1f} s simulated"),
                TimeElapsedColumn(), console=Console(stderr=True), transient=True)
            self._progress.start()
            self._task = self._progress.add_task(self.label, total=total)
        self._progress.update(self._task, completed=t)

    def close(self) -> None:
        """Remove the bar (idempotent)."""
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
