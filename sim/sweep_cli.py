"""The disturbance options of ``mcwalk run`` and the ``mcwalk sweep`` subcommand.

``mcwalk sweep`` runs one of four grids over scenarios x planners x seeds, each run with
the disturbance options given (the *base*, e.g. ``--mass-scale 1.1``) and the loop
settings of ``--set KEY=VALUE`` plus:

- ``--impulses 5,10,15``: a push of each impulse, direction and push moment;
- ``--bisect``: the fall threshold on the impulse of each direction and push moment;
- ``--mismatch-set``: the issue's mismatch conditions, each alone, then all together
  (:data:`MISMATCH_SET`);
- ``--neighbours``: the run at its loop settings and at the 5 neighbouring ones of
  :data:`~mcwalk.sim.sweep.NEIGHBOURS`, each row saying whether it meets every closed-loop
  target (``targets_met``): how fragile a run is;
- none of these: the base alone.

Outputs in ``--out DIR``: ``runs.csv`` (every run, appended as it finishes),
``thresholds.csv`` (``--bisect``), ``survival.png`` and ``thresholds.png``. Exit codes: 0
the sweep completed (falls are data); 2 bad input; 130 interrupted (the table holds the
finished runs).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from mcwalk.errors import InputError
from mcwalk.sim.disturbances import (
    DIRECTIONS,
    PUSH_SYNTAX,
    Disturbances,
    parse_com_noise,
    parse_direction,
    parse_float,
    parse_push,
    parse_vector,
)
from mcwalk.sim.sweep import (
    CAPTURE_BOUND_NS,
    TARGET_NS,
    Bisection,
    ProcessRunner,
    RayRunner,
    Runner,
    SweepTask,
    Table,
    bisect_thresholds,
    expand,
    neighbour_settings,
    push_axis,
    run_tasks,
)

#: The issue's mismatch conditions: name -> disturbance (``none`` first, the reference).
#: Offsets are along x and y; ``all`` combines every one, with both signs.
MISMATCH_SET: dict[str, Disturbances] = {
    "none": Disturbances(),
    "mass +10%": Disturbances(mass_scale=1.1),
    "mass -10%": Disturbances(mass_scale=0.9),
    "com offset +2 cm x": Disturbances(com_offset_m=(0.02, 0.0, 0.0)),
    "com offset -2 cm x": Disturbances(com_offset_m=(-0.02, 0.0, 0.0)),
    "com offset +2 cm y": Disturbances(com_offset_m=(0.0, 0.02, 0.0)),
    "com offset -2 cm y": Disturbances(com_offset_m=(0.0, -0.02, 0.0)),
    "friction 0.5": Disturbances(friction=0.5),
    "noise 1 mm, 1 cm/s": Disturbances(com_noise=(0.001, 0.01)),
    "delay 2 ticks": Disturbances(delay_ticks=2),
    "all (+)": Disturbances(mass_scale=1.1, com_offset_m=(0.02, 0.02, 0.0), friction=0.5,
                            com_noise=(0.001, 0.01), delay_ticks=2),
    "all (-)": Disturbances(mass_scale=0.9, com_offset_m=(-0.02, -0.02, 0.0), friction=0.5,
                            com_noise=(0.001, 0.01), delay_ticks=2),
}


# ----------------------------------------------------------------------------- run options


def add_disturbance_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the disturbance options of ``shared/CONTRACT.md`` to a parser.

    They are ``--push`` (repeatable), ``--mass-scale``, ``--com-offset``, ``--friction``,
    ``--com-noise`` and ``--delay``; read them back with :func:`disturbance_from_args`.
    """
    g = parser.add_argument_group("disturbances and mismatch")
    g.add_argument("--push", action="append", default=[], metavar="SPEC",
                   help=f'a push "{PUSH_SYNTAX}" (repeatable); DIR: '
                        f"{', '.join(DIRECTIONS)} or x;y;z; default body: the pelvis, "
                        f"duration 0.1 s")
    g.add_argument("--mass-scale", default=None, metavar="FACTOR",
                   help="the controller's mass is FACTOR times the true one")
    g.add_argument("--com-offset", default=None, metavar="x;y;z",
                   help="the controller measures the CoM offset by this, world frame, [m]")
    g.add_argument("--friction", default=None, metavar="MU",
                   help="simulated friction of the feet and hands with the environment")
    g.add_argument("--com-noise", default=None, metavar="POS_STD;VEL_STD",
                   help="Gaussian noise on the measured CoM, [m] and [m/s]")
    g.add_argument("--delay", default=None, metavar="TICKS",
                   help="measurement delay in IK ticks (4 ms each)")


