"""The MC error budget in the science band (paper Sec. V), ``mgrs budget``.

    python scenarios/error_budget.py [--config scenarios/error_budget.toml] [--output out/error_budget]

Tabulates, for the paper's K = 12 plant, the largest ASD over 0.1 mHz–1 Hz per axis of:
the sensor noise through S†; the attitude jitter through the zonal slope of Eq. 16–17 for
this shape and layout (and the paper's RSS form, Eq. 18); the angular rate (0.2 µrad/s, the
LISA annual rate, against the 0.6 µrad/s limit); a temperature gradient along the spin axis
(an A_10 change, read as p). Prints the table against 10 pm/√Hz and the 40 pm/√Hz
optical-path budget and writes ``error_budget.png``; JSON last.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mgrs_fmu.runs.budget_table import format_budget, load_budget, run_budget  # noqa: E402

CONFIG = ROOT / "scenarios" / "error_budget.toml"


def run(*, config: str | Path = CONFIG, output: str | Path = "out/error_budget", show: bool = False,
        **inputs) -> dict[str, object]:
    """The budget of ``config`` (budget fields overridden by ``inputs``); ``show`` prints it."""
    from dataclasses import replace

    scenario, budget = load_budget(config)
    if inputs:
        budget = replace(budget, **inputs)
    s = run_budget(scenario, budget, output=output)
    if show:
        print(format_budget(s))
    return s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument("--output", default="out/error_budget")
    args = parser.parse_args(argv)
    s = run(config=args.config, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
