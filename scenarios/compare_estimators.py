"""Batch least squares against the Kalman filter on a fresh simulation (``mgrs compare``).

    python scenarios/compare_estimators.py [--scenario scenarios/paper_six_sensors.toml]
                                           [--duration 120] [--seed N] [--methods ls,kf]
                                           [--output out/compare_estimators]

Simulates the scenario into ``OUTPUT/data.h5`` (the interchange format, with truth), runs
:func:`mgrs_fmu.runs.compare.compare_file` on it — the same as ``mgrs compare`` — and prints the
table: spin-frequency error at 5/20/100 s and its ratio to the Cramér–Rao bound, MC error
ASD over the floor per decade, NEES and real-time factor per method. Plots
``spin_convergence.png`` and ``mc_asd.png`` beside the data; the JSON object (one entry
per method) is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS  # noqa: E402
from mgrs_fmu.runs.compare import compare_file, format_table  # noqa: E402
from mgrs_fmu.runs.simulate import simulate_to_file  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper_six_sensors.toml"


def _print_report(results) -> None:
    """Print the figures of :func:`run`."""
    print(format_table(results))


@reporting(_print_report)
def run(*, scenario_path: str | Path = SCENARIO, duration: float = 120.0, seed: int | None = None,
        methods: tuple[str, ...] = METHODS, output: str | Path = "out/compare_estimators") -> dict:
    """Simulate, compare, return the per-method results."""
    scenario = load_scenario(scenario_path).replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    out_dir = Path(output)
    out_dir.mkdir(parents=True, exist_ok=True)
    data = simulate_to_file(scenario, out_dir / "data.h5")
    return compare_file(data, methods=methods, output_dir=out_dir)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIO))
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--output", default="out/compare_estimators")
    args = parser.parse_args(argv)
    results = run(scenario_path=args.scenario, duration=args.duration, seed=args.seed,
                  methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()), output=args.output, show=True)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
