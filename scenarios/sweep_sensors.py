"""Sensor-count sweep: K = 6, 12, 18 × seeds, on a local pool and on a Dask LocalCluster (``mgrs sweep``).

    python scenarios/sweep_sensors.py [--seeds 10] [--duration 100] [--output out/sweep_sensors]
                                      [--where pool|cluster|both]

Runs :func:`mgrs_fmu.runs.sweep.run_sweep` over ``scenarios/sweep_sensors.toml`` (the paper's
plant with K sensors in opposing pairs) for K ∈ {6, 12, 18}: both estimators at every
point; the table (``results.csv``, ``results.h5``) and ``summary.png`` (spin-frequency
error over the Cramér–Rao bound and MC floor ratio against K) under OUTPUT/pool and/or
OUTPUT/cluster (a ``distributed.LocalCluster`` of two single-threaded worker processes);
with ``both`` it says whether the two tables are identical. Finished points are kept: a
re-run skips them. Prints per K and estimator the RMS bound ratio and the mean floor
ratio; JSON last.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS  # noqa: E402
from mgrs_fmu.runs.sweep import SweepSpec, run_sweep  # noqa: E402
from models.scenario_toml import load_scenario, scenario_to_toml  # noqa: E402

CONFIG = ROOT / "scenarios" / "sweep_sensors.toml"


def _summary(rows: list[dict]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for k in sorted({r["sensors.count"] for r in rows}):
        for m in METHODS:
            sel = [r for r in rows if r["sensors.count"] == k and r["estimator"] == m]
            if sel:
                crlb = [r["crlb_ratio"] for r in sel]
                floor = [r["mc_floor_ratio_max"] for r in sel if math.isfinite(r["mc_floor_ratio_max"])]
                out[f"K={k} {m}"] = {"crlb_ratio_rms": math.sqrt(sum(c * c for c in crlb) / len(crlb)),
                                     "mc_floor_ratio_mean": sum(floor) / len(floor) if floor else math.nan,
                                     "seeds": len(sel)}
    return out


def run(*, seeds: int = 10, duration: float = 100.0, output: str | Path = "out/sweep_sensors", where: str = "both",
        counts: tuple[int, ...] = (6, 12, 18), config: str | Path = CONFIG, show: bool = False) -> dict:
    spec = SweepSpec(scenario_to_toml(load_scenario(config)), {"sensors.count": list(counts)}, seeds, METHODS,
                     duration)
    out = Path(output)
    result: dict = {}
    if where in ("pool", "both"):
        result["pool"] = run_sweep(spec, out / "pool")
    if where in ("cluster", "both"):
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            result["cluster"] = run_sweep(spec, out / "cluster", scheduler=cluster.scheduler_address)
    if where == "both":
        result["same_table"] = (out / "pool" / "results.csv").read_text() == (out / "cluster" / "results.csv").read_text()
    first = result.get("pool") or result.get("cluster")
    result["summary"] = _summary(first["rows"])
    for part in ("pool", "cluster"):
        if part in result:
            result[part] = {k: v for k, v in result[part].items() if k != "rows"}
    if show:
        for name, s in result["summary"].items():
            print(f"{name:10s} spin error / CRLB (RMS over {s['seeds']} seeds) {s['crlb_ratio_rms']:8.3g}   "
                  f"MC floor ratio {s['mc_floor_ratio_mean']:.3g}")
        for part in ("pool", "cluster"):
            if part in result:
                r = result[part]
                print(f"{part}: {r['points']} points, {r['run']} run ({r['skipped']} finished before) in "
                      f"{r['wall_time_s']:.0f} s on the {r['where']}; plot {r['plot']}")
        if "same_table" in result:
            print(f"tables identical: {result['same_table']}")
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--duration", type=float, default=100.0)
    parser.add_argument("--output", default="out/sweep_sensors")
    parser.add_argument("--where", choices=["pool", "cluster", "both"], default="both")
    args = parser.parse_args(argv)
    result = run(seeds=args.seeds, duration=args.duration, output=args.output, where=args.where, show=True)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
