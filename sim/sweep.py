"""Grids of closed-loop runs: local processes or a Ray cluster, a CSV table written as it goes.

A sweep is a list of :class:`SweepTask` (scenario x planner x disturbance x seed). A
:class:`Runner` runs them and yields each result as it finishes; :func:`run_tasks` appends
every finished run to the table at once (flushed), so an interrupted sweep leaves a
partial table. :class:`ProcessRunner` uses local processes (``ProcessPoolExecutor``),
:class:`RayRunner` a Ray cluster; both run :func:`run_task`, the same function.

Fall thresholds are found by bisection on the push impulse (:class:`Bisection`), one per
(scenario, planner, direction, push moment), all cells advancing together so that the
workers stay busy. Plots are in :mod:`mcwalk.sim.sweep_plots`.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

from mcwalk.errors import InputError, McwalkError
from mcwalk.sim.disturbances import Disturbances

#: Capture-point bounds of Romeo without stepping (issue 7), in [N s], by phase kind and
#: push axis: 41 kg, CoM at 0.67 m, the model's feet. ``braced`` (a hand on a wall in
#: single support) has no such bound; the double-support one is its reference.
CAPTURE_BOUND_NS = {("ds", "lateral"): 23.0, ("ss", "lateral"): 8.0,
                    ("ds", "sagittal"): 17.5, ("ss", "sagittal"): 17.5,
                    ("braced", "lateral"): 23.0, ("braced", "sagittal"): 17.5}
#: The issue's survival targets, in [N s] (same keys; braced: towards the wall).
TARGET_NS = {("ds", "lateral"): 15.0, ("ss", "lateral"): 5.0,
             ("ds", "sagittal"): 10.0, ("ss", "sagittal"): 10.0,
             ("braced", "lateral"): 20.0, ("braced", "sagittal"): 10.0}

#: Columns of the table, in order (a task's tags come first, see :class:`SweepTask`).
COLUMNS = ("scenario", "planner", "seed", "condition", "direction", "phase", "moment",
           "push_time_s", "impulse_ns", "disturbance", "loop_settings", "fell", "fall_reason",
           "sim_time_s", "wall_time_s", "com_tracking_rmse_m", "final_com_error_m",
           "final_foot_error_m", "max_torso_yaw_deg", "targets_met", "hand_in_contact",
           "peak_torque_ratio", "mpc_failures", "error")

#: The closed-loop targets of a run (issue 5): no fall, and at most these.
MAX_TORSO_YAW_DEG = 10.0
MAX_FINAL_COM_ERROR_M = 0.05
MAX_FINAL_FOOT_ERROR_M = 0.02

#: The neighbouring loop settings of a run's, as factors of its values: how fragile a run
#: is (``mcwalk sweep --neighbours``). ``ik_period`` x0.5: the IK at every 2 ms physics
#: step (500 Hz; the next multiple above 4 ms, 6 ms, would be below the issue's 200 Hz).
NEIGHBOURS: tuple[tuple[str, float], ...] = (
    ("k_dcm", 0.9), ("k_dcm", 1.1), ("velocity_filter_tau", 0.6),
    ("velocity_filter_tau", 1.6), ("ik_period", 0.5))


def meets_targets(summary: dict[str, Any]) -> bool:
    """Whether a run's summary meets the closed-loop targets.

    No fall, the bounds above, and, in a run with hand contacts, every hand's measured
    normal force positive throughout its planned interval (:func:`hand_in_contact` 1.0).
    """
    hands = hand_in_contact(summary)
    return (not summary["fell"]
            and summary["max_torso_yaw_deg"] <= MAX_TORSO_YAW_DEG
            and summary["final_com_error_m"] <= MAX_FINAL_COM_ERROR_M
            and summary["final_foot_error_m"] <= MAX_FINAL_FOOT_ERROR_M
            and (hands == "" or float(hands) >= 1.0))


def hand_in_contact(summary: dict[str, Any]) -> float | str:
    """The worst hand's fraction of its interval with a positive measured force.

    Issue 5's hand target is 1.0 (positive throughout); ``""`` for a run without hands.
    """
    hands = summary.get("hand_force") or {}
    return min((h["fraction_in_contact"] for h in hands.values()), default="")


def push_axis(direction: str) -> str:
    """``lateral`` for pushes along y, ``sagittal`` along x."""
    return "lateral" if "lateral" in direction else "sagittal"


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep (picklable: sent to worker processes or Ray).

    Attributes:
        scenario: Built-in scenario name or path (its closed-loop variant is used).
        planner: ``aqp`` or ``fpp-sca``.
        seed: Seed of the run.
        disturbance: What is done to the run.
        settle_time: Time simulated after the scenario, in [s] (``None``: the default).
        tags: ``(column, value)`` pairs copied into the table (condition, direction...).
        loop_settings: ``(setting, value)`` overrides of the scenario's loop settings (the
            keys of ``mcwalk run --set``).
    """

    scenario: str
    planner: str
    seed: int
    disturbance: Disturbances = field(default_factory=Disturbances)
    settle_time: float | None = None
    tags: tuple[tuple[str, str], ...] = ()
    loop_settings: tuple[tuple[str, Any], ...] = ()


