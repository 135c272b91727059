"""The drag-free loop closed through the Kalman filter, in Python (``mgrs dragfree``).

    python scenarios/dragfree_loop.py [--duration 10000] [--config scenarios/dragfree.toml]
                                      [--output out/dragfree_loop]

Runs ``scenarios/dragfree.toml`` (the paper's K = 12 plant; 480 kg spacecraft with solar
radiation pressure, thruster and TM acceleration noise; Kalman filter with 0.1 s blocks at
10 Hz; controller with 0.1 Hz crossover designed for the filter's latency) with
:func:`mgrs_fmu.dragfree.run_dragfree`: prints the margins, the residual p RMS and its ASD
in 1–30 mHz, the measurement error p̂ − p, the thrust range; writes ``bode.png`` and
``residual_asd.png``; JSON last. Attitude jitter, the batch estimator in the loop and the
FMU version are not in this first version.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mgrs_fmu.dragfree import format_report, load_dragfree, run_dragfree  # noqa: E402

CONFIG = ROOT / "scenarios" / "dragfree.toml"


def run(*, duration: float | None = None, config: str | Path = CONFIG,
        output: str | Path = "out/dragfree_loop") -> dict[str, object]:
    cfg = load_dragfree(config)
    if duration is not None:
        cfg.duration = float(duration)
    return run_dragfree(cfg, output=output)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float)
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument("--output", default="out/dragfree_loop")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, config=args.config, output=args.output)
    print(format_report(s))
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
