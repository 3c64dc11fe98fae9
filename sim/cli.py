"""The ``mcwalk`` command line (see the README and ``shared/CONTRACT.md``).

Exit codes: 0 success; 1 the command completed but failed its purpose (the robot fell, or
the planner found no balanced solution); 2 bad input or usage, with a one-line message on
stderr. Unexpected errors keep their traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from mcwalk.errors import InfeasibleError, InputError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line on stderr, exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _print_json(obj: dict[str, Any]) -> None:
    print(json.dumps(obj, default=_json_default))


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


# ----------------------------------------------------------------------------- commands


def cmd_scenarios(args: argparse.Namespace) -> int:
    """List the built-in scenarios, one per line."""
    from mcwalk.controller.scenario import builtin_scenarios, load_scenario

    for name in builtin_scenarios():
        if args.verbose:
            print(f"{name}\t{load_scenario(name).description}")
        else:
            print(name)
    return EXIT_OK


def _scenario_mass(scenario: Any) -> float:
    if scenario.mass is not None:
        return float(scenario.mass)
    from mcwalk.models import robot_mass  # type: ignore[attr-defined]

    return float(robot_mass(scenario.robot_variant))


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
        for key_name in ("saved", "plots"):
            if key_name in info:
                print(f"  {key_name}: {info[key_name]}")
    if not report.feasible:
        print("mcwalk plan: the plan is not balanced (oracle residual above 1% of M|g|)",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """Benchmarks (planner or closed loop)."""
    if args.what == "planner":
        from mcwalk.sim.bench import bench_planner

        result = bench_planner(repeats=args.repeats, progress=not args.json)
    else:
        from mcwalk.sim.bench import bench_loop

        result = bench_loop(progress=not args.json)
    if args.json:
        _print_json(result)
    else:
        print(json.dumps(result, indent=2, default=_json_default))
    return EXIT_OK


def cmd_model_build(args: argparse.Namespace) -> int:
    """Write DIR/scene.xml for a scenario's world and print its path last."""
    from mcwalk.models import cli_build

    path = cli_build(args.scenario, Path(args.out) if args.out else None)
    print(path)
    return EXIT_OK


def _not_yet(what: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise InputError(f"'{what}' is not implemented yet (see the open issues)")

    return run


# ----------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from mcwalk.controller.planner import PLANNER_NAMES

    parser = _Parser(prog="mcwalk", description=__doc__.splitlines()[0] if __doc__ else "")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenarios", help="list built-in scenarios")
    p.add_argument("-v", "--verbose", action="store_true", help="also print descriptions")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("plan", help="full-horizon open-loop CoM plan")
    p.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    p.add_argument("--planner", required=True, choices=PLANNER_NAMES)
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    p.add_argument("--save", metavar="FILE.npz", help="save the plan's arrays")
    p.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("run", help="closed-loop simulation")
    p.add_argument("scenario")
    p.add_argument("--planner", required=True, choices=PLANNER_NAMES)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_not_yet("mcwalk run"))

    p = sub.add_parser("replay", help="summarize, plot or render an MCAP log")
    p.add_argument("log")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_not_yet("mcwalk replay"))

    p = sub.add_parser("bench", help="benchmarks (speed targets are met here, not in tests)")
    p.add_argument("what", choices=("planner", "loop"))
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeats", type=int, default=7, help="runs per measurement")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("model", help="robot model tools")
    msub = p.add_subparsers(dest="model_command", required=True, parser_class=_Parser)
    b = msub.add_parser("build", help="write DIR/scene.xml (robot + a scenario's world)")
    b.add_argument("scenario", nargs="?", default=None)
    b.add_argument("--out", metavar="DIR")
    b.set_defaults(func=cmd_model_build)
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
