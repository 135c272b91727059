"""The ``mgrs`` argument parser: commands, options and their value types, nothing else.

Building the parser imports no heavy module (numpy, scipy, h5py, matplotlib, fmpy, control
come in with the command that needs them), so ``mgrs --help`` answers at once. Each command
names its function in :mod:`mgrs_fmu.cli.handlers` by ``handler``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, Final, NoReturn

from estimators.choices import ATTITUDE_MODES, METHODS, POLHODE_MODES

__all__ = ["PAPER_SCENARIO", "UsageError", "build_parser"]

PAPER_SCENARIO: Final[Path] = Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"
"""Default scenario of ``mgrs systematics``; the built-in paper configuration stands in
where the file is not installed."""


class _Version(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the version and exit", **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        from ..runs.simulate import software_version

        print(software_version())
        parser.exit()


class UsageError(Exception):
    """Bad command-line arguments (argparse's own errors, turned into one line)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see '{self.prog} --help')")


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
    bad = [name for name in names if name not in METHODS]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated names from {', '.join(METHODS)}, got {text!r}")
    return list(dict.fromkeys(names))


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def _simulate(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs simulate``: run the plant over a scenario into a sensor-data file."""
    simulate = commands.add_parser(
        "simulate", parents=[common], help="run the plant and write a sensor-data file",
        description="Run the plant over a scenario and write a sensor-data file "
        "(the interchange format) with truth/; its attribute 'scenario' holds the scenario run, "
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
    simulate.set_defaults(handler="simulate")


def _systematics(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs systematics``: the systematic error budget of a scenario."""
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
    systematics.set_defaults(handler="systematics")


def _budget(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs budget``: the MC error budget in the science band."""
    budget = commands.add_parser(
        "budget", parents=[common], help="tabulate and plot the MC error budget in the science band",
        description="The Sec. V contributions to the MC measurement in 0.1 mHz-1 Hz (sensor noise "
        "through S†, attitude jitter through Eq. 16-18, the angular rate against the 0.6 urad/s limit, "
        "a temperature gradient changing A_10) against 10 pm/sqrt(Hz) and the 40 pm/sqrt(Hz) "
        "optical-path budget. FILE is a scenario or a budget file (mgrs_fmu/runs/budget_table.py).",
    )
    budget.add_argument("file", metavar="FILE.toml", type=Path)
    budget.add_argument("-o", "--output", type=Path, default=Path("out/budget"), metavar="DIR",
                        help="directory for error_budget.png (default out/budget)")
    budget.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    budget.set_defaults(handler="budget")


def _sweep(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs sweep``: Monte Carlo over seeds and scenario parameters."""
    sweep = commands.add_parser(
        "sweep", parents=[common], help="Monte Carlo over seeds and scenario parameters",
        description="Simulate the scenario at every combination of the --vary values and seed, score "
        "the estimators on each (spin-frequency error over the Cramer-Rao bound at 20 s, MC error ASD "
        "over the floor), and write RESULTS/results.csv, results.h5 and summary.png. Finished points "
        "are kept in RESULTS/points/: a re-run skips them (see mgrs_fmu/runs/sweep.py).",
    )
    sweep.add_argument("scenario", metavar="SCENARIO.toml", type=Path)
    sweep.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="a scenario key section.name (or 'estimator') and its values; repeat for a grid")
    sweep.add_argument("--seeds", type=_count, default=1, metavar="N", help="noise seeds per point (default 1)")
    sweep.add_argument("--duration", type=_positive_float, default=100.0, metavar="S",
                       help="simulated time per point (default 100 s; at least 25, and 75 for the batch "
                       "estimator's MC score)")
    sweep.add_argument("--methods", default="ls,kf", type=_methods, metavar="M[,M]",
                       help="estimators when 'estimator' is not varied (default ls,kf)")
    sweep.add_argument("-o", "--output", type=Path, required=True, metavar="RESULTS",
                       help="directory of the results (and of the finished points)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler instead of a local pool")
    sweep.add_argument("--workers", type=_count, metavar="N", help="local pool size (default: the number of cores)")
    sweep.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    sweep.set_defaults(handler="sweep")


def _estimate(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs estimate``: an estimator over a sensor-data file."""
    estimate = commands.add_parser(
        "estimate", parents=[common], help="estimate p and the spin frequency from a sensor-data file",
        description="Run an estimator over any sensor-data file (the interchange format) and write an "
        "estimate file. Method 'ls': the paper's batch least squares (Sec. VII); 'kf': the "
        "Kalman filter that tracks all spin harmonics (estimators/kalman.py).",
    )
    estimate.add_argument("data", metavar="DATA.h5", type=Path)
    estimate.add_argument("--method", default="ls", choices=METHODS, help="estimator (default: ls)")
    estimate.add_argument(
        "-o", "--output", required=True, type=Path, metavar="EST.h5",
        help="estimate file to write (replaced only when the run completes)",
    )
    estimate.add_argument("--block-duration", type=_positive_float, metavar="S",
                          help="batch (ls) or phase-measurement block (kf) length [s] (default 1)")
    estimate.add_argument("--rate", type=_positive_float, metavar="HZ",
                          help="output rate of method kf [Hz] (default 10; a divisor of the sample rate)")
    estimate.add_argument("--polhode", default="auto", choices=POLHODE_MODES,
                          help="undamped-polhode stage: decided from the data (auto, the default), on, or off")
    estimate.add_argument("--attitude", default="auto", choices=ATTITUDE_MODES,
                          help="attitude stage (the housing's tilt read from the spin harmonics and its systematic "
                               "taken out of p): decided from the data (auto, the default), on, or off; kf only")
    estimate.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    estimate.set_defaults(handler="estimate")


def _compare(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs compare``: the estimators over a data file with truth, scored."""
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
    compare.add_argument("--polhode", default="auto", choices=POLHODE_MODES,
                         help="undamped-polhode stage of both estimators (default: auto, decided from the data)")
    compare.add_argument("--attitude", default="auto", choices=ATTITUDE_MODES,
                         help="attitude stage of the Kalman filter (default: auto, decided from the data)")
    compare.add_argument("--json", action="store_true",
                         help="print the table as JSON: one object per method, keyed by its name")
    compare.set_defaults(handler="compare")


def _fmu(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs fmu build`` and ``mgrs fmu check``."""
    fmu = commands.add_parser(
        "fmu", parents=[common], help="build or check FMI 2.0 and 3.0 Co-Simulation FMUs",
        description="Build the project's FMUs (FMI 2.0 or 3.0 Co-Simulation, loadable by any FMI host "
        "with nothing set by hand) or check any FMU.",
    )
    fmu_commands = fmu.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    _fmu_build(fmu_commands, common)
    _fmu_check(fmu_commands, common)


def _fmu_build(fmu_commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs fmu build``: one of the project's FMUs."""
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
                           "seed 1000); for 'controller': the drag-free file whose loop the controller is "
                           "designed for, as 'mgrs dragfree' designs it")
    fmu_build.add_argument("--controller", type=Path, metavar="CONTROLLER.json",
                           help="for 'controller', instead of --dragfree: the discrete state space (keys a, b, "
                           "c, d, dt; inputs p_hat.x/y/z [m], outputs thrust.x/y/z [N])")
    fmu_build.add_argument("--method", choices=METHODS, default="kf",
                           help="start value of the estimator's method parameter (default kf)")
    fmu_build.add_argument("--attitude", choices=ATTITUDE_MODES, default="off",
                           help="estimator: the start value of its attitude stage (default: off; auto: on when "
                           "the data show a tilt), with the outputs attitude.x/y/z, attitude_std.x/y/z, "
                           "attitude_valid")
    fmu_build.add_argument("--fmi-version", type=int, choices=[2, 3], default=2, metavar="{2,3}",
                           help="FMI version of the FMU: 2 (2.0, the default) or 3 (3.0)")
    fmu_build.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                           help="directory (or .fmu path) to write")
    fmu_build.add_argument("--scenario", type=Path, metavar="SCENARIO.toml",
                           help=f"scenario baked into the FMU (default {PAPER_SCENARIO.name})")
    fmu_build.add_argument("--linked", action="store_true",
                           help="a small FMU that runs on this machine's Python and site-packages (for work "
                           "on the build machine); by default the FMU is self-contained: it carries the "
                           "Python runtime and the packages it imports and runs on a Linux x86-64 machine "
                           "with no Python installed")
    fmu_build.add_argument("--json", action="store_true",
                           help="print the path written, its size and runtime as one JSON line")
    fmu_build.set_defaults(handler="fmu_build")


def _fmu_check(fmu_commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs fmu check``: any FMU validated and run briefly."""
    fmu_check = fmu_commands.add_parser(
        "check", parents=[common], help="validate an FMU and run it briefly",
        description="Validate FILE.fmu with fmpy and simulate it for a short time; exit 1 on any "
        "problem, printing each.",
    )
    fmu_check.add_argument("fmu", metavar="FILE.fmu", type=Path)
    fmu_check.add_argument("--duration", type=_positive_float, metavar="S",
                           help="simulated time of the check [s], a whole number of the FMU's steps (default "
                                "0.1 s rounded up to whole steps)")
    fmu_check.add_argument("--json", action="store_true", help="print the result as one JSON line")
    fmu_check.set_defaults(handler="fmu_check")


def _cosim(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs cosim``: a system of FMUs described in TOML."""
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
                       help="also write the system as an SSP archive (SystemStructure.ssd and the FMUs, the "
                       "project's own self-contained: it runs where no Python is installed), which libcosim, "
                       "fmpy.ssp and OMSimulator run")
    cosim.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    cosim.set_defaults(handler="cosim")


def _dragfree(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs dragfree``: the drag-free loop closed through an estimator."""
    dragfree = commands.add_parser(
        "dragfree", parents=[common], help="close the drag-free loop through an estimator",
        description="Run the drag-free loop of DRAGFREE.toml (see mgrs_fmu/runs/loop.py): print the "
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
    dragfree.add_argument("--robustness", action="store_true",
                          help="instead of running the loop: its margins over the file's [robustness] box (mass, "
                          "stiffness, latency; a grid with its corners), the worst case and a Bode family "
                          "(DIR/robustness.png)")
    dragfree.add_argument("--monte-carlo", type=_count, metavar="N",
                          help="with --robustness: also close the loop for N plants drawn uniformly in the box "
                          "(the controller the nominal design; each run --duration S, default the file's) and "
                          "print the worst residual RMS and p_hat - p RMS")
    dragfree.add_argument("--seed", type=_seed, metavar="N",
                          help="with --monte-carlo: the seed of the plants drawn (default the file's seed)")
    dragfree.add_argument("--fmu", action="store_true", help="run the loop as a pure FMU co-simulation")
    dragfree.add_argument("--engine", choices=["python", "libcosim"], default="python",
                          help="with --fmu: the co-simulation engine (default python, the harness)")
    dragfree.add_argument("--fmu-step", choices=["block", "sample", "staged"],
                          help="with --fmu: 'block' (the harness's default) steps every FMU once per control period "
                          "(or --block-samples samples), handing the samples over as blocks; 'staged' (libcosim's "
                          "default) the same blocks, each block's period in four steps, one per FMU in the loop's "
                          "order, so that libcosim runs the library's loop; 'sample' one sample a step")
    dragfree.add_argument("--block-samples", type=_count, metavar="N",
                          help="with --fmu --fmu-step block or staged: samples a block, a divisor of the control "
                          "period's (default all of them)")
    dragfree.set_defaults(handler="dragfree")


def _bench(commands: Any, common: argparse.ArgumentParser) -> None:
    """``mgrs bench``: a component timed."""
    bench = commands.add_parser(
        "bench", parents=[common], help="time a component and print its real-time factors",
        description="Time a component on one core and print the figures (real-time factors, set-up "
        "times), as one JSON line with --json.",
    )
    bench.add_argument("target", choices=["plant", "estimate", "fmu", "loop", "sweep"],
                       help="plant, estimate (--method), fmu (the plant FMU at 1 ms), loop (60 s of the four-FMU "
                       "drag-free loop, harness and libcosim), sweep (1 and 2 workers, local pool and Dask)")
    bench.add_argument("--method", default="ls", choices=METHODS,
                       help="estimator timed by 'bench estimate' (default: ls)")
    bench.add_argument("--mode", default="linked", choices=["linked", "self-contained", "out-of-process"],
                       help="for 'bench fmu': linked FMUs (default), self-contained ones in process, or "
                       "self-contained ones served by their own Python in a child process")
    bench.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    bench.set_defaults(handler="bench")


def build_parser() -> argparse.ArgumentParser:
    """The ``mgrs`` parser: every command and option, with no heavy module imported."""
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
    parser.add_argument("--version", action=_Version)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (_simulate, _systematics, _budget, _sweep, _estimate, _compare, _fmu, _cosim, _dragfree, _bench):
        add(commands, common)
    return parser
