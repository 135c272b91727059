"""The ``mgrs`` command line: a thin shell over the plant, the systematics and the files.

Commands
--------
``mgrs simulate SCENARIO.toml -o data.h5 [--duration S] [--seed N] [--json]``
    Run the plant over the scenario and write a sensor-data file with ``truth/``.
``mgrs systematics [SCENARIO.toml] [--json]``
    Print the systematic error budget of a scenario (default: the paper's).
``mgrs budget FILE.toml [-o DIR] [--json]``
    Tabulate and plot the MC error budget in the science band (mgrs_fmu/budget.py).
``mgrs bench plant``
    Time the plant and print the figures as JSON.

Exit status: 0 on success, 2 on a user error (bad arguments, a missing file, a scenario or
data file that does not validate), printed as one line ``mgrs: error: <message>`` on
stderr; 130 on Ctrl-C or SIGTERM, leaving no partial output file.  A traceback means a bug;
``-vv`` shows the traceback of user errors too.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import sys
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, Final, NoReturn

from mgrs_fmu.cli.interrupts import checked, raise_if_signalled, signals_interrupt
from mgrs_fmu.cli.progress import progress_bar, progress_enabled
from mgrs_fmu.fmi.host.master import FmuError

__all__ = ["PAPER_SCENARIO", "main"]

PAPER_SCENARIO: Final[Path] = Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"
"""Default scenario of ``mgrs systematics``; the built-in paper configuration stands in
where the file is not installed."""

EXIT_USAGE: Final[int] = 2
EXIT_INTERRUPTED: Final[int] = 130  # 128 + SIGINT, as shells report Ctrl-C

_LOGGERS: Final[tuple[str, ...]] = ("mgrs_fmu", "models", "estimators")
"""The project's loggers, which ``-q``/``-v`` set; third-party loggers keep theirs."""

log = logging.getLogger(__name__)