def run_task(task: SweepTask) -> dict[str, Any]:
    """Run one task in this process; return its table row.

    Errors of mcwalk (a solver, an unknown body) are recorded in the ``error`` column
    rather than raised, so that one bad run does not end the sweep; anything else raises.
    """
    from mcwalk.controller.scenario import load_run_scenario
    from mcwalk.sim.loop import ClosedLoop
    from mcwalk.sim.loop_options import loop_options_for

    row: dict[str, Any] = {"scenario": task.scenario, "planner": task.planner,
                           "seed": task.seed, "disturbance": task.disturbance.label(),
                           "loop_settings": " ".join(f"{k}={v}" for k, v in task.loop_settings)}
    row.update(dict(task.tags))
    try:
        scenario = load_run_scenario(task.scenario)
        extra: dict[str, Any] = dict(task.loop_settings)
        if task.settle_time is not None:
            extra["settle_time"] = task.settle_time
        options = loop_options_for(scenario, task.planner, disturbance=task.disturbance,
                                   **extra)
        summary = ClosedLoop(scenario, task.planner, options, seed=task.seed).run()
    except McwalkError as exc:
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    row.update({key: summary[key] for key in COLUMNS if key in summary})
    row["targets_met"] = meets_targets(summary)
    row["hand_in_contact"] = hand_in_contact(summary)
    row["error"] = ""
    return row


def neighbour_settings(scenario: str, planner: str,
                       base: dict[str, Any] | None = None) -> list[tuple[tuple[str, Any], ...]]:
    """The run's own loop settings (``()``) and its :data:`NEIGHBOURS`, as overrides.

    ``base``: overrides applied to every run (``--set``), from which the neighbours are
    taken.
    """
    from mcwalk.controller.scenario import load_run_scenario
    from mcwalk.sim.loop_options import loop_options_for

    base = dict(base or {})
    options = loop_options_for(load_run_scenario(scenario), planner, **base)
    out: list[tuple[tuple[str, Any], ...]] = [tuple(base.items())]
    for key, factor in NEIGHBOURS:
        value = round(float(getattr(options, key)) * factor, 9)
        out.append(tuple({**base, key: value}.items()))
    return out


class Runner(Protocol):
    """Runs tasks and yields ``(task, row)`` as each finishes (any order)."""

    def run(self, tasks: Sequence[SweepTask]) -> Iterator[tuple[SweepTask, dict[str, Any]]]:
        """Run ``tasks``."""
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