def disturbance_from_args(args: argparse.Namespace) -> Disturbances | None:
    """The :class:`Disturbances` of parsed arguments, or ``None`` when none is given.

    Raises:
        InputError: A malformed option (the message names it).
    """
    kwargs: dict[str, Any] = {}
    pushes = tuple(parse_push(text) for text in args.push or ())
    if pushes:
        kwargs["pushes"] = pushes
    if args.mass_scale is not None:
        kwargs["mass_scale"] = parse_float(args.mass_scale, "--mass-scale", 0.0, strict=True)
    if args.com_offset is not None:
        x, y, z = parse_vector(args.com_offset, "--com-offset")
        kwargs["com_offset_m"] = (x, y, z)
    if args.friction is not None:
        kwargs["friction"] = parse_float(args.friction, "--friction", 0.0, strict=True)
    if args.com_noise is not None:
        kwargs["com_noise"] = parse_com_noise(args.com_noise)
    if args.delay is not None:
        try:
            kwargs["delay_ticks"] = int(args.delay)
        except ValueError:
            raise InputError(f"--delay: '{args.delay}' is not a whole number of ticks") \
                from None
        if kwargs["delay_ticks"] < 0:
            raise InputError(f"--delay: must be >= 0 ticks, got {args.delay}")
    return Disturbances(**kwargs) if kwargs else None


