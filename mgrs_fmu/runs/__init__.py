"""What the ``mgrs`` commands do, as library functions: simulate to a file, estimate, compare,
sweep, the drag-free loop (``loop``; as four FMUs, ``loop_fmu``), the error budget
(``budget_table``) and the benchmarks.

The command line (:mod:`mgrs_fmu.cli`) parses arguments and prints; everything else is here.
Figures go through :mod:`.plots`; TOML files through :mod:`mgrs_fmu.io.tomlfiles`.

The public names below are imported from their module on first use (``from mgrs_fmu.runs
import simulate_to_file`` loads :mod:`.simulate` only), so that a light command does not
pay for the heavy ones.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "SimulationSummary": "simulate",
    "simulate_to_file": "simulate",
    "software_version": "simulate",
    "estimate_file": "estimate",
    "CHECKPOINTS": "compare",
    "compare_file": "compare",
    "format_table": "compare",
    "METRICS": "sweep",
    "SweepSpec": "sweep",
    "parse_vary": "sweep",
    "run_point": "sweep",
    "run_sweep": "sweep",
    "sweep_points": "sweep",
    "DragFreeConfig": "loop",
    "build_dragfree_system": "loop_fmu",
    "format_report": "loop",
    "load_dragfree": "loop",
    "loop_controller": "loop",
    "loop_design": "loop",
    "loop_estimator": "loop",
    "run_dragfree": "loop",
    "run_dragfree_fmu": "loop_fmu",
    "format_budget": "budget_table",
    "load_budget": "budget_table",
    "run_budget": "budget_table",
    "bench_estimate": "bench_estimators",
    "bench_fmu": "bench",
    "bench_plant": "bench",
    "save_figure": "plots",
}
"""Each public name and the module of this package that defines it."""

__all__ = [
    "CHECKPOINTS",
    "METRICS",
    "DragFreeConfig",
    "SimulationSummary",
    "SweepSpec",
    "bench_estimate",
    "bench_fmu",
    "bench_plant",
    "build_dragfree_system",
    "compare_file",
    "estimate_file",
    "format_budget",
    "format_report",
    "format_table",
    "load_budget",
    "load_dragfree",
    "loop_controller",
    "loop_design",
    "loop_estimator",
    "parse_vary",
    "run_budget",
    "run_dragfree",
    "run_dragfree_fmu",
    "run_point",
    "run_sweep",
    "save_figure",
    "simulate_to_file",
    "software_version",
    "sweep_points",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