class _UsageError(Exception):
    """Bad command-line arguments (argparse's own errors, turned into one line)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see '{self.prog} --help')")


# ----------------------------------------------------------------------------- arguments
def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def _methods(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    known = ("ls", "kf")
    bad = [name for name in names if name not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated names from {', '.join(known)}, got {text!r}")
    return list(dict.fromkeys(names))


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def _version() -> str:
    try:
        return metadata.version("mgrs-fmu")
    except metadata.PackageNotFoundError:
        return "unknown"


def _parser() -> _Parser:
    # -q/-v on the top parser and on each command, so that both `mgrs -v simulate` and
    # `mgrs simulate -v` work; SUPPRESS keeps a command's absent flag from resetting them.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-v", "--verbose", action="count", default=argparse.SUPPRESS,
        help="more log output on stderr (-vv: debug, with tracebacks)",
    )
    common.add_argument(
        "-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
        help="errors only on stderr, no progress bar",
    )
    parser = _Parser(
        prog="mgrs",
        description="Modular Gravitational Reference Sensor: simulation, systematics, files.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"mgrs-fmu {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    simulate = commands.add_parser(
        "simulate", parents=[common], help="run the plant and write a sensor-data file",
        description="Run the plant over a scenario and write a sensor-data file "
        "(data-format.md) with truth/; its attribute 'scenario' holds the scenario run, "
        "as TOML that this command reads back.",
    )
    simulate.add_argument("scenario", metavar="SCENARIO.toml", type=Path)
    simulate.add_argument(
        "-o", "--output", required=True, type=Path, metavar="DATA.h5",
        help="sensor-data file to write (replaced only when the run completes)",
    )
    simulate.add_argument(
        "--duration", type=_positive_float, metavar="S",
        help="simulated time [s], instead of the scenario's simulation.duration",
    )
    simulate.add_argument(
        "--seed", type=_seed, metavar="N",
        help="random seed, instead of the scenario's simulation.seed",
    )
    simulate.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    simulate.set_defaults(run=_simulate)

    systematics = commands.add_parser(
        "systematics", parents=[common], help="print the systematic error budget",
        description="Print the systematic error budget of a scenario.",
    )
    systematics.add_argument(
        "scenario", metavar="SCENARIO.toml", type=Path, nargs="?",
        help=f"default: {PAPER_SCENARIO.relative_to(PAPER_SCENARIO.parents[1])}, or the "
        "built-in paper configuration where that file is not installed",
    )
    systematics.add_argument("--json", action="store_true", help="print the report as JSON")
    systematics.set_defaults(run=_systematics)

    budget = commands.add_parser(
        "budget", parents=[common], help="tabulate and plot the MC error budget in the science band",
        description="The Sec. V contributions to the MC measurement in 0.1 mHz-1 Hz (sensor noise "
        "through S†, attitude jitter through Eq. 16-18, the angular rate against the 0.6 urad/s limit, "
        "a temperature gradient changing A_10) against 10 pm/sqrt(Hz) and the 40 pm/sqrt(Hz) "
        "optical-path budget. FILE is a scenario or a budget file (mgrs_fmu/budget.py).",
    )
    budget.add_argument("file", metavar="FILE.toml", type=Path)
    budget.add_argument("-o", "--output", type=Path, default=Path("out/budget"), metavar="DIR",
                        help="directory for error_budget.png (default out/budget)")
    budget.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    budget.set_defaults(run=_budget)

    sweep = commands.add_parser(
        "sweep", parents=[common], help="Monte Carlo over seeds and scenario parameters",
        description="Simulate the scenario at every combination of the --vary values and seed, score "
        "the estimators on each (spin-frequency error over the Cramer-Rao bound at 20 s, MC error ASD "
        "over the floor), and write RESULTS/results.csv, results.h5 and summary.png. Finished points "
        "are kept in RESULTS/points/: a re-run skips them (see mgrs_fmu/sweep.py).",
    )
    sweep.add_argument("scenario", metavar="SCENARIO.toml", type=Path)
    sweep.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="a scenario key section.name (or 'estimator') and its values; repeat for a grid")
    sweep.add_argument("--seeds", type=int, default=1, metavar="N", help="noise seeds per point (default 1)")
    sweep.add_argument("--duration", type=_positive_float, default=100.0, metavar="S",
                       help="simulated time per point (default 100 s; at least 25, and 75 for the batch "
                       "estimator's MC score)")
    sweep.add_argument("--methods", default="ls,kf", type=_methods, metavar="M[,M]",
                       help="estimators when 'estimator' is not varied (default ls,kf)")
    sweep.add_argument("-o", "--output", type=Path, required=True, metavar="RESULTS",
                       help="directory of the results (and of the finished points)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler instead of a local pool")
    sweep.add_argument("--workers", type=int, metavar="N", help="local pool size (default: the number of cores)")
    sweep.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    sweep.set_defaults(run=_sweep)

    estimate = commands.add_parser(
        "estimate", parents=[common], help="estimate p and the spin frequency from a sensor-data file",
        description="Run an estimator over any sensor-data file (data-format.md) and write an "
        "estimate file. Method 'ls': the paper's batch least squares (Sec. VII); 'kf': the "
        "Kalman filter that tracks all spin harmonics (estimators/kalman.py).",
    )
    estimate.add_argument("data", metavar="DATA.h5", type=Path)
    estimate.add_argument("--method", default="ls", choices=["ls", "kf"], help="estimator (default: ls)")
    estimate.add_argument(
        "-o", "--output", required=True, type=Path, metavar="EST.h5",
        help="estimate file to write (replaced only when the run completes)",
    )
    estimate.add_argument("--batch", type=_positive_float, metavar="S",
                          help="batch (ls) or phase-measurement block (kf) length [s] (default 1)")
    estimate.add_argument("--rate", type=_positive_float, metavar="HZ",
                          help="output rate of method kf [Hz] (default 10; a divisor of the sample rate)")
    estimate.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    estimate.set_defaults(run=_estimate)

    compare = commands.add_parser(
        "compare", parents=[common], help="run estimators over a data file with truth and score them",
        description="Run estimators over a sensor-data file that has truth/ (from 'mgrs simulate'), "
        "print per method the spin-frequency error at 5/20/100 s and its ratio to the "
        "Cramér-Rao bound, the MC error ASD over the noise floor per decade, NEES and the "
        "real-time factor, and write plots (spin convergence, MC error ASD).",
    )
    compare.add_argument("data", metavar="DATA.h5", type=Path)
    compare.add_argument("--methods", default="ls,kf", type=_methods, metavar="M[,M]",
                         help="comma-separated methods (default: ls,kf)")
    compare.add_argument("-o", "--output", type=Path, default=Path("out/compare"), metavar="DIR",
                         help="directory for the estimate files and plots (default: out/compare)")
    compare.add_argument("--json", action="store_true",
                         help="print the table as JSON: one object per method, keyed by its name")
    compare.set_defaults(run=_compare)

    fmu = commands.add_parser(
        "fmu", parents=[common], help="build or check FMI 2.0 and 3.0 Co-Simulation FMUs",
        description="Build the project's FMUs (FMI 2.0 or 3.0 Co-Simulation, loadable by any FMI host "
        "with nothing set by hand) or check any FMU.",
    )
    fmu_commands = fmu.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    fmu_build = fmu_commands.add_parser(
        "build", parents=[common], help="build an FMU",
        description="Build an FMU: 'plant' wraps models.plant.Plant for the scenario given "
        "(inputs p and attitude, outputs z[1..K] and the true spin phase; step = 1/sample_rate); "
        "'estimator' wraps the ls or kf estimator for that scenario's sensor layout (inputs "
        "z[1..K], outputs p_hat, spin_frequency and their standard deviations); 'controller' "
        "wraps a discrete state-space controller (models/controller.py) given as JSON; "
        "'spacecraft' wraps the spacecraft relative motion, disturbances and attitude jitter "
        "(models/spacecraft.py; input thrust, outputs p and attitude) with the [spacecraft] "
        "parameters of a drag-free file.",
    )
    fmu_build.add_argument("kind", choices=["plant", "estimator", "controller", "spacecraft"],
                           help="the FMU to build")
    fmu_build.add_argument("--dragfree", type=Path, metavar="DRAGFREE.toml",
                           help="for 'spacecraft': the drag-free file whose [spacecraft] parameters, sample "
                           "rate and seed (+1000) are the start values (default: the model defaults, 1 kHz, "
                           "seed 1000)")
    fmu_build.add_argument("--controller", type=Path, metavar="CONTROLLER.json",
                           help="for 'controller': the discrete state space (keys a, b, c, d, dt; "
                           "inputs p_hat.x/y/z [m], outputs thrust.x/y/z [N])")
    fmu_build.add_argument("--method", choices=["ls", "kf"], default="kf",
                           help="start value of the estimator's method parameter (default kf)")
    fmu_build.add_argument("--fmi-version", type=int, choices=[2, 3], default=2, metavar="{2,3}",
                           help="FMI version of the FMU: 2 (2.0, the default) or 3 (3.0)")
    fmu_build.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                           help="directory (or .fmu path) to write")
    fmu_build.add_argument("--scenario", type=Path, metavar="SCENARIO.toml",
                           help=f"scenario baked into the FMU (default {PAPER_SCENARIO.name})")
    fmu_build.set_defaults(run=_fmu_build)
    fmu_check = fmu_commands.add_parser(
        "check", parents=[common], help="validate an FMU and run it briefly",
        description="Validate FILE.fmu with fmpy and simulate it for a short time; exit 1 on any "
        "problem, printing each.",
    )
    fmu_check.add_argument("fmu", metavar="FILE.fmu", type=Path)
    fmu_check.add_argument("--duration", type=_positive_float, default=0.1, metavar="S",
                           help="simulated time of the check [s] (default 0.1)")
    fmu_check.add_argument("--json", action="store_true", help="print the result as one JSON line")
    fmu_check.set_defaults(run=_fmu_check)

    cosim = commands.add_parser(
        "cosim", parents=[common], help="co-simulate a system of FMUs described in TOML",
        description="Run the FMUs and connections of SYSTEM.toml (see mgrs_fmu/fmi/host/system.py for the "
        "format) in the Python master or in libcosim, and print the last value of each recorded "
        "variable.",
    )
    cosim.add_argument("system", metavar="SYSTEM.toml", type=Path)
    cosim.add_argument("--engine", choices=["python", "libcosim"], help="instead of the file's engine")
    cosim.add_argument("--stop-time", type=_positive_float, metavar="S", help="instead of the file's stop_time")
    cosim.add_argument("--output", type=Path, metavar="FILE.csv",
                       help="write the recorded series (Python engine) as CSV")
    cosim.add_argument("--export-ssp", type=Path, metavar="FILE.ssp",
                       help="also write the system as an SSP archive (SystemStructure.ssd and the FMUs), "
                       "which libcosim and fmpy.ssp run")
    cosim.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    cosim.set_defaults(run=_cosim)

    dragfree = commands.add_parser(
        "dragfree", parents=[common], help="close the drag-free loop through an estimator",
        description="Run the drag-free loop of DRAGFREE.toml (see mgrs_fmu/dragfree.py): print the "
        "margins, the residual RMS and ASD, the measurement error against the noise floor and the "
        "attitude systematic (Eq. 16-18), the thrust statistics, and write plots (Bode with margins, "
        "residual ASD against 3 nm/sqrt(Hz), measurement-error ASD). With --fmu the loop runs as four "
        "FMUs (spacecraft, plant, estimator, controller; written to DIR/fmus with their system file).",
    )
    dragfree.add_argument("config", metavar="DRAGFREE.toml", type=Path)
    dragfree.add_argument("--duration", type=_positive_float, metavar="S", help="instead of the file's duration")
    dragfree.add_argument("-o", "--output", type=Path, default=Path("out/dragfree"), metavar="DIR",
                          help="directory for the plots (default out/dragfree)")
    dragfree.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    dragfree.add_argument("--fmu", action="store_true", help="run the loop as a pure FMU co-simulation")
    dragfree.add_argument("--engine", choices=["python", "libcosim"], default="python",
                          help="with --fmu: the co-simulation engine (default python, the harness)")
    dragfree.set_defaults(run=_dragfree)

    bench = commands.add_parser(
        "bench", parents=[common], help="time a component, print JSON",
        description="Time a component and print the figures as one JSON line.",
    )
    bench.add_argument("target", choices=["plant", "estimate", "fmu"])
    bench.add_argument("--method", default="ls", choices=["ls", "kf"],
                       help="estimator timed by 'bench estimate' (default: ls)")
    bench.set_defaults(run=_bench)
    return parser


# ----------------------------------------------------------------------------- commands
def _json_default(value: Any) -> Any:
    """JSON for numpy values and paths (``json.dumps(..., default=_json_default)``)."""
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def _with_simulation(scenario: Any, **overrides: Any) -> Any:
    """``scenario`` with ``simulation.<key>`` replaced for each override not None."""
    overrides = {key: value for key, value in overrides.items() if value is not None}
    return scenario.replace("simulation", **overrides) if overrides else scenario


def _simulate(args: argparse.Namespace) -> int:
    from models.scenario import load_scenario

    from ..runs.simulate import simulate_to_file

    scenario = _with_simulation(load_scenario(args.scenario), duration=args.duration, seed=args.seed)
    rate = scenario.sensors.sample_rate
    show = progress_enabled() and not args.quiet
    with progress_bar(round(scenario.simulation.duration * rate), desc="simulate", unit="sample",
                      enabled=show) as bar:
        summary = simulate_to_file(scenario, args.output, on_progress=checked(bar.update))
    if args.json:
        print(json.dumps(summary.to_dict(), default=_json_default))
    else:
        print(
            f"wrote {summary.output}\n"
            f"  samples     {summary.samples} x {summary.sensors} sensors at {summary.sample_rate:g} Hz\n"
            f"  duration    {summary.duration:g} s simulated, seed {summary.seed}\n"
            f"  wall time   {summary.wall_time:.3g} s ({summary.setup_time:.3g} s setup), "
            f"{summary.real_time_factor:.3g}x real time"
        )
    return 0


def _estimate(args: argparse.Namespace) -> int:
    from ..io import read_sensor_data
    from ..runs.estimate import estimate_file

    meta = read_sensor_data(args.data, load=False)
    total = meta.n_samples
    show = progress_enabled() and not args.quiet
    with progress_bar(total, desc="estimate", unit="sample", enabled=show) as bar:
        summary = estimate_file(args.data, args.output, method=args.method, batch_duration=args.batch,
                                output_rate=args.rate, on_progress=checked(bar.update))
    if args.json:
        print(json.dumps(summary, default=_json_default))
    else:
        print(
            f"wrote {summary['output']}\n"
            f"  method      {summary['method']}, {summary['batches']} estimates\n"
            f"  duration    {summary['duration']:g} s of data, delay {summary['delay_applied']:.3g} s applied\n"
            f"  wall time   {summary['wall_time']:.3g} s, {summary['real_time_factor']:.3g}x real time"
        )
    return 0


def _compare(args: argparse.Namespace) -> int:
    from ..io import read_sensor_data
    from ..runs.compare import compare_file, format_table

    total = read_sensor_data(args.data, load=False).n_samples * len(args.methods)
    show = progress_enabled() and not args.quiet
    with progress_bar(total, desc="compare", unit="sample", enabled=show) as bar:
        results = compare_file(args.data, methods=args.methods, output_dir=args.output, on_progress=checked(bar.update))
    if args.json:
        print(json.dumps(results, default=_json_default))
    else:
        print(format_table(results))
        print(f"plots and estimate files in {args.output}")
    return 0


def _fmu_build(args: argparse.Namespace) -> int:
    from ..fmi.export.builder import (
        build_controller_fmu,
        build_estimator_fmu,
        build_plant_fmu,
        build_spacecraft_fmu,
    )

    version = args.fmi_version
    if args.kind == "spacecraft":
        if args.dragfree is not None:
            from ..runs.loop import load_dragfree

            cfg = load_dragfree(args.dragfree)
            path = build_spacecraft_fmu(args.output, cfg.spacecraft, sample_rate=cfg.scenario.sensors.sample_rate,
                                        seed=cfg.scenario.simulation.seed + 1000, fmi_version=version)
        else:
            path = build_spacecraft_fmu(args.output, seed=1000, fmi_version=version)
    elif args.kind == "plant":
        path = build_plant_fmu(args.output, args.scenario, fmi_version=version)
    elif args.kind == "estimator":
        path = build_estimator_fmu(args.output, args.scenario, method=args.method, fmi_version=version)
    else:
        if args.controller is None:
            raise ValueError("--controller: expected a CONTROLLER.json for 'fmu build controller', got none")
        path = build_controller_fmu(args.output, args.controller, fmi_version=version)
    print(f"wrote {path}")
    return 0


def _fmu_check(args: argparse.Namespace) -> int:
    from ..fmi.export.builder import check_fmu

    problems, summary = check_fmu(args.fmu, duration=args.duration)
    if args.json:
        print(json.dumps({"fmu": str(args.fmu), "problems": problems, "summary": summary, "valid": not problems}))
        return 1 if problems else 0
    for problem in problems:
        print(f"problem: {problem}")
    print(summary)
    return 1 if problems else 0


def _cosim(args: argparse.Namespace) -> int:
    from ..fmi.host.system import export_ssp, load_system, run_system

    system = load_system(args.system)
    if args.stop_time is not None:
        system.stop_time = args.stop_time
    if args.export_ssp is not None:
        export_ssp(system, args.export_ssp)
    show = progress_enabled() and not args.quiet
    with progress_bar(int(round(system.stop_time / system.step)), desc="cosim", unit="step", enabled=show) as bar:
        result = run_system(system, args.engine, on_progress=checked(bar.update))
    series = result.pop("series")
    if args.output is not None:
        if series is None:
            raise ValueError("--output: expected the python engine (libcosim runs return last values only)")
        import numpy as np

        names = ["time"] + [k for k in series if k != "time"]
        tmp = args.output.with_name(args.output.name + ".part")
        np.savetxt(tmp, np.column_stack([series[n] for n in names]), delimiter=",", header=",".join(names),
                   comments="", fmt="%.17g")
        tmp.replace(args.output)
        result["output"] = str(args.output)
    if args.export_ssp is not None:
        result["ssp"] = str(args.export_ssp)
    if args.json:
        print(json.dumps(result, default=_json_default))
    else:
        print(f"{result['engine']}: {result['stop_time']:g} s at {result['step']:g} s steps in "
              f"{result['wall_time']:.3g} s ({result['real_time_factor']:.3g}x real time)")
        for key, value in result["last"].items():
            print(f"  {key} = {value:.17g}")
    return 0


def _dragfree(args: argparse.Namespace) -> int:
    from ..runs.loop import format_report, load_dragfree, run_dragfree, run_dragfree_fmu

    cfg = load_dragfree(args.config)
    if args.duration is not None:
        cfg.duration = args.duration
    show = progress_enabled() and not args.quiet
    with progress_bar(int(round(cfg.duration)), desc="dragfree", unit="s", enabled=show) as bar:
        if args.fmu:
            s = run_dragfree_fmu(cfg, engine=args.engine, output=args.output, on_progress=checked(bar.update))
        else:
            s = run_dragfree(cfg, output=args.output, on_progress=checked(bar.update))
    if not args.json:
        print(format_report(s))
        print(f"plots in {args.output}")
    print(json.dumps(s, default=_json_default))
    return 0


def _load_or_paper(path: Path | None) -> Any:
    """The scenario at ``path``; by default :data:`PAPER_SCENARIO`, or the built-in paper
    configuration where that file is not installed."""
    from models.scenario import load_scenario, scenario_from_dict

    if path is not None:
        return load_scenario(path)
    if PAPER_SCENARIO.is_file():
        log.info("scenario: %s", PAPER_SCENARIO)
        return load_scenario(PAPER_SCENARIO)
    log.info("scenario: built-in paper configuration (%s not found)", PAPER_SCENARIO)
    return scenario_from_dict({})


def _table(report: dict[str, dict[str, Any]]) -> str:
    """The systematics report as an aligned text table."""
    rows = [("name", "value", "unit", "description")]
    rows += [
        (name, f"{entry['value']:.3g}", entry["unit"], entry["description"])
        for name, entry in report.items()
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    return "\n".join(
        f"{name:<{widths[0]}}  {value:>{widths[1]}}  {unit:<{widths[2]}}  {description}".rstrip()
        for name, value, unit, description in rows
    )


def _systematics(args: argparse.Namespace) -> int:
    from models.systematics import systematics_report

    report = systematics_report(_load_or_paper(args.scenario))
    print(json.dumps(report, default=_json_default) if args.json else _table(report))
    return 0


def _budget(args: argparse.Namespace) -> int:
    from ..runs.error_budget import format_budget, load_budget, run_budget

    scenario, inputs = load_budget(args.file)
    s = run_budget(scenario, inputs, output=args.output)
    if args.json:
        print(json.dumps(s, default=_json_default))
    else:
        print(format_budget(s))
        print(f"plot: {s['plot']}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from models.scenario import load_scenario, scenario_to_toml

    from ..runs.sweep import SweepSpec, parse_vary, run_sweep, sweep_points

    vary: dict[str, list[Any]] = {}
    for item in args.vary:
        key, values = parse_vary(item)
        if key in vary:
            raise ValueError(f"--vary {key}: given twice")
        vary[key] = values
    spec = SweepSpec(scenario_to_toml(load_scenario(args.scenario)), vary, args.seeds, tuple(args.methods),
                     args.duration)
    total = len(sweep_points(spec))
    show = progress_enabled() and not args.quiet
    with progress_bar(total, desc="sweep", unit="point", enabled=show) as bar:
        s = run_sweep(spec, args.output, scheduler=args.scheduler, workers=args.workers,
                      on_point=lambda _: checked(bar.update)(1))
    rows = s.pop("rows")
    if args.json:
        print(json.dumps(s, default=_json_default))
    else:
        print(f"{s['points']} points ({s['skipped']} finished before, {s['run']} run on the {s['where']}) "
              f"in {s['wall_time_s']:.1f} s; {len(rows)} rows")
        print(f"table: {s['csv']}, {s['hdf5']}; plot: {s['plot']}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from mgrs_fmu.runs.bench import bench_estimate, bench_fmu, bench_plant

    if args.target == "plant":
        result = bench_plant()
    elif args.target == "fmu":
        result = bench_fmu()
    else:
        result = bench_estimate(method=args.method)
    print(json.dumps(result, default=_json_default))
    return 0


# ----------------------------------------------------------------------------- main
def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror and error.filename is not None:
        message = f"{error.filename}: {error.strerror}"
    else:
        message = str(error) or type(error).__name__
    return "; ".join(line.strip() for line in message.splitlines() if line.strip())


@contextlib.contextmanager
def _logging(verbose: int, quiet: bool) -> Iterator[None]:
    """Log the project's loggers to stderr at the level ``-q``/``-v`` ask for, then put
    them back as they were (``main`` may run many times in one process)."""
    level = logging.ERROR if quiet else max(logging.DEBUG, logging.WARNING - 10 * verbose)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("mgrs: %(levelname)s: %(message)s"))
    loggers = [logging.getLogger(name) for name in _LOGGERS]
    previous = [logger.level for logger in loggers]
    for logger in loggers:
        logger.addHandler(handler)
        logger.setLevel(level)
    try:
        yield
    finally:
        for logger, old_level in zip(loggers, previous):
            logger.removeHandler(handler)
            logger.setLevel(old_level)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``mgrs`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0 success, 2 user error, 130 interrupted.
    """
    try:
        args = _parser().parse_args(argv)
    except _UsageError as error:
        print(f"mgrs: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as stop:  # --help, --version
        return stop.code if isinstance(stop.code, int) else 0
    args.quiet = getattr(args, "quiet", False)
    with _logging(getattr(args, "verbose", 0), args.quiet):
        try:
            with signals_interrupt():
                status = args.run(args)
                raise_if_signalled()  # a signal whose KeyboardInterrupt was lost on the way
            return status
        except KeyboardInterrupt:
            print("mgrs: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except (ValueError, OSError, FmuError) as error:
            log.debug("traceback of the error below", exc_info=True)
            print(f"mgrs: error: {_one_line(error)}", file=sys.stderr)
            return EXIT_USAGE

if __name__ == "__main__":
    sys.exit(main())
