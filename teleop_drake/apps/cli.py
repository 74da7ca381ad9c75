"""The ``teleop-drake`` command line.

    teleop-drake run [SCENARIO] [--duration S] [--output DIR] [--realtime R] [--no-meshcat]
    teleop-drake scenarios
    teleop-drake keyframe SCENARIO --output FILE
    teleop-drake experiments [--output DIR] [--duration S]
    teleop-drake diagram [--output DIR] [--no-svg]
    teleop-drake bench [--duration S]
    teleop-drake sweep SCENARIO --vary FIELD=V1;V2 [--vary ...] --output DIR [--workers N | --scheduler ADDR]
    teleop-drake analyze robustness [--output DIR] [--workers N | --scheduler ADDR]

A user's mistake (a bad file, field or value) is printed on one line, with
exit code 2 and no traceback. ``run`` exits with what the run showed: 0 finished balanced,
1 the simulation failed (a state that is not finite), 3 the robot fell, 4 it lost balance
(the CoM left the polygon or a foot lost contact) without falling, 5 it stopped on an
operator fault (teleop_drake.simulation.run.exit_code).

The ``teleop-drake`` command first restarts itself once with glibc's malloc on transparent huge
pages (``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``; teleop_drake.apps.huge_pages): the loop runs
2-3 % faster so. ``TELEOP_DRAKE_HUGE_PAGES=0`` turns that off.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING

# The loops are single-threaded and the linear algebra is small (150 x 150 at most): OpenBLAS's
# threads only contend with the simulation (a frequency response took 17 s with them under load,
# 0.24 s without). Set before numpy is imported; an explicit setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from teleop_drake.common.errors import UserError

if TYPE_CHECKING:
    from teleop_drake.analysis.frequency import FrequencyOptions


def _duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--duration must be a number of seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"--duration must be positive and finite, got {text!r}")
    return value


def _count(flag: str):
    """An argparse type: a whole number of at least 1, its errors naming ``flag``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a whole number, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{flag} must be at least 1, got {text!r}")
        return value

    return parse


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

    sub.add_parser("scenarios", help="list the shipped scenarios (scenarios/*.yaml), one line each")

    keyframe = sub.add_parser(
        "keyframe",
        help="solve the standing keyframe for a scenario's stance and write it (a file for its keyframe: field)",
    )
    keyframe.add_argument("scenario", help="a scenario name or YAML file")
    keyframe.add_argument("--output", required=True, help="the keyframe file to write (YAML)")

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
    experiments.add_argument(
        "--jobs",
        type=_count("--jobs"),
        default=1,
        help="how many experiments run at once, one process each (default 1)",
    )
    experiments.add_argument(
        "--compare-first-terms",
        action="store_true",
        help="run I-III with each reading of eq. (19)'s first term and write first_terms.md instead",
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
    bench.add_argument("--no-analysis", action="store_true", help="skip the linearisation and sweep timings")

    sweep = sub.add_parser(
        "sweep",
        help="run a grid of a scenario's variants on Dask (a local cluster or a scheduler); write results.csv",
    )
    sweep.add_argument("scenario", help="a scenario name or YAML file")
    sweep.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="FIELD=V1;V2;...",
        help="a dotted scenario field (list indices allowed: pushes.0.force_N) and its values, as YAML; "
        "repeatable: the grid is every combination",
    )
    sweep.add_argument("--duration", type=_duration, default=None, help="simulated seconds per variant")
    sweep.add_argument("--output", required=True, help="folder: results.csv and variants/NNNN/")
    _cluster_arguments(sweep)

    analyze = sub.add_parser(
        "analyze", help="frequency response, passivity or robustness (on Dask) of the closed loop"
    )
    kinds = analyze.add_subparsers(dest="analysis", metavar="ANALYSIS", parser_class=_Parser)
    kinds.required = True
    frequency = kinds.add_parser(
        "frequency", help="linearise the loop, write Bode plots and check them with sine sweeps"
    )
    frequency.add_argument("--output", default="output/analysis/frequency", help="folder")
    frequency.add_argument("--scenario", default="analysis", help="analysis scenario (default analysis)")
    frequency.add_argument(
        "--operating-points",
        type=_names,
        default=["standing", "reaching"],
        help="comma list: standing,reaching",
    )
    frequency.add_argument(
        "--frequency-range",
        type=_floats,
        default=[0.05, 200.0],
        help="MIN,MAX Hz of the Bode plots (default 0.05,200)",
    )
    frequency.add_argument(
        "--points", type=int, default=120, help="frequencies in the Bode plots (default 120)"
    )
    frequency.add_argument(
        "--sweep",
        action="append",
        default=None,
        metavar="PATH=F1,F2,...",
        help="sine-sweep frequencies of a path (admittance, hand_tracking, pelvis_push); repeatable; "
        "PATH= for none (default: three per path)",
    )
    frequency.add_argument("--no-sweep", action="store_true", help="no sine sweeps (linear model only)")
    frequency.add_argument(
        "--sweep-at",
        type=_names,
        default=None,
        help="operating points to sweep at (default: standing, when it is analysed)",
    )
    frequency.add_argument(
        "--sweep-settle", type=float, default=2.0, help="simulated s before the fit (default 2)"
    )
    frequency.add_argument("--reach", type=float, default=0.12, help="the reaching point's hand travel, m")
    passivity = kinds.add_parser(
        "passivity",
        help="energy audit, passivity observer and controller, positive-real test of the admittance",
    )
    passivity.add_argument("--output", default="output/analysis/passivity", help="folder")
    passivity.add_argument("--scenario", default="analysis", help="analysis scenario (default analysis)")
    passivity.add_argument("--duration", type=_duration, default=3.0, help="simulated s per run (default 3)")
    passivity.add_argument(
        "--inputs", type=_names, default=["scripted", "random"], help="comma list: scripted,random"
    )
    passivity.add_argument(
        "--no-controller", action="store_true", help="skip the runs with the passivity controller"
    )
    passivity.add_argument(
        "--guidance", action="store_true", help="also run the corrected loop with the guidance cue"
    )
    passivity.add_argument(
        "--frequency-range", type=_floats, default=[0.05, 400.0], help="MIN,MAX Hz of the positive-real test"
    )
    passivity.add_argument(
        "--points", type=int, default=150, help="frequencies of the positive-real test (default 150)"
    )
    passivity.add_argument("--seed", type=int, default=7, help="seed of the random intent (default 7)")
    passivity.add_argument(
        "--settle", type=float, default=0.5, help="simulated s of standing before each run"
    )
    robustness = kinds.add_parser(
        "robustness",
        help="push envelope, operator-disturbance threshold and experiment III's settings map, on Dask",
    )
    from teleop_drake.analysis.robustness import add_robustness_arguments

    add_robustness_arguments(robustness)
    _cluster_arguments(robustness)
    return parser


