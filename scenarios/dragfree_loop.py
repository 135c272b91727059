"""The drag-free loop closed through an estimator, in Python or as four FMUs (``mgrs dragfree``).

    python scenarios/dragfree_loop.py [--duration 10000] [--config scenarios/dragfree.toml]
                                      [--output out/dragfree_loop] [--fmu [--engine libcosim]]

Runs ``scenarios/dragfree.toml`` (the paper's K = 12 plant; 480 kg spacecraft with solar
radiation pressure, thruster and TM acceleration noise and 30 µrad/√Hz attitude jitter;
Kalman filter with 0.1 s blocks at 10 Hz; controller with 0.1 Hz crossover designed for the
filter's latency) with :func:`mgrs_fmu.runs.loop.run_dragfree`, or with ``--fmu`` as a pure
co-simulation of the spacecraft, plant, estimator and controller FMUs
(:func:`mgrs_fmu.runs.loop_fmu.run_dragfree_fmu`, in the harness or in libcosim): prints the
margins, the residual p RMS and its ASD in 1–30 mHz, the measurement error p̂ − p against
the noise floor plus the attitude systematic of Eq. 16–18, the attitude ASD that keeps it
under 10 pm/√Hz, the thrust range; writes ``bode.png``, ``residual_asd.png`` and
``measurement_error_asd.png``; JSON last. ``--config scenarios/dragfree_ls.toml`` puts the
batch least-squares estimator in the loop at 1 Hz, ``scenarios/dragfree_dropouts.toml``
loses the filter's rows for 1, 10 and 60 s.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mgrs_fmu.runs.loop import format_report, load_dragfree, run_dragfree  # noqa: E402
from mgrs_fmu.runs.loop_fmu import run_dragfree_fmu  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

CONFIG = ROOT / "scenarios" / "dragfree.toml"


def _print_report(s) -> None:
    """Print the figures of :func:`run`."""
    print(format_report(s))


@reporting(_print_report)
def run(*, duration: float | None = None, config: str | Path = CONFIG, output: str | Path = "out/dragfree_loop",
        fmu: bool = False, engine: str = "python") -> dict[str, object]:
    cfg = load_dragfree(config)
    if duration is not None:
        cfg.duration = float(duration)
    if fmu:
        return run_dragfree_fmu(cfg, engine=engine, output=output)
    return run_dragfree(cfg, output=output)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float)
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument("--output", default="out/dragfree_loop")
    parser.add_argument("--fmu", action="store_true", help="run the loop as four FMUs")
    parser.add_argument("--engine", choices=["python", "libcosim"], default="python")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, config=args.config, output=args.output, fmu=args.fmu, engine=args.engine, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
