"""The ``teleop-drake`` command line.

    teleop-drake run [SCENARIO] [--duration S] [--output DIR] [--realtime R] [--no-meshcat]
    teleop-drake experiments [--output DIR] [--duration S]
    teleop-drake diagram [--output DIR] [--no-svg]
    teleop-drake bench [--duration S]

A user's mistake (a bad file, field or value) is printed on one line, with
exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys

from teleop_drake.errors import UserError


def _duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--duration must be a number of seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"--duration must be positive and finite, got {text!r}")
    return value


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--realtime must be a number, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"--realtime must be >= 0 and finite, got {text!r}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as argparse does, without the usage block
        self.exit(2, f"{self.prog}: error: {message}\n")


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="teleop-drake",
        description="Task-relevant haptic shared control for humanoid teleoperation, simulated in Drake.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    run = sub.add_parser("run", help="simulate a scenario, live in Meshcat, and write its recording and log")
    run.add_argument(
        "scenario",
        nargs="?",
        default="stand",
        help="a scenario name (scenarios/NAME.yaml: stand, fall, push_forward, ...) or a YAML file (default stand)",
    )
    run.add_argument(
        "--duration", type=_duration, default=None, help="simulated seconds (default: the scenario's)"
    )
    run.add_argument("--output", default=None, help="output folder (default output/<scenario>)")
    run.add_argument(
        "--realtime",
        type=_rate,
        default=1.0,
        help="target real-time rate; 0 runs as fast as possible (default 1)",
    )
    run.add_argument("--no-meshcat", action="store_true", help="no live view and no recording.html")
    run.add_argument("--model", default=None, help="robot model file (URDF)")
    run.add_argument("--keyframe", default=None, help="initial configuration (YAML)")

    experiments = sub.add_parser(
        "experiments",
        help="run the paper's experiments I-III and write results.md beside the paper's numbers",
    )
    experiments.add_argument(
        "--output", default="output/experiments", help="folder (default output/experiments)"
    )
    experiments.add_argument(
        "--duration", type=_duration, default=None, help="simulated seconds per experiment"
    )

    diagram = sub.add_parser(
        "diagram", help="write the block diagrams (Graphviz source and SVG) to diagrams/"
    )
    diagram.add_argument("--output", default=None, help="folder (default diagrams/ in the repository)")
    diagram.add_argument("--no-svg", action="store_true", help="only the Graphviz sources")

    bench = sub.add_parser("bench", help="print real-time factors and QP solve times, measured in one run")
    bench.add_argument(
        "--duration", type=_duration, default=5.0, help="simulated seconds per loop (default 5)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        if args.command == "run":
            from pathlib import Path

            from teleop_drake.run import RunOptions, run_scenario
            from teleop_drake.scenario import load_scenario

            scenario = load_scenario(args.scenario)
            if args.model:
                scenario.model = args.model
            if args.keyframe:
                scenario.keyframe = args.keyframe
            options = RunOptions(
                duration_s=args.duration,
                output_dir=args.output or f"output/{Path(args.scenario).stem}",
                realtime_rate=args.realtime,
                meshcat=not args.no_meshcat,
                progress=True,
            )
            result = run_scenario(scenario, options)
            return (
                0 if result.summary["ending"] in ("finished", "fell", "lost_balance", "operator_fault") else 1
            )
        if args.command == "experiments":
            from teleop_drake.experiments import run_experiments

            results = run_experiments(args.output, duration_s=args.duration)
            print(f"wrote {args.output}/results.md ({len(results)} experiments)")
            return 0
        if args.command == "diagram":
            from teleop_drake.diagrams import DIAGRAM_DIR, export_diagrams

            paths = export_diagrams(args.output or DIAGRAM_DIR, svg=not args.no_svg)
            print(f"wrote {len(paths)} files to {paths[0].parent}/")
            return 0
        if args.command == "bench":
            from teleop_drake.bench import run_benchmarks

            run_benchmarks(duration_s=args.duration)
            return 0
    except UserError as e:
        print(f"teleop-drake: error: {e}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    sys.exit(main())
