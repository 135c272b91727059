"""What each ``mgrs`` command does with its parsed arguments: call the library function of
:mod:`mgrs_fmu.runs` (or of :mod:`mgrs_fmu.fmi`, :mod:`models`), show a progress bar, print.

Every handler takes the ``argparse.Namespace`` of :func:`mgrs_fmu.cli.parser.build_parser`
and returns the exit status. Heavy modules are imported inside the handler that needs
them. Before anything is written, :func:`_refuse_overwrite` refuses an output that is one of
the command's input files (the same file through a symlink, ``./``, ``..`` or a hard link
included), so a slip such as ``mgrs estimate X.h5 -o X.h5`` loses nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .interrupts import checked
from .progress import progress_bar, progress_enabled

__all__ = ["bench", "budget", "compare", "cosim", "dragfree", "estimate", "fmu_build", "fmu_check", "simulate",
           "sweep", "systematics"]

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- helpers
def _json_default(value: Any) -> Any:
    """JSON for numpy values and paths (``json.dumps(..., default=_json_default)``)."""
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def _print_json(value: Any) -> None:
    print(json.dumps(value, default=_json_default))


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file: equal once symlinks, ``.`` and ``..`` are
    resolved, or (both existing) the same inode."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _refuse_overwrite(option: str, outputs: Iterable[Path | None], inputs: Mapping[str, Path | None]) -> None:
    """Raise an InputValueError naming ``option`` if one of ``outputs`` is one of ``inputs``
    (a label such as ``DATA.h5`` to the path given)."""
    from models.validation import InputValueError

    for out in outputs:
        if out is None:
            continue
        for label, given in inputs.items():
            if given is not None and _same_file(Path(out), Path(given)):
                raise InputValueError(option, f"a file other than the input {label} ({given})",
                                      f"{out}, the same file")


@contextlib.contextmanager
def _named_as_options(options: Mapping[str, str | None]):
    """A ValueError raised inside about a field of ``options`` (field → the option that
    gave it, None when none did) names the option instead of the field."""
    try:
        yield
    except ValueError as error:
        text = str(error)
        for field, option in options.items():
            if option is not None and text.startswith(f"{field}:"):
                raise ValueError(option + text[len(field):]) from None
        raise


def _with_simulation(scenario: Any, **overrides: Any) -> Any:
    """``scenario`` with ``simulation.<key>`` replaced for each override not None."""
    overrides = {key: value for key, value in overrides.items() if value is not None}
    return scenario.replace("simulation", **overrides) if overrides else scenario


def _bar(total: int, desc: str, unit: str, args: argparse.Namespace):
    return progress_bar(total, desc=desc, unit=unit, enabled=progress_enabled() and not args.quiet)


def _flat(value: Any, prefix: str = "") -> Iterable[tuple[str, Any]]:
    """``(dotted key, value)`` of the leaves of nested dicts."""
    if isinstance(value, Mapping):
        for key, item in value.items():
            yield from _flat(item, f"{prefix}{key}." if prefix or key else "")
    else:
        yield prefix.rstrip("."), value


def _figures(result: Mapping[str, Any]) -> str:
    """A dict of figures as aligned ``key  value`` lines (nested keys dotted)."""
    rows = [(key, f"{value:.4g}" if isinstance(value, float) else str(value)) for key, value in _flat(result)]
    width = max((len(key) for key, _ in rows), default=0)
    return "\n".join(f"{key:<{width}}  {text}" for key, text in rows)


# ----------------------------------------------------------------------------- commands
def simulate(args: argparse.Namespace) -> int:
    from models.scenario_toml import load_scenario

    from ..runs.simulate import simulate_to_file

    _refuse_overwrite("--output", [args.output], {"SCENARIO.toml": args.scenario})
    scenario = _with_simulation(load_scenario(args.scenario), duration=args.duration, seed=args.seed)
    total = round(scenario.simulation.duration * scenario.sensors.sample_rate)
    with _bar(total, "simulate", "sample", args) as bar:
        summary = simulate_to_file(scenario, args.output, on_progress=checked(bar.update))
    if args.json:
        _print_json(summary.to_dict())
    else:
        print(
            f"wrote {summary.output}\n"
            f"  samples     {summary.samples} x {summary.sensors} sensors at {summary.sample_rate:g} Hz\n"
            f"  duration    {summary.duration:g} s simulated, seed {summary.seed}\n"
            f"  wall time   {summary.wall_time:.3g} s ({summary.setup_time:.3g} s setup), "
            f"{summary.real_time_factor:.3g}x real time"
        )
    return 0


def estimate(args: argparse.Namespace) -> int:
    from ..io import read_sensor_data
    from ..runs.estimate import estimate_file

    _refuse_overwrite("--output", [args.output], {"DATA.h5": args.data})
    meta = read_sensor_data(args.data, load=False)
    given = {"block_duration": None if args.block_duration is None else "--block-duration",
             "output_rate": None if args.rate is None else "--rate"}
    with _named_as_options(given), _bar(meta.n_samples, "estimate", "sample", args) as bar:
        summary = estimate_file(args.data, args.output, method=args.method, block_duration=args.block_duration,
                                output_rate=args.rate, on_progress=checked(bar.update), polhode=args.polhode,
                                attitude=args.attitude)
    if args.json:
        _print_json(summary)
    else:
        print(
            f"wrote {summary['output']}\n"
            f"  method      {summary['method']}, {summary['batches']} estimates\n"
            f"  duration    {summary['duration']:g} s of data, delay {summary['delay_applied']:.3g} s applied\n"
            f"  wall time   {summary['wall_time']:.3g} s, {summary['real_time_factor']:.3g}x real time"
        )
    return 0


def compare(args: argparse.Namespace) -> int:
    from ..io import read_sensor_data
    from ..runs.compare import compare_file

    written = [args.output / f"estimate_{method}.h5" for method in args.methods]
    written += [args.output / "spin_convergence.png", args.output / "mc_asd.png"]
    _refuse_overwrite("--output", written, {"DATA.h5": args.data})
    total = read_sensor_data(args.data, load=False).n_samples * len(args.methods)
    with _bar(total, "compare", "sample", args) as bar:
        results = compare_file(args.data, methods=args.methods, output_dir=args.output,
                               on_progress=checked(bar.update), polhode=args.polhode,
                               attitude=args.attitude)
    if args.json:
        _print_json(results)
    else:
        from ..runs.compare import format_table

        print(format_table(results))
        print(f"plots and estimate files in {args.output}")
    return 0


def fmu_build(args: argparse.Namespace) -> int:
    from models.validation import InputValueError

    from ..fmi.export import builder

    inputs = {"--scenario": args.scenario, "--dragfree": args.dragfree, "--controller": args.controller}
    _refuse_overwrite("--output", [args.output], inputs)
    version = args.fmi_version
    runtime = {"self_contained": not args.linked}
    if args.kind == "spacecraft":
        if args.dragfree is not None:
            from ..runs.loop import load_dragfree

            cfg = load_dragfree(args.dragfree)
            path = builder.build_spacecraft_fmu(args.output, cfg.spacecraft,
                                                sample_rate=cfg.scenario.sensors.sample_rate,
                                                seed=cfg.scenario.simulation.seed + 1000, fmi_version=version, **runtime)
        else:
            path = builder.build_spacecraft_fmu(args.output, seed=1000, fmi_version=version, **runtime)
    elif args.kind == "plant":
        path = builder.build_plant_fmu(args.output, args.scenario, fmi_version=version, **runtime)
    elif args.kind == "estimator":
        path = builder.build_estimator_fmu(args.output, args.scenario, method=args.method, fmi_version=version,
                                           attitude=args.attitude, **runtime)
    elif (args.controller is None) == (args.dragfree is None):
        given = "both" if args.controller is not None else "neither"
        raise InputValueError("--controller/--dragfree", "one of them for 'fmu build controller'", given)
    elif args.dragfree is not None:
        from ..runs.loop import load_dragfree, loop_controller

        path = builder.build_controller_fmu(args.output, loop_controller(load_dragfree(args.dragfree)),
                                            hold_without_new_input=True, fmi_version=version, **runtime)
    else:
        path = builder.build_controller_fmu(args.output, args.controller, fmi_version=version, **runtime)
    info = builder.fmu_runtime(path)
    size = path.stat().st_size
    if args.json:
        _print_json({"kind": args.kind, "fmi_version": version, "output": path, "bytes": size, **info})
    elif info["runtime"] == "self-contained":
        print(f"wrote {path} ({size / 1e6:.1f} MB, self-contained: Python {info['python']}, needs glibc >= "
              f"{info['glibc']})")
    else:
        print(f"wrote {path} ({size / 1e3:.0f} kB, linked to the Python at {info['python_home']})")
    return 0


def fmu_check(args: argparse.Namespace) -> int:
    from ..fmi.host.check import check_fmu

    with _named_as_options({"duration": "--duration"}):
        problems, summary = check_fmu(args.fmu, duration=args.duration)
    if args.json:
        _print_json({"fmu": str(args.fmu), "problems": problems, "summary": summary, "valid": not problems})
        return 1 if problems else 0
    for problem in problems:
        print(f"problem: {problem}")
    print(summary)
    return 1 if problems else 0


def cosim(args: argparse.Namespace) -> int:
    from ..fmi.host.ssp import export_ssp
    from ..fmi.host.system import load_system, run_system, whole_steps
    from ..io import atomic_path

    _refuse_overwrite("--output", [args.output], {"SYSTEM.toml": args.system})
    _refuse_overwrite("--export-ssp", [args.export_ssp], {"SYSTEM.toml": args.system, "--output": args.output})
    system = load_system(args.system)
    if args.stop_time is not None:
        whole_steps(args.stop_time, system.step, "--stop-time")
        system.stop_time = args.stop_time
    if args.export_ssp is not None:
        export_ssp(system, args.export_ssp, self_contained=True)
    with _bar(round(system.stop_time / system.step), "cosim", "step", args) as bar:
        result = run_system(system, args.engine, on_progress=checked(bar.update))
    series = result.pop("series")
    if args.output is not None:
        if series is None:
            raise ValueError("--output: expected the python engine (libcosim runs return last values only)")
        import numpy as np

        names = ["time"] + [k for k in series if k != "time"]
        with atomic_path(args.output) as tmp:
            np.savetxt(tmp, np.column_stack([series[n] for n in names]), delimiter=",", header=",".join(names),
                       comments="", fmt="%.17g")
        result["output"] = str(args.output)
    if args.export_ssp is not None:
        result["ssp"] = str(args.export_ssp)
    if args.json:
        _print_json(result)
    else:
        print(f"{result['engine']}: {result['stop_time']:g} s at {result['step']:g} s steps in "
              f"{result['wall_time']:.3g} s ({result['real_time_factor']:.3g}x real time)")
        for key, value in result["last"].items():
            print(f"  {key} = {value:.17g}")
    return 0


def dragfree(args: argparse.Namespace) -> int:
    from ..runs.loop import check_duration, format_report, load_dragfree, run_dragfree
    from ..runs.loop_fmu import default_fmu_step, fmu_block_samples, run_dragfree_fmu

    plots = [args.output / name for name in ("bode.png", "residual_asd.png", "measurement_error_asd.png")]
    _refuse_overwrite("--output", plots, {"DRAGFREE.toml": args.config})
    if args.monte_carlo is not None and not args.robustness:
        raise ValueError("--monte-carlo: expected with --robustness")
    if args.seed is not None and args.monte_carlo is None:
        raise ValueError("--seed: expected with --robustness --monte-carlo")
    cfg = load_dragfree(args.config)
    if args.robustness:
        return _robustness(args, cfg)
    if args.duration is not None:
        cfg.duration = args.duration
    if args.fmu:
        fmu_step = args.fmu_step or default_fmu_step(args.engine)
        try:  # refused here, before any output, with the options' names
            fmu_block_samples(cfg, fmu_step, args.block_samples)
        except ValueError as error:
            text = str(error).replace("fmu_step", "--fmu-step").replace("block_samples", "--block-samples")
            raise ValueError(text) from None
    elif args.fmu_step is not None or args.block_samples is not None:
        raise ValueError("--fmu-step, --block-samples: expected with --fmu only")
    try:
        check_duration(cfg)
    except ValueError as error:
        raise ValueError(("--" if args.duration is not None else f"{args.config}: ") + str(error)) from None
    with _bar(round(cfg.duration), "dragfree", "s", args) as bar:
        if args.fmu:
            s = run_dragfree_fmu(cfg, engine=args.engine, output=args.output, on_progress=checked(bar.update),
                                 fmu_step=fmu_step, block_samples=args.block_samples)
        else:
            s = run_dragfree(cfg, output=args.output, on_progress=checked(bar.update))
    if not args.json:
        print(format_report(s))
        print(f"plots in {args.output}")
    _print_json(s)
    return 0


def _robustness(args: argparse.Namespace, cfg: Any) -> int:
    """``mgrs dragfree --robustness``: the margins over the box, no loop run."""
    from dataclasses import replace

    from ..runs.loop import check_duration
    from ..runs.loop_robustness import format_monte_carlo, format_robustness, run_monte_carlo, run_robustness

    if args.fmu or (args.duration is not None and args.monte_carlo is None):
        raise ValueError("--robustness: expected without --fmu, and without --duration unless with --monte-carlo "
                         "(the margins run no loop)")
    if args.monte_carlo is not None and args.duration is not None:
        try:
            check_duration(replace(cfg, duration=args.duration))
        except ValueError as error:
            raise ValueError(f"--{error}") from None
    _refuse_overwrite("--output", [args.output / "robustness.png"], {"DRAGFREE.toml": args.config})
    s = run_robustness(cfg, output=args.output)
    if args.monte_carlo is not None:
        seed = cfg.scenario.simulation.seed if args.seed is None else args.seed
        with _bar(args.monte_carlo, "monte carlo", "run", args) as bar:
            s["monte_carlo"] = run_monte_carlo(cfg, args.monte_carlo, seed=seed, duration=args.duration,
                                               on_run=lambda _: bar.update(1))
    if not args.json:
        print(format_robustness(s))
        if "monte_carlo" in s:
            print(format_monte_carlo(s["monte_carlo"]))
        print(f"plot in {args.output}")
    _print_json(s)
    return 0


def _load_or_paper(path: Path | None) -> Any:
    """The scenario at ``path``; by default ``PAPER_SCENARIO`` of :mod:`.parser` (tests
    set it), or the built-in paper configuration where that file is not installed."""
    from models.scenario import scenario_from_dict
    from models.scenario_toml import load_scenario

    from .parser import PAPER_SCENARIO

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
    rows += [(name, f"{entry['value']:.3g}", entry["unit"], entry["description"]) for name, entry in report.items()]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    return "\n".join(
        f"{name:<{widths[0]}}  {value:>{widths[1]}}  {unit:<{widths[2]}}  {description}".rstrip()
        for name, value, unit, description in rows
    )


def systematics(args: argparse.Namespace) -> int:
    from models.systematics import systematics_report

    report = systematics_report(_load_or_paper(args.scenario))
    if args.json:
        _print_json(report)
    else:
        print(_table(report))
    return 0


def budget(args: argparse.Namespace) -> int:
    from ..runs.budget_table import format_budget, load_budget, run_budget

    _refuse_overwrite("--output", [args.output / "error_budget.png"], {"FILE.toml": args.file})
    scenario, inputs = load_budget(args.file)
    s = run_budget(scenario, inputs, output=args.output)
    if args.json:
        _print_json(s)
    else:
        print(format_budget(s))
        print(f"plot: {s['plot']}")
    return 0


def sweep(args: argparse.Namespace) -> int:
    from models.scenario_toml import load_scenario, scenario_to_toml

    from ..runs.sweep import SweepSpec, parse_vary, run_sweep, sweep_points

    tables = [args.output / name for name in ("results.csv", "results.h5", "summary.png")]
    _refuse_overwrite("--output", tables, {"SCENARIO.toml": args.scenario})
    vary: dict[str, list[Any]] = {}
    for item in args.vary:
        key, values = parse_vary(item)
        if key in vary:
            raise ValueError(f"--vary {key}: expected each key once, got it twice")
        vary[key] = values
    with _named_as_options({"duration": "--duration", "scheduler": "--scheduler"}):
        spec = SweepSpec(scenario_to_toml(load_scenario(args.scenario)), vary, args.seeds, tuple(args.methods),
                         args.duration)
        with _bar(len(sweep_points(spec)), "sweep", "point", args) as bar:
            update = checked(bar.update)
            s = run_sweep(spec, args.output, scheduler=args.scheduler, workers=args.workers,
                          on_point=lambda _: update(1))
    rows = s.pop("rows")
    if args.json:
        _print_json(s)
    else:
        print(f"{s['points']} points ({s['skipped']} finished before, {s['run']} run on the {s['where']}) "
              f"in {s['wall_time_s']:.1f} s; {len(rows)} rows")
        print(f"table: {s['csv']}, {s['hdf5']}; plot: {s['plot']}")
    return 0


def bench(args: argparse.Namespace) -> int:
    from ..runs import bench

    if args.target == "plant":
        result = bench.bench_plant()
    elif args.target == "fmu":
        result = bench.bench_fmu(mode=args.mode)
    elif args.target == "loop":
        from ..runs.bench_loop import bench_loop

        result = bench_loop()
    elif args.target == "sweep":
        from ..runs.bench_sweep import bench_sweep

        result = bench_sweep()
    else:
        from ..runs.bench_estimators import bench_estimate

        result = bench_estimate(method=args.method)
    if args.json:
        _print_json(result)
    else:
        print(_figures(json.loads(json.dumps(result, default=_json_default))))
    return 0