class ProcessRunner:
    """Local worker processes (``spawn``: no MuJoCo state is forked).

    Args:
        workers: Number of processes (``None``: ``os.cpu_count()``).
        function: The task function (a test may pass another picklable function).
    """

    def __init__(self, workers: int | None = None,
                 function: Callable[[SweepTask], dict[str, Any]] = run_task) -> None:
        import multiprocessing

        self.workers = workers or os.cpu_count() or 1
        self.function = function
        self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                         mp_context=multiprocessing.get_context("spawn"))

    def run(self, tasks: Sequence[SweepTask]) -> Iterator[tuple[SweepTask, dict[str, Any]]]:
        """Submit every task; yield each as it completes."""
        futures: dict[Future[dict[str, Any]], SweepTask] = {
            self._pool.submit(self.function, t): t for t in tasks}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield futures[future], future.result()
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        """Stop the processes (cancelling queued tasks)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayRunner:
    """A Ray cluster (``pip install 'mcwalk[ray]'``): the same :func:`run_task` as a task.

    Args:
        address: Address of a running cluster (``None``: start a local one).
        workers: CPUs of the local cluster (``None``: all); ignored with an address.
        function: The task function.

    Raises:
        InputError: Ray is not installed.
    """

    def __init__(self, address: str | None = None, workers: int | None = None,
                 function: Callable[[SweepTask], dict[str, Any]] = run_task) -> None:
        try:
            import ray
        except ImportError:
            raise InputError("--ray: Ray is not installed; install it with "
                             "pip install 'mcwalk[ray]'") from None
        self._ray = ray
        if not ray.is_initialized():
            if address:
                _check_reachable(address)
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        self._remote = ray.remote(function)
        self.workers = int(ray.cluster_resources().get("CPU", 1))

    def run(self, tasks: Sequence[SweepTask]) -> Iterator[tuple[SweepTask, dict[str, Any]]]:
        """Submit every task; yield each as it completes."""
        refs = {self._remote.remote(t): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = self._ray.wait(pending, num_returns=1)
                for ref in done:
                    yield refs[ref], self._ray.get(ref)
        finally:
            for ref in pending:
                self._ray.cancel(ref)

    def close(self) -> None:
        """Disconnect from the cluster."""
        self._ray.shutdown()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast on a ``host:port`` (or ``ray://host:port``) that nothing listens on.

    Ray itself retries a dead address for about a minute before it gives up.

    Raises:
        InputError: The address does not accept a TCP connection within ``timeout_s``.
    """
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms Ray resolves itself
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise InputError(f"--ray-address: nothing answers at {address} ({exc})") from None


class Table:
    """A CSV table that gets each row as soon as it exists (written and flushed).

    Args:
        path: The CSV file (created with its header, or appended to if it exists).

    Raises:
        InputError: The existing file has other columns (a table of an older version):
            appended rows would not line up with its header.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not path.exists() or path.stat().st_size == 0
        if not fresh:
            with path.open(newline="") as f:
                header = next(csv.reader(f), [])
            if tuple(header) != COLUMNS:
                raise InputError(f"--out: {path} has other columns than this version writes "
                                 f"({', '.join(sorted(set(COLUMNS) ^ set(header)))}); "
                                 f"give a new directory")
        self._file: IO[str] = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")
        if fresh:
            self._writer.writeheader()
            self._file.flush()
        self.rows: list[dict[str, Any]] = []

    def append(self, row: dict[str, Any]) -> None:
        """Write one row and flush it to the file."""
        self._writer.writerow({k: row.get(k, "") for k in COLUMNS})
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows.append(row)

    def close(self) -> None:
        """Close the file."""
        self._file.close()


def read_table(path: Path) -> list[dict[str, str]]:
    """The rows of a sweep table (strings, as written)."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


Progress = Callable[[int, int], None]
"""Called with (finished runs, runs known so far)."""


