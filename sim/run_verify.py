"""``mcwalk replay --verify``: re-run a logged run from the log alone and compare trajectories.

The scenario is the attached ``scenario.toml``; the planner, seed and loop settings come
from the ``mcwalk`` metadata record. The model is rebuilt from that scenario by
:func:`mcwalk.models.build_scene` (as every run builds it) and its MJCF compared, byte for
byte, with the attached ``model.xml``: a difference means the model generator or its
sources changed since the log was written. The re-run is recorded to a temporary log with
the same topic rates, and its ``/qpos`` stream compared with the log's: identical means the
same sample times and bit-identical values (JSON keeps every float exactly). For a
truncated log, the re-run is compared over the samples the log kept.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.controller.scenario import load_scenario
from mcwalk.errors import LogError
from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import LogData, read_log
from mcwalk.sim.run_provenance import model_files, options_from_json
from mcwalk.sim.run_recording import RecordingRates
from mcwalk.sim.run_session import Progress, open_run_recorder, run_loop

_REQUIRED_METADATA = ("planner", "seed", "loop_options")


@dataclass(frozen=True)
class VerifyResult:
    """The comparison of a log with its re-run.

    Attributes:
        identical: Same ``/qpos`` sample times and bit-identical values.
        model_identical: The rebuilt ``model.xml`` equals the attached one.
        samples_compared: ``/qpos`` samples compared.
        samples_logged: ``/qpos`` samples in the log.
        samples_rerun: ``/qpos`` samples of the re-run.
        max_abs_difference: Largest ``|qpos_log - qpos_rerun|`` over the compared samples.
        first_difference_s: Simulation time of the first differing sample, in [s], or ``None``.
        git_revision_logged: The source revision that wrote the log.
        git_revision_now: The source revision of the re-run.
        rerun_fell: Whether the re-run fell.
    """

    identical: bool
    model_identical: bool
    samples_compared: int
    samples_logged: int
    samples_rerun: int
    max_abs_difference: float
    first_difference_s: float | None
    git_revision_logged: str
    git_revision_now: str
    rerun_fell: bool

    def as_dict(self) -> dict[str, Any]:
        """The fields as a JSON-able dict."""
        return dict(self.__dict__)


def _rates(log: LogData) -> RecordingRates:
    fields = {}
    for name in RecordingRates.__dataclass_fields__:
        value = log.run.get(f"rate_hz.{name}")
        if value is not None:
            fields[name] = float(value)
    return RecordingRates(**fields)


def _qpos(log: LogData) -> tuple[np.ndarray, np.ndarray]:
    data = log.topic(topics.QPOS)
    values = np.array([m["qpos"] for m in data.messages], dtype=float)
    return data.log_times_ns, values


def verify(log: LogData, progress: Progress | None = None) -> VerifyResult:
    """Re-run the run of ``log`` and compare (see the module docstring).

    Raises:
        LogError: The log lacks what a re-run needs (metadata, attachments, ``/qpos``).
    """
    from mcwalk.sim.log_provenance import git_revision
    from mcwalk.sim.loop import ClosedLoop

    missing = [k for k in _REQUIRED_METADATA if k not in log.run]
    if missing:
        raise LogError(f"{log.path}: cannot re-run: metadata lacks {', '.join(missing)} "
                       "(not written by mcwalk run?)")
    times_log, qpos_log = _qpos(log)
    if times_log.size == 0:
        raise LogError(f"{log.path}: no {topics.QPOS} messages to compare with")
    with tempfile.TemporaryDirectory(prefix="mcwalk-verify-") as tmp:
        scenario_path = Path(tmp) / topics.SCENARIO_ATTACHMENT
        scenario_path.write_bytes(log.attachments[topics.SCENARIO_ATTACHMENT])
        scenario = load_scenario(scenario_path)
        rebuilt = model_files(scenario)[topics.MODEL_ATTACHMENT]
        model_identical = rebuilt == log.attachments.get(topics.MODEL_ATTACHMENT)
        try:
            seed = int(log.run["seed"])
        except ValueError as exc:
            raise LogError(f"{log.path}: metadata seed '{log.run['seed']}' is not an integer") \
                from exc
        loop = ClosedLoop(scenario, log.run["planner"], options_from_json(log.run["loop_options"]),
                          seed=seed)
        observer = open_run_recorder(loop, Path(tmp) / "rerun.mcap", _rates(log))
        result = run_loop(loop, observer, progress)
        rerun = read_log(Path(tmp) / "rerun.mcap")
    times_new, qpos_new = _qpos(rerun)
    n = min(times_log.size, times_new.size)
    same_times = np.array_equal(times_log[:n], times_new[:n])
    same_count = times_new.size == times_log.size or (log.truncated
                                                     and times_new.size >= times_log.size)
    if qpos_log.shape[1:] != qpos_new.shape[1:]:
        diff = np.full(n, np.inf)
    else:
        diff = np.abs(qpos_log[:n] - qpos_new[:n]).max(axis=1) if n else np.zeros(0)
    differing = np.flatnonzero((diff > 0) | (times_log[:n] != times_new[:n]))
    return VerifyResult(
        identical=bool(same_times and same_count and differing.size == 0),
        model_identical=bool(model_identical),
        samples_compared=int(n), samples_logged=int(times_log.size),
        samples_rerun=int(times_new.size),
        max_abs_difference=float(diff.max()) if n else 0.0,
        first_difference_s=float(times_log[differing[0]] * 1e-9) if differing.size else None,
        git_revision_logged=log.run.get("git_revision", "unknown"),
        git_revision_now=git_revision(),
        rerun_fell=bool(result.summary["fell"]))
