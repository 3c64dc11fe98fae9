"""``python -m mcwalk.models build [SCENARIO] [--out DIR]`` and ``render [SCENARIO ...]``.

A stand-in for ``mcwalk model build`` (the CLI proper lives in ``mcwalk.sim.cli``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mcwalk.controller.scenario import builtin_scenarios, load_scenario
from mcwalk.errors import InputError


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m mcwalk.models")
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="write DIR/scene.xml for a scenario")
    build.add_argument("scenario", nargs="?")
    build.add_argument("--out", type=Path)
    render = commands.add_parser("render", help="write scene_<name>.png per scenario")
    render.add_argument("scenarios", nargs="*")
    render.add_argument("--out", type=Path, default=Path("docs/img"))
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            from .scene import cli_build

            print(cli_build(args.scenario, args.out))
        else:
            from .render import render_scene

            for name in args.scenarios or list(builtin_scenarios()):
                scenario = load_scenario(name)
                print(render_scene(scenario, args.out / f"scene_{scenario.name}.png"))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