def run_tasks(tasks: Sequence[SweepTask], runner: Runner, table: Table,
              progress: Progress | None = None, done_before: int = 0,
              total: int | None = None) -> list[tuple[SweepTask, dict[str, Any]]]:
    """Run ``tasks``, appending each finished row to ``table``.

    Args:
        tasks: The runs.
        runner: Where they run.
        table: Where each row goes as soon as its run finishes.
        progress: Told after each run.
        done_before: Runs finished before these (for the progress count).
        total: Runs known in all (``None``: ``done_before + len(tasks)``).

    Returns:
        ``(task, row)`` in the order the runs finished.
    """
    total = done_before + len(tasks) if total is None else total
    results = []
    for task, row in runner.run(tasks):
        table.append(row)
        results.append((task, row))
        if progress is not None:
            progress(done_before + len(results), total)
    return results


@dataclass
class Bisection:
    """The fall threshold of one cell, by bisection on the impulse.

    Assumes a monotone response: a run that survives ``J`` survives every smaller impulse.
    The first probe is ``first_ns`` (the target, which answers "does it meet the target");
    then ``ceiling_ns`` while nothing has fallen; then midpoints until the bracket is
    narrower than ``tolerance_ns``.

    Attributes:
        first_ns: First impulse tried, in [N s].
        ceiling_ns: Largest impulse tried, in [N s].
        tolerance_ns: Width of the final bracket, in [N s].
        survived_ns: Largest impulse survived so far (0: none tried).
        fell_ns: Smallest impulse that made the robot fall (``None``: none yet).
        probes: ``(impulse, fell)`` in the order tried.
    """

    first_ns: float
    ceiling_ns: float
    tolerance_ns: float
    survived_ns: float = 0.0
    fell_ns: float | None = None
    probes: list[tuple[float, bool]] = field(default_factory=list)

    def next_probe(self) -> float | None:
        """The next impulse to try, or ``None`` when done, in [N s]."""
        if not self.probes:
            return self.first_ns
        if self.fell_ns is None:
            return None if self.survived_ns >= self.ceiling_ns else self.ceiling_ns
        if self.fell_ns - self.survived_ns <= self.tolerance_ns:
            return None
        return round(0.5 * (self.survived_ns + self.fell_ns), 3)

    def record(self, impulse_ns: float, fell: bool) -> None:
        """Record the outcome of a probe."""
        self.probes.append((impulse_ns, fell))
        if fell:
            self.fell_ns = impulse_ns if self.fell_ns is None else min(self.fell_ns, impulse_ns)
        else:
            self.survived_ns = max(self.survived_ns, impulse_ns)

    @property
    def threshold_ns(self) -> float:
        """The estimate: the bracket's midpoint, or the ceiling when nothing fell, [N s]."""
        if self.fell_ns is None:
            return self.survived_ns
        return 0.5 * (self.survived_ns + self.fell_ns)


def bisect_thresholds(cells: dict[Any, tuple[Bisection, Callable[[float], SweepTask]]],
                      runner: Runner, table: Table, progress: Progress | None = None,
                      max_rounds: int = 12) -> None:
    """Advance every cell's bisection in rounds (one probe per unfinished cell a round).

    Args:
        cells: Per key, its bisection and the task for a given impulse.
        runner: Where the runs go.
        table: Where each row goes as soon as its run finishes.
        progress: Told after each run.
        max_rounds: Upper bound on the rounds (each halves the brackets).
    """
    done = 0
    for _ in range(max_rounds):
        batch: dict[SweepTask, Any] = {}
        for key, (bisection, make) in cells.items():
            impulse = bisection.next_probe()
            if impulse is not None:
                batch[make(impulse)] = (key, impulse)
        if not batch:
            return
        results = run_tasks(list(batch), runner, table, progress, done_before=done,
                            total=done + len(batch))
        done += len(results)
        for task, row in results:
            key, impulse = batch[task]
            fell = bool(row.get("fell")) or bool(row.get("error"))
            cells[key][0].record(impulse, fell)


def expand(values: Iterable[str], argument: str) -> list[str]:
    """Split comma-separated option values (``--planners aqp,fpp-sca``), no empties.

    Raises:
        InputError: Nothing left.
    """
    out = [v.strip() for text in values for v in text.split(",") if v.strip()]
    if not out:
        raise InputError(f"{argument}: no value given")
    return out
