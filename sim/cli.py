"""The ``mcwalk`` command line (see the README and ``shared/CONTRACT.md``).

Exit codes: 0 success; 1 the command completed but failed its purpose (the robot fell, or
the planner found no balanced solution); 2 bad input or usage, with a one-line message on
stderr. Unexpected errors keep their traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from mcwalk.errors import InfeasibleError, InputError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line on stderr, exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _print_json(obj: dict[str, Any]) -> None:
    """One JSON object on one line; NaN and inf become ``null`` (JSON has neither)."""
    from mcwalk.sim.log_json import finite_or_none, plain

    print(json.dumps(finite_or_none(plain(obj)), allow_nan=False, default=str))


# ----------------------------------------------------------------------------- commands


def cmd_scenarios(args: argparse.Namespace) -> int:
    """List the built-in scenarios, one per line."""
    from mcwalk.controller.scenario import (
        builtin_scenarios,
        closed_loop_scenarios,
        load_scenario,
    )

    variants = closed_loop_scenarios()
    for name in builtin_scenarios():
        if args.verbose:
            run = (f"run: closed_loop/{name}.toml" if name in variants
                   else "run: the paper's values (no closed-loop variant yet)")
            print(f"{name}\tplan: paper's values; {run}\t{load_scenario(name).description}")
        else:
            print(name)
    return EXIT_OK


def _scenario_mass(scenario: Any) -> float:
    if scenario.mass is not None:
        return float(scenario.mass)
    from mcwalk.models import load_twin

    return float(load_twin(scenario.robot_variant).total_mass)


def cmd_plan(args: argparse.Namespace) -> int:
    """Full-horizon open-loop plan of a scenario."""
    from mcwalk.controller.horizon import full_horizon
    from mcwalk.controller.plan_summary import evaluate, save_npz, summary
    from mcwalk.controller.planner import make_planner
    from mcwalk.controller.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    horizon = full_horizon(scenario, mass=_scenario_mass(scenario))
    key = args.planner.replace("-", "_")
    planner = make_planner(args.planner, scenario.planner_options.get(key, {}))
    try:
        plan = planner.solve(horizon)
    except InfeasibleError as exc:
        out = {"scenario": scenario.name, "planner": args.planner, "feasible": False,
               "error": str(exc), "infeasible_steps": exc.steps,
               "violations": exc.violations}
        print(f"mcwalk plan: no balanced plan: {exc}", file=sys.stderr)
        if args.json:
            _print_json(out)
        return EXIT_FAILED
    report = evaluate(plan, horizon)
    info = summary(report, scenario.name)
    if args.save:
        save_npz(report, Path(args.save))
        info["saved"] = str(args.save)
    if args.plot:
        from mcwalk.controller.plan_plots import plot_plan

        info["plots"] = [str(p) for p in plot_plan(report, Path(args.plot), scenario.name)]
    if args.json:
        _print_json(info)
    else:
        print(f"{scenario.name} with {args.planner}: K={info['K']} dt={info['dt']} s, "
              f"{info['qp_solves']} subproblems in {info['solve_ms']:.2f} ms")
        hist = ", ".join(f"{v:.3g}" for v in info["objective_history"])
        print(f"  objective after each subproblem: {hist}")
        print(f"  oracle balance residual max: {info['balance_residual_max']:.3g} N "
              f"({100 * info['balance_residual_max_relative']:.3g} % of M|g|), "
              f"feasible: {info['feasible']}")
        for name, hand in info["hand_force"].items():
            bound = (f", bound {hand['max_force_n']:.0f} N"
                     if math.isfinite(hand["max_force_n"]) else "")
            print(f"  {name}: normal force {hand['planned_mean_n']:.1f} N on average, at most "
                  f"{hand['planned_max_n']:.1f} N from the multipliers; the planned CoM needs "
                  f"{hand['needed_mean_n']:.1f} N on average, at most "
                  f"{hand['needed_max_n']:.1f} N{bound}")
        for key_name in ("saved", "plots"):
            if key_name in info:
                print(f"  {key_name}: {info[key_name]}")
    if not report.feasible:
        print("mcwalk plan: the plan is not balanced (oracle residual above 1% of M|g|)",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _enable_headless_gl() -> None:
    """Select MuJoCo's EGL backend for offscreen video, unless the user chose one.

    The backend is fixed when ``mujoco`` is first imported, so this runs before any import
    of the loop or the models.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")