def _cluster_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:PORT", help="a running Dask scheduler to use"
    )
    where.add_argument(
        "--workers",
        type=_count("--workers"),
        default=2,
        help="worker processes of a local Dask cluster on 127.0.0.1 (default 2)",
    )


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def _floats(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None
    return values


def _range(values: list[float], name: str) -> tuple[float, float]:
    if len(values) != 2:
        raise UserError(f"{name}: give MIN,MAX in Hz, got {values!r}")
    return values[0], values[1]


def frequency_options(args: argparse.Namespace) -> FrequencyOptions:
    """The FrequencyOptions of parsed ``analyze frequency`` arguments (UserError for a bad --sweep)."""
    from teleop_drake.analysis.frequency import FrequencyOptions

    low, high = _range(args.frequency_range, "--frequency-range")
    options = FrequencyOptions(
        output_dir=args.output,
        scenario=args.scenario,
        operating_points=args.operating_points,
        min_frequency_hz=low,
        max_frequency_hz=high,
        points=args.points,
        sweep_settle_s=args.sweep_settle,
        sweep_operating_points=(
            args.sweep_at
            if args.sweep_at is not None
            else [p for p in ("standing",) if p in args.operating_points]
        ),
        reach_m=args.reach,
    )
    if args.no_sweep:
        options.sweep_frequencies_hz = {}
    for item in args.sweep or []:
        path, separator, values = item.partition("=")
        if not separator:
            raise UserError(f"--sweep: expected PATH=F1,F2,..., got {item!r}")
        try:
            options.sweep_frequencies_hz[path.strip()] = _floats(values)
        except argparse.ArgumentTypeError as e:
            raise UserError(f"--sweep {path}: {e}") from None
    return options


def _analyze(args) -> int:
    if args.analysis == "robustness":
        from teleop_drake.analysis.robustness import analyze_robustness, robustness_options

        analyze_robustness(robustness_options(args), scheduler=args.scheduler, workers=args.workers)
        return 0
    if args.analysis == "frequency":
        from teleop_drake.analysis.frequency import analyze_frequency

        summary = analyze_frequency(frequency_options(args))
        failed = [
            f"{point}/{path}"
            for point, record in summary["operating_points"].items()
            for path, result in record["paths"].items()
            if result["sweep_within_tolerance"] is False
        ]
        if failed:
            print(f"sweep and linear model disagree beyond 10 % / 10 deg on: {', '.join(failed)}")
        return 0
    from teleop_drake.analysis.passivity_analysis import PassivityOptions, analyze_passivity

    low, high = _range(args.frequency_range, "--frequency-range")
    analyze_passivity(
        PassivityOptions(
            output_dir=args.output,
            scenario=args.scenario,
            duration_s=args.duration,
            inputs=args.inputs,
            controller=not args.no_controller,
            guidance=args.guidance,
            min_frequency_hz=low,
            max_frequency_hz=high,
            points=args.points,
            random_seed=args.seed,
            settle_s=args.settle,
        )
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        if args.command == "run":
            from pathlib import Path

            from teleop_drake.builders.scenario import load_scenario
            from teleop_drake.simulation.run import RunOptions, exit_code, run_scenario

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
            return exit_code(run_scenario(scenario, options).summary)
        if args.command == "scenarios":
            from teleop_drake.builders.scenario import known_scenarios, load_scenario

            names = known_scenarios()
            width = max(len(n) for n in names)
            for name in names:
                print(f"{name:{width}s}  {load_scenario(name).description}")
            return 0
        if args.command == "keyframe":
            from pathlib import Path

            from teleop_drake.builders.balancing import resolve_repo_path
            from teleop_drake.builders.scenario import load_scenario
            from teleop_drake.builders.stance_keyframe import keyframe_text, solve_stance_keyframe
            from teleop_drake.robot.model import DEFAULT_URDF

            scenario = load_scenario(args.scenario)
            urdf = resolve_repo_path(scenario.model) if scenario.model else DEFAULT_URDF
            solved = solve_stance_keyframe(scenario.stance, scenario.balancer.f_min_N, urdf=urdf)
            output = Path(args.output)
            try:
                output.parent.mkdir(parents=True, exist_ok=True)
                output.write_text(
                    keyframe_text(
                        solved,
                        f"Standing keyframe for the stance of scenario {scenario.name}\n"
                        f"(teleop-drake keyframe {args.scenario} --output {args.output}).",
                    )
                )
            except OSError as e:
                raise UserError(f"--output {args.output}: cannot write it ({e.strerror})") from None
            print(f"wrote {output}")
            return 0
        if args.command == "experiments":
            from teleop_drake.analysis.experiments import run_experiments

            if args.compare_first_terms:
                from teleop_drake.analysis.experiments import compare_first_terms

                results = compare_first_terms(args.output, jobs=args.jobs, duration_s=args.duration)
                print(f"wrote {args.output}/first_terms.md ({len(results)} runs)")
                return 0
            results = run_experiments(args.output, duration_s=args.duration, jobs=args.jobs)
            print(f"wrote {args.output}/results.md ({len(results)} experiments)")
            return 0
        if args.command == "diagram":
            from teleop_drake.apps.diagram_export import DIAGRAM_DIR, export_diagrams

            paths = export_diagrams(args.output or DIAGRAM_DIR, svg=not args.no_svg)
            print(f"wrote {len(paths)} files to {paths[0].parent}/")
            return 0
        if args.command == "bench":
            from teleop_drake.apps.bench import run_benchmarks

            run_benchmarks(duration_s=args.duration, analysis=not args.no_analysis)
            return 0
        if args.command == "sweep":
            from teleop_drake.analysis.sweep import parse_vary, run_sweep

            rows = run_sweep(
                args.scenario,
                [parse_vary(text) for text in args.vary],
                output_dir=args.output,
                duration_s=args.duration,
                scheduler=args.scheduler,
                workers=args.workers,
            )
            return 0 if all(r["status"] == "ok" for r in rows) else 1
        if args.command == "analyze":
            return _analyze(args)
    except UserError as e:
        print(f"teleop-drake: error: {e}", file=sys.stderr)
        return 2
    return 2


def entry() -> int:
    """The ``teleop-drake`` console script: first restarts the process once with glibc's malloc on
    transparent huge pages (teleop_drake.apps.huge_pages; TELEOP_DRAKE_HUGE_PAGES=0 turns it off),
    then :func:`main`. main itself never restarts (tests and scripts call it in their process)."""
    from teleop_drake.apps.huge_pages import restart_with_huge_pages

    restart_with_huge_pages()
    return main()


if __name__ == "__main__":
    sys.exit(entry())
