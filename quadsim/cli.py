"""The ``quadsim`` command: argparse subcommands that wire scenario, runs and outputs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="quadsim", description="Quadcopter flight-controller testbed on MuJoCo (ESO + dual-power SMC vs PD)."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario once per controller, print metrics, write outputs")
    run.add_argument("scenario", nargs="?", default=None,
                     help="scenario file or bundled name (default: the paper scenario, paper_table2)")  # fmt: skip
    run.add_argument("--controller", "-c", action="append", metavar="NAME",
                     help="controller to run (repeatable; default: the scenario's list)")  # fmt: skip
    run.add_argument("--out", type=Path, default=Path("recordings"), help="output folder (default: recordings/)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field by dotted path, e.g. --set duration=3 (repeatable)")  # fmt: skip

    check = sub.add_parser("check", help="validate a scenario file without running it")
    check.add_argument("scenario", nargs="?", default=None)
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    sub.add_parser("list", help="list bundled scenarios and controllers with their default gains")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 1 a run failed or missed a bound, 2 bad input)."""
    args = build_parser().parse_args(argv)
    from quadsim.errors import QuadsimError

    try:
        if args.command == "run":
            return _run(args)
        if args.command == "check":
            return _check(args)
        return _list()
    except QuadsimError as exc:
        print(f"quadsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _run(args: argparse.Namespace) -> int:
    from quadsim.runs import run_directory, run_scenario, write_outcome
    from quadsim.scenario import load_scenario
    from quadsim.tables import outcomes_table

    scenario = load_scenario(args.scenario, args.overrides)
    names = args.controller or [c.name for c in scenario.controllers]
    for name in names:  # every name is checked before anything runs or is written
        try:
            scenario.controller(name)
        except Exception as exc:
            raise type(exc)(f"--controller {name}: {exc}") from None
    outcomes = []
    for name in names:
        outcome = run_scenario(scenario, name)
        write_outcome(outcome, run_directory(args.out, scenario, name))
        outcomes.append(outcome)
    print(f"{scenario.name}: {scenario.description}".rstrip(": "))
    print(outcomes_table(outcomes))
    print(f"outputs in {args.out}/{scenario.name}__<controller>/")
    return EXIT_OK if all(o.ok for o in outcomes) else EXIT_FAILED


def _check(args: argparse.Namespace) -> int:
    from quadsim.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    print(f"{scenario.source}: ok ({scenario.name}, {scenario.duration:g} s, "
          f"controllers {', '.join(c.name for c in scenario.controllers)})")  # fmt: skip
    return EXIT_OK


def _list() -> int:
    from quadsim import assets
    from quadsim.scenario import load_scenario
    from quadsim.tables import controllers_listing

    print("scenarios:")
    for path in assets.bundled_scenarios():
        scenario = load_scenario(path)
        print(f"  {path.stem}: {scenario.description}")
    print("\ncontrollers:")
    print("  " + controllers_listing().replace("\n", "\n  "))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