def _want_progress(args: argparse.Namespace) -> bool:
    return not args.json and sys.stderr.isatty()


def parse_loop_settings(items: list[str]) -> dict[str, object]:
    """``KEY=VALUE`` overrides of closed-loop settings.

    ``VALUE`` is in TOML syntax, or ``none`` for a setting that can be off.

    Raises:
        InputError: Not ``KEY=VALUE``, an unknown key, or a value TOML cannot read.
    """
    import tomllib

    from mcwalk.sim.loop_options import SCENARIO_LOOP_SETTINGS

    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        if key not in SCENARIO_LOOP_SETTINGS:
            raise InputError(f"--set: unknown closed-loop setting '{key}'. Available: "
                             f"{', '.join(SCENARIO_LOOP_SETTINGS)}")
        if value.strip().lower() == "none":  # TOML has no null: the setting's "off"
            out[key] = None
            continue
        try:
            out[key] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"--set {key}: cannot read {value!r} as a TOML value ({exc})"
                             ) from None
    return out


def cmd_run(args: argparse.Namespace) -> int:
    """A recorded closed-loop run; exit 1 if the robot fell."""
    if args.video:
        _enable_headless_gl()
    from mcwalk.controller.scenario import load_run_scenario
    from mcwalk.sim.loop import ClosedLoop
    from mcwalk.sim.loop_options import LoopOptions, loop_options_for
    from mcwalk.sim.recorder_signals import install_signal_handlers
    from mcwalk.sim.run_session import ProgressBar, default_log_path, open_run_recorder, run_loop
    from mcwalk.sim.sweep_cli import disturbance_from_args

    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    scenario = load_run_scenario(args.scenario)
    options: LoopOptions = loop_options_for(scenario, args.planner,
                                           disturbance=disturbance_from_args(args),
                                           **parse_loop_settings(args.set))
    loop = ClosedLoop(scenario, args.planner, options, seed=args.seed)
    path = Path(args.out) if args.out else default_log_path(scenario.name, args.planner)
    observer = open_run_recorder(loop, path, overwrite=bool(args.out))
    bar = ProgressBar(f"{scenario.name} / {args.planner}") if _want_progress(args) else None
    try:
        with install_signal_handlers(observer.recorder):
            result = run_loop(loop, observer, bar)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(f"mcwalk run: interrupted at t = {loop.t:.3f} s; the log {path} is closed",
              file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    summary = result.summary
    if args.video:
        from mcwalk.sim.log_reader import read_log
        from mcwalk.sim.replay_video import render_video

        video = render_video(read_log(path), Path(args.video))
        summary.pop("log")
        summary["video"] = str(video.path)
        summary["log"] = str(path)  # the contract: ``log`` is the last field
    if args.json:
        _print_json(summary)
    else:
        state = f"FELL ({summary['fall_reason']})" if summary["fell"] else "completed"
        print(f"{summary['scenario']} with {summary['planner']} (seed {summary['seed']}): "
              f"{state} after {summary['sim_time_s']:.2f} s simulated in "
              f"{summary['wall_time_s']:.2f} s (x{summary['realtime_factor']:.2f} realtime)")
        print(f"  MPC: {summary['mpc_updates']} updates, {summary['mpc_failures']} failed; "
              f"CoM tracking RMSE {summary['com_tracking_rmse_m'] * 100:.1f} cm, final CoM "
              f"error {summary['final_com_error_m'] * 100:.1f} cm")
        for line in _target_lines(summary):
            print(f"  {line}")
        if "video" in summary:
            print(f"  video: {summary['video']}")
        print(f"log: {path}")
    return EXIT_FAILED if summary["fell"] else EXIT_OK


def _target_lines(summary: dict[str, Any]) -> list[str]:
    """The closed-loop targets of a run summary, in words (``mcwalk run`` without --json)."""
    from mcwalk.sim.sweep import meets_targets

    lines = [f"worst foot {summary['final_foot_error_m'] * 100:.1f} cm from its final "
             f"placement, torso yaw up to {summary['max_torso_yaw_deg']:.1f} deg; loop targets "
             f"(no fall, yaw <= 10 deg, CoM <= 5 cm, feet <= 2 cm"
             f"{', hand forces positive throughout' if summary.get('hand_force') else ''}): "
             f"{'met' if meets_targets(summary) else 'missed'}"]
    if summary.get("longest_flight_s", 0.0) >= 0.02:
        lines.append(f"longest flight (no foot or hand in contact) "
                     f"{summary['longest_flight_s']:.3f} s")
    for name, hand in (summary.get("hand_force") or {}).items():
        needed = float(hand.get("needed_mean_n", float("nan")))
        least = (f" ({needed:.0f} N needed at least by the planned CoM)"
                 if math.isfinite(needed) else "")
        lines.append(f"{name}: {hand['measured_mean_n']:.0f} N measured against "
                     f"{hand['planned_mean_n']:.0f} N planned{least}, force positive over "
                     f"{hand['fraction_in_contact'] * 100:.1f} % of its interval (at least "
                     f"{hand['measured_min_n']:.1f} N)")
    return lines


def cmd_replay(args: argparse.Namespace) -> int:
    """Summary, plots, video, repair and re-run check of an MCAP log."""
    if args.video or args.gif or args.frame:
        _enable_headless_gl()
    from mcwalk.sim.log_reader import read_log
    from mcwalk.sim.replay import summarize

    log = read_log(Path(args.log))
    info = summarize(log)
    notes: list[str] = []
    if log.truncated:
        percent = 100.0 * log.bytes_read / log.file_size if log.file_size else 0.0
        notes.append(f"{log.path} was truncated (its writer did not close it): recovered "
                     f"{log.recovered_messages} messages, {log.bytes_read} of "
                     f"{log.file_size} bytes ({percent:.1f} %), up to t = "
                     f"{log.end_time_s:.3f} s")
    if args.repair:
        from mcwalk.sim.log_repair import repair

        fixed = repair(log.path, Path(args.repair))
        info["repaired"] = str(fixed.path_out)
        notes.append(f"repaired copy: {fixed.path_out} ({fixed.messages} messages, "
                     f"{fixed.attachments} attachments)")
    if args.plot:
        from mcwalk.sim.replay_plots import plot_log

        info["plots"] = [str(p) for p in plot_log(log, Path(args.plot))]
    if args.video:
        from mcwalk.sim.replay_video import render_video

        video = render_video(log, Path(args.video))
        info["video"] = str(video.path)
        notes.append(f"video: {video.path} ({video.frames} frames at {video.fps:g} fps)")
    if args.gif:
        from mcwalk.sim.replay_video import render_gif

        gif = render_gif(log, Path(args.gif))
        info["gif"] = str(gif.path)
        notes.append(f"gif: {gif.path} ({gif.frames} frames at {gif.fps:g} fps, "
                     f"{gif.size_bytes / 1e6:.2f} MB)")
    if args.frame:
        from mcwalk.sim.replay_video import render_frame

        info["frame"] = str(render_frame(log, Path(args.frame), args.frame_time))
        notes.append(f"frame: {info['frame']}")
    code = EXIT_OK
    if args.verify:
        from mcwalk.sim.run_session import ProgressBar
        from mcwalk.sim.run_verify import verify

        bar = ProgressBar("re-run") if _want_progress(args) else None
        try:
            check = verify(log, bar)
        finally:
            if bar is not None:
                bar.close()
        info["verify"] = check.as_dict()
        verdict = ("identical" if check.identical else
                   f"DIFFERENT (first at t = {check.first_difference_s} s, max |dq| = "
                   f"{check.max_abs_difference:.3g})")
        notes.append(f"re-run from the log's attachments: trajectory {verdict} over "
                     f"{check.samples_compared} qpos samples")
        if not check.model_identical:
            notes.append("the rebuilt model.xml differs from the attached one (the model "
                         "generator or its sources changed since the log was written)")
        if check.git_revision_logged != check.git_revision_now:
            notes.append(f"source revision: log {check.git_revision_logged}, now "
                         f"{check.git_revision_now}")
        code = EXIT_OK if check.identical else EXIT_FAILED
    for note in notes:
        print(f"mcwalk replay: {note}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        info["log"] = info.pop("log")  # last, as in ``run --json``
        _print_json(info)
    else:
        _print_replay(info)
    return code


def _print_replay(info: dict[str, Any]) -> None:
    state = (f"FELL ({info['fall_reason']})" if info["fell"] else
             "no fall" if info["fell"] is not None else "fall status unknown")
    print(f"{info['scenario']} with {info['planner']} (seed {info['seed']}): {state}, "
          f"{info['sim_time_s']:.2f} s simulated, {info['mpc_updates']} MPC updates "
          f"({info['mpc_failures']} failed)")
    rmse = info["com_tracking_rmse_m"]
    if rmse is not None:
        print(f"  CoM tracking RMSE {rmse * 100:.1f} cm")
    for key in ("plots", "video", "gif", "frame", "repaired"):
        if key in info:
            print(f"  {key}: {info[key]}")


def cmd_bench(args: argparse.Namespace) -> int:
    """Benchmarks (planner or closed loop)."""
    if args.what == "planner":
        from mcwalk.sim.bench import bench_planner

        result = bench_planner(repeats=args.repeats or 7, progress=not args.json)
    else:
        from mcwalk.sim.bench import bench_loop

        result = bench_loop(repeats=args.repeats or 1, progress=not args.json)
    if args.json:
        _print_json(result)
    elif args.what == "loop":
        from mcwalk.sim.bench import format_loop_bench

        print(format_loop_bench(result))
    else:
        from mcwalk.sim.log_json import finite_or_none, plain

        print(json.dumps(finite_or_none(plain(result)), indent=2, default=str))
    return EXIT_OK


def cmd_model_build(args: argparse.Namespace) -> int:
    """Write DIR/scene.xml for a scenario's world and print its path last."""
    from mcwalk.models import cli_build

    path = cli_build(args.scenario, Path(args.out) if args.out else None)
    print(path)
    return EXIT_OK


# ----------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from mcwalk.controller.planner import PLANNER_NAMES
    from mcwalk.sim.sweep_cli import add_disturbance_arguments, add_sweep_parser

    parser = _Parser(prog="mcwalk", description=__doc__.splitlines()[0] if __doc__ else "")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenarios", help="list built-in scenarios")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also say which values plan and run use, and describe each")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("plan", help="full-horizon open-loop CoM plan")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--planner", required=True, choices=PLANNER_NAMES)
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    p.add_argument("--save", metavar="FILE.npz", help="save the plan's arrays")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("run", help="closed-loop simulation, recorded to MCAP")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--planner", required=True, choices=PLANNER_NAMES)
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    p.add_argument("--out", metavar="FILE.mcap",
                   help="log file (default: logs/<UTC time>_<scenario>_<planner>.mcap)")
    p.add_argument("--seed", type=int, default=0, help="seed of the run's random generator")
    p.add_argument("--video", metavar="FILE.mp4", help="also render the log to an MP4")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a closed-loop setting of the scenario's [closed_loop] "
                        "table, value in TOML syntax or none (repeatable), e.g. --set "
                        "k_dcm=0.9 --set near_sole_size=[0.22,0.08]")
    add_disturbance_arguments(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("replay", help="summarize, plot, render, repair or re-run an MCAP log")
    p.add_argument("log", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    p.add_argument("--video", metavar="FILE.mp4", help="render an MP4 (headless, 30 fps)")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--gif", metavar="FILE.gif", help="render a small looping GIF (< 3 MB)")
    p.add_argument("--frame", metavar="FILE.png", help="render one frame as a PNG")
    p.add_argument("--frame-time", type=float, default=None, metavar="SECONDS",
                   help="simulation time of --frame (default: mid-run)")
    p.add_argument("--repair", metavar="OUT.mcap", help="write a valid indexed copy")
    p.add_argument("--verify", action="store_true",
                   help="re-run from the log's attachments and compare the trajectory")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("bench", help="benchmarks (speed targets are met here, not in tests)")
    p.add_argument("what", choices=("planner", "loop"))
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeats", type=int, default=None,
                   help="runs per measurement (default: 7 planner, 1 loop)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("model", help="robot model tools")
    msub = p.add_subparsers(dest="model_command", required=True, parser_class=_Parser)
    b = msub.add_parser("build", help="write DIR/scene.xml (robot + a scenario's world)")
    b.add_argument("scenario", nargs="?", default=None)
    b.add_argument("--out", metavar="DIR")
    b.set_defaults(func=cmd_model_build)
    add_sweep_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mcwalk`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args))
    except InputError as exc:
        print(f"mcwalk: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return EXIT_OK
    return code


if __name__ == "__main__":
    sys.exit(main())