# ----------------------------------------------------------------------------- sweep


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to ``subparsers`` (its handler is ``args.func``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "sweep", help="grids of closed-loop runs (pushes, mismatch), local or on Ray",
        description="Run a grid of closed-loop runs (scenarios x planners x seeds, with "
                    "pushes on an impulse grid, a bisection of the fall threshold, or the "
                    "mismatch set) and write DIR/runs.csv as runs finish, plus plots. "
                    "See docs/robustness.md.")
    p.add_argument("--scenarios", action="append", default=None, metavar="A,B",
                   help="scenario names or files (default: walk)")
    p.add_argument("--planners", action="append", default=None, metavar="A,B",
                   help="planners (default: aqp,fpp-sca)")
    p.add_argument("--directions", default="lateral,-lateral,forward,backward",
                   help="push directions")
    p.add_argument("--phases", default="ds2,ss2",
                   help="gait phases (ds2, ss1...) or kinds (ds, ss) to push in")
    p.add_argument("--fractions", default="0.25,0.5,0.75", help="push moments in each phase")
    p.add_argument("--impulses", default=None, metavar="J1,J2", help="a grid of impulses [N s]")
    p.add_argument("--bisect", action="store_true", help="bisect the fall threshold")
    p.add_argument("--tolerance", default="0.1", metavar="FRACTION",
                   help="bisection bracket, as a fraction of the capture-point bound")
    p.add_argument("--ceiling", default="1.25", metavar="FRACTION",
                   help="largest impulse tried, as a fraction of the capture-point bound")
    p.add_argument("--mismatch-set", action="store_true",
                   help="the issue's mismatch conditions, each alone then all together")
    p.add_argument("--neighbours", action="store_true",
                   help="each run at its loop settings and at 5 neighbouring ones (k_dcm "
                        "x0.9, x1.1, velocity_filter_tau x0.6, x1.6, ik_period x0.5): how "
                        "many meet every target")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a closed-loop setting in every run, as `mcwalk run --set`")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 for every run")
    p.add_argument("--all-seeds", action="store_true",
                   help="also repeat noise-free runs for every seed (they are deterministic)")
    p.add_argument("--settle-time", default=None, metavar="SECONDS",
                   help="time simulated after the scenario (default: the loop's)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: logs/sweep-<UTC>)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPUs)")
    p.add_argument("--ray", action="store_true", help="run on Ray (a local cluster)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="run on the Ray cluster at ADDR (implies --ray)")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    add_disturbance_arguments(p)
    p.set_defaults(func=cmd_sweep)
    return p


def _floats(text: str, argument: str, minimum: float = 0.0) -> list[float]:
    return [parse_float(v, argument, minimum) for v in expand([text], argument)]


def _moments(scenario: str, phases: str, fractions: list[float]) -> list[Any]:
    from mcwalk.controller.scenario import load_run_scenario
    from mcwalk.sim.gait_phases import push_moments

    plan = load_run_scenario(scenario).contact_plan
    return push_moments(plan, tuple(expand([phases], "--phases")), tuple(fractions))


def _push(direction: str, impulse: float, time_s: float) -> Any:
    from mcwalk.sim.disturbances import Push

    return Push(time_s=round(time_s, 6), impulse_ns=impulse,
                direction=parse_direction(direction, "--directions"), direction_name=direction)


def _make_runner(args: argparse.Namespace) -> Runner:
    if args.ray or args.ray_address:
        return RayRunner(args.ray_address, args.workers)
    return ProcessRunner(args.workers)


class _Bar:
    """A rich progress bar on stderr whose total may grow (bisection rounds)."""

    def __init__(self, label: str) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self._progress = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(),
                                  TextColumn("runs"), TimeElapsedColumn(),
                                  console=Console(stderr=True))
        self._task = self._progress.add_task(label, total=None)
        self._offset = 0
        self._progress.start()

    def new_batch(self) -> None:
        """Later counts start after what is already done."""
        self._offset = int(self._progress.tasks[0].completed)

    def __call__(self, done: int, total: int) -> None:
        """Show ``done`` of ``total`` runs (of the current batch)."""
        self._progress.update(self._task, completed=self._offset + done,
                              total=self._offset + total)

    def close(self) -> None:
        """Stop the bar."""
        self._progress.stop()


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the sweep that ``args`` describe (see the module docstring)."""
    from mcwalk.controller.planner import PLANNER_NAMES

    scenarios = expand(args.scenarios or ["walk"], "--scenarios")
    planners = expand(args.planners or ["aqp,fpp-sca"], "--planners")
    for planner in planners:
        if planner not in PLANNER_NAMES:
            raise InputError(f"--planners: unknown planner '{planner}'. Available planners: "
                             f"{', '.join(PLANNER_NAMES)}")
    if args.seeds < 1:
        raise InputError(f"--seeds: must be >= 1, got {args.seeds}")
    from mcwalk.sim.cli import parse_loop_settings

    modes = [m for m in ("impulses", "bisect", "mismatch_set", "neighbours")
             if getattr(args, m)]
    if len(modes) > 1:
        raise InputError("--impulses, --bisect, --mismatch-set and --neighbours exclude "
                         "each other")
    settings = parse_loop_settings(args.set)
    directions = expand([args.directions], "--directions")
    for d in directions:
        parse_direction(d, "--directions")
    fractions = _floats(args.fractions, "--fractions")
    settle = None if args.settle_time is None else parse_float(args.settle_time,
                                                               "--settle-time", 0.0)
    ceiling = parse_float(args.ceiling, "--ceiling", 0.0, strict=True)
    tolerance = parse_float(args.tolerance, "--tolerance", 0.0, strict=True)
    base = disturbance_from_args(args) or Disturbances()
    seeds = list(range(args.seeds))
    out = Path(args.out) if args.out else Path("logs") / (
        "sweep-" + _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ"))
    moments = {s: _moments(s, args.phases, fractions) for s in scenarios} \
        if args.impulses or args.bisect else {}

    def task(scenario: str, planner: str, seed: int, disturbance: Disturbances,
             loop_settings: tuple[tuple[str, Any], ...] = tuple(settings.items()),
             **tags: str) -> SweepTask:
        return SweepTask(scenario, planner, seed, disturbance, settle, tuple(tags.items()),
                         loop_settings)

    def seeds_of(d: Disturbances) -> list[int]:
        return seeds if args.all_seeds or any(d.com_noise) else seeds[:1]

    runner = _make_runner(args)
    table = Table(out / "runs.csv")
    bar = _Bar("sweep")
    start = time.perf_counter()
    info: dict[str, Any] = {"out": str(out), "table": str(table.path), "plots": []}
    try:
        if args.bisect:
            cells: dict[Any, Any] = {}
            for s in scenarios:
                for planner in planners:
                    for d in directions:
                        for m in moments[s]:
                            key = (_kind(m), push_axis(d))
                            bound = CAPTURE_BOUND_NS.get(key, CAPTURE_BOUND_NS[("ss", "lateral")])
                            b = Bisection(TARGET_NS.get(key, 0.5 * bound), ceiling * bound,
                                          tolerance * bound)

                            def make(j: float, s: str = s, planner: str = planner, d: str = d,
                                     m: Any = m) -> SweepTask:
                                return task(s, planner, seeds[0],
                                            base.with_pushes(_push(d, j, m.time_s)),
                                            condition="push", direction=d,
                                            phase=m.phase.label, moment=m.label,
                                            push_time_s=f"{m.time_s:g}", impulse_ns=f"{j:g}")

                            cells[(s, planner, d, m.label)] = (b, make)
            bisect_thresholds(cells, runner, table, _BatchProgress(bar))
            info["thresholds"] = _write_thresholds(cells, moments, out)
        else:
            tasks: list[SweepTask] = []
            for s in scenarios:
                for planner in planners:
                    if args.impulses:
                        for j in _floats(args.impulses, "--impulses"):
                            for d in directions:
                                for m in moments[s]:
                                    dist = base.with_pushes(_push(d, j, m.time_s))
                                    tasks += [task(s, planner, seed, dist, condition="push",
                                                   direction=d, phase=m.phase.label,
                                                   moment=m.label,
                                                   push_time_s=f"{m.time_s:g}",
                                                   impulse_ns=f"{j:g}")
                                              for seed in seeds_of(dist)]
                    elif args.neighbours:
                        for i, over in enumerate(neighbour_settings(s, planner, settings)):
                            label = "own settings" if i == 0 else "neighbour " + " ".join(
                                f"{k}={v}" for k, v in over if k not in settings)
                            tasks += [task(s, planner, seed, base, over, condition=label)
                                      for seed in seeds_of(base)]
                    elif args.mismatch_set:
                        for name, mismatch in MISMATCH_SET.items():
                            dist = _combine(base, mismatch)
                            tasks += [task(s, planner, seed, dist, condition=name)
                                      for seed in seeds_of(dist)]
                    else:
                        tasks += [task(s, planner, seed, base, condition="base")
                                  for seed in seeds_of(base)]
            run_tasks(tasks, runner, table, bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"mcwalk sweep: interrupted; {len(table.rows)} finished runs are in "
              f"{table.path}", file=sys.stderr)
        return 130
    finally:
        bar.close()
        table.close()
        runner.close()
    info["plots"] = _plots(args, table.rows, info.get("thresholds"), out)
    rows = table.rows
    info.update(runs=len(rows), falls=sum(bool(r.get("fell")) for r in rows),
                errors=sum(bool(r.get("error")) for r in rows),
                wall_time_s=time.perf_counter() - start)
    info["by_condition"] = _by_condition(rows)
    if args.neighbours:
        info["targets_by_run"] = _targets_by_run(rows)
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{info['runs']} runs, {info['falls']} falls, {info['errors']} errors in "
              f"{info['wall_time_s']:.0f} s")
        for name, c in info["by_condition"].items():
            print(f"  {name}: {c['falls']} falls in {c['runs']} runs")
        if args.neighbours:
            for name, c in _targets_by_run(rows).items():
                hand = (f", the hand's force positive throughout at {c['hand_throughout']}"
                        if "hand_throughout" in c else "")
                print(f"  {name}: {c['met']} of {c['runs']} settings meet every target, "
                      f"{c['falls']} falls{hand}")
        for path in info["plots"]:
            print(f"  plot: {path}")
        print(f"table: {table.path}")
    return 0


class _BatchProgress:
    """Adapts the bar to bisection rounds (each round counts from 0)."""

    def __init__(self, bar: _Bar) -> None:
        self._bar = bar
        self._last = -1

    def __call__(self, done: int, total: int) -> None:
        if done < self._last:
            self._bar.new_batch()
        self._last = done
        self._bar(done, total)


def _kind(moment: Any) -> str:
    """``ds``, ``ss``, or ``braced`` for a single support with a hand in contact."""
    return "braced" if moment.phase.kind == "ss" and moment.phase.hands else moment.phase.kind


def _combine(base: Disturbances, extra: Disturbances) -> Disturbances:
    """``extra`` on top of ``base`` (the pushes of both; ``extra``'s other settings)."""
    if base.is_empty:
        return extra
    return replace(extra, pushes=base.pushes + extra.pushes)


def _tally(rows: list[dict[str, Any]], key_of: Any) -> dict[str, dict[str, int]]:
    """Per ``key_of(row)``: runs, falls and runs that meet every target (``targets_met``)."""
    out: dict[str, dict[str, int]] = {}
    for row in rows:
        c = out.setdefault(key_of(row), {"runs": 0, "falls": 0, "met": 0})
        c["runs"] += 1
        c["falls"] += int(bool(row.get("fell")))
        c["met"] += int(row.get("targets_met") is True)
        hand = row.get("hand_in_contact")
        if hand not in (None, ""):  # a float, or its text in a resumed table
            c["hand_throughout"] = c.get("hand_throughout", 0) + int(float(hand) >= 1.0)
    return out


def _by_condition(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    return _tally(rows, lambda r: f"{r['scenario']} {r['planner']} {r.get('condition', '')}")


def _targets_by_run(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per scenario and planner: runs, runs that meet every target, falls."""
    return _tally(rows, lambda r: f"{r['scenario']} {r['planner']}")


def _write_thresholds(cells: dict[Any, Any], moments: dict[str, list[Any]],
                      out: Path) -> list[dict[str, Any]]:
    import csv

    from mcwalk.sim.sweep_plots import Threshold

    by_label = {(s, m.label): m for s, ms in moments.items() for m in ms}
    rows = []
    for (s, planner, d, label), (b, _) in cells.items():
        m = by_label[(s, label)]
        key = (_kind(m), push_axis(d))
        bound = CAPTURE_BOUND_NS.get(key, CAPTURE_BOUND_NS[("ss", "lateral")])
        rows.append(Threshold(s, planner, d, label, _kind(m), m.time_s, b.survived_ns,
                              b.fell_ns, b.threshold_ns, bound, TARGET_NS.get(key, 0.0),
                              len(b.probes)).as_row())
    with (out / "thresholds.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["scenario"])
        writer.writeheader()
        writer.writerows(rows)
    return rows


def _plots(args: argparse.Namespace, rows: list[dict[str, Any]],
           thresholds: list[dict[str, Any]] | None, out: Path) -> list[str]:
    from mcwalk.sim.sweep_plots import (
        Threshold,
        plot_survival_from_rows,
        plot_survival_from_thresholds,
        plot_thresholds,
    )

    title = "mcwalk sweep " + " ".join(a for a in sys.argv[2:] if a != "--json")
    paths = []
    if thresholds:
        records = [Threshold(**{k: v for k, v in t.items()
                                if k not in ("fraction_of_bound", "meets_target")}
                             | {"fell_ns": None if t["fell_ns"] == "" else t["fell_ns"]})
                   for t in thresholds]
        paths.append(plot_survival_from_thresholds(records, out / "survival.png", title))
        paths.append(plot_thresholds(records, out / "thresholds.png", title))
    elif args.impulses and rows:
        paths.append(plot_survival_from_rows(rows, out / "survival.png", title))
    return [str(p) for p in paths]
