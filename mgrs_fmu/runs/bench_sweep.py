"""How a sweep scales with its workers (``mgrs bench sweep``): points per second on 1 and on
``workers`` worker processes, on the local process pool and on a Dask ``LocalCluster``.

The sweep is ``scenarios/sweep_sensors.toml`` (the paper's plant, l_max = 1000, K = 12,
both estimators) over ``points`` noise seeds, each simulated for ``duration``; every run
starts from an empty directory, so every point runs. A run's rate is its points over the
wall time of the whole :func:`mgrs_fmu.runs.sweep.run_sweep` call: worker start-up, the
libraries loaded in each worker, the points, and the table and plot written at the end (the
Dask cluster's own start-up is not in it: a cluster outlives a sweep).

The floor. The w-worker run does the same points as the 1-worker run, with the same results
(its table is compared bit for bit, ``tables_identical``; ``tables_differing`` says where a
run's is not), so the same work. The 1-worker run does that work back to back on one core,
with nothing idle but the start-up and the final table, and w workers have w cores: they
cannot do better than w times its rate unless a point runs faster beside another one, which
on a shared memory system it does not (it can only slow down: caches, memory bandwidth,
clock). So ``w × rate_1`` is the ideal, and ``*_floor_ratio = w × rate_1 / rate_w``
(= w / speedup) is how far a run is above the floor, 1 at it; a speedup of 1.8 on 2 workers
is a floor ratio of 1.11. What the rest is made of:

- ``*_point_slowdown``: the points' summed wall time on w workers over that on one (1 if a
  point runs as fast beside another one; above 1 from contention, or another program on
  the machine — hence the load averages, ``load_average``);
- ``*_idle_fraction``: the share of ``w × compute_time`` the workers were not running a
  point (start-up, library loading, hand-out, the last points' tail);
- what is left is the serial part of the parent (the table and the plot at the end).

Each worker's peak resident memory [MB] (``getrusage``'s ``ru_maxrss`` in the worker
after each point) is given per worker of the w-worker runs and as its maximum.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from estimators import METHODS

__all__ = ["bench_sweep", "table_difference"]

CONFIG = Path(__file__).resolve().parents[2] / "scenarios" / "sweep_sensors.toml"
BACKENDS = ("pool", "dask")


def _run(spec: Any, backend: str, workers: int, output: Path) -> dict[str, Any]:
    """One sweep of ``spec`` on ``workers`` workers of ``backend``; its summary and timings."""
    from .sweep import run_sweep

    load_before = os.getloadavg()
    cluster_start = None
    if backend == "pool":
        summary = run_sweep(spec, output, workers=workers)
    else:
        from distributed import LocalCluster

        start = time.perf_counter()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            cluster_start = time.perf_counter() - start
            summary = run_sweep(spec, output, scheduler=cluster.scheduler_address)
    busy = sum(w["busy_s"] for w in summary["workers"].values())
    return {"rate_per_s": summary["points_per_second"], "wall_time_s": summary["wall_time_s"],
            "compute_time_s": summary["compute_time_s"], "busy_s": busy,
            "idle_fraction": 1 - busy / (workers * summary["compute_time_s"]),
            "worker_peak_rss_mb": {name: w["peak_rss_mb"] for name, w in summary["workers"].items()},
            "cluster_start_s": cluster_start, "load_average": [load_before[0], os.getloadavg()[0]],
            "table": (output / "results.csv").read_bytes()}


def _checked(points: int, duration: float, workers: int, backends: tuple[str, ...]) -> tuple[int, float, int]:
    """The arguments of :func:`bench_sweep` checked: ``points``, ``duration``, ``workers``."""
    from models.validation import choice, in_range, integer

    workers = integer("workers", workers, minimum=2)
    points = integer("points", points, minimum=workers)
    duration = in_range("duration", duration, 25.0, float("inf"), "s", high_open=True)
    if isinstance(backends, str) or not backends:
        raise ValueError(f"backends: expected a non-empty tuple of {BACKENDS}, got {backends!r}")
    for b in backends:
        choice("backends", b, BACKENDS)
    return points, duration, workers


def _backend_figures(b: str, one: dict[str, Any], many: dict[str, Any], workers: int) -> dict[str, Any]:
    """The ``b_…`` figures of :func:`bench_sweep` from the runs on 1 and ``workers`` workers."""
    speedup = many["rate_per_s"] / one["rate_per_s"]
    out = {f"{b}_rate_1_per_s": one["rate_per_s"], f"{b}_rate_w_per_s": many["rate_per_s"],
           f"{b}_speedup": speedup, f"{b}_floor_ratio": workers / speedup,
           f"{b}_point_slowdown": many["busy_s"] / one["busy_s"],
           f"{b}_idle_fraction": many["idle_fraction"],
           f"{b}_wall_time_s": [one["wall_time_s"], many["wall_time_s"]],
           f"{b}_load_average": [one["load_average"], many["load_average"]],
           f"{b}_worker_peak_rss_mb": many["worker_peak_rss_mb"]}
    if b == "dask":
        out["dask_cluster_start_s"] = [one["cluster_start_s"], many["cluster_start_s"]]
    return out


def bench_sweep(*, points: int = 24, duration: float = 25.0, workers: int = 2,
                backends: tuple[str, ...] = BACKENDS, methods: tuple[str, ...] = METHODS) -> dict[str, Any]:
    """Rates of the same sweep on 1 and ``workers`` workers, per back end (see the module notes).

    Parameters
    ----------
    points : int
        Points of the sweep (noise seeds), >= ``workers``; more points make the fixed
        start-up and end costs and the tail a smaller share of a run (at 24, about 5 % on
        2 workers) [1].
    duration : float
        Simulated time per point [s], >= 25 (a point then takes a few seconds).
    workers : int
        Workers of the parallel runs, >= 2; the machine should have as many free cores.
    backends : tuple of str
        ``pool`` (the local process pool) and/or ``dask`` (a ``distributed.LocalCluster`` of
        single-threaded worker processes).
    methods : tuple of str
        Estimators scored at each point (``ls``, ``kf``).

    Returns
    -------
    dict
        Per back end ``b``: ``b_rate_1_per_s`` and ``b_rate_w_per_s`` (points per second on 1
        and ``workers`` workers) [1/s], ``b_speedup`` (their ratio) [1], ``b_floor_ratio``
        (``workers × rate_1 / rate_w``, 1 = perfect scaling) [1], ``b_point_slowdown`` [1],
        ``b_idle_fraction`` (of the parallel run) [1], ``b_wall_time_s`` (of the 1- and
        w-worker runs) [s], ``b_load_average`` (the 1-minute load before and after each
        run) [1], ``b_worker_peak_rss_mb`` (per worker of the parallel run) [MB];
        ``dask_cluster_start_s`` [s]; ``worker_peak_rss_mb`` (the largest of all) [MB];
        ``tables_identical`` (every run's table equal to the first's, byte for byte),
        ``tables_differing`` (per run ``b_1`` or ``b_w`` whose table is not, where it
        differs: :func:`table_difference`; empty when they all are); and
        ``points``, ``duration``, ``workers``, ``methods``, ``cpu_count``.
    """
    from models.scenario_toml import load_scenario, scenario_to_toml

    from .sweep import SweepSpec

    points, duration, workers = _checked(points, duration, workers, backends)
    spec = SweepSpec(scenario_to_toml(load_scenario(CONFIG)), {"sensors.count": [12]}, points, tuple(methods),
                     duration)
    out: dict[str, Any] = {"points": points, "duration": duration, "workers": workers, "methods": list(methods),
                           "cpu_count": os.cpu_count()}
    tables, names = [], []
    with tempfile.TemporaryDirectory(prefix="mgrs_bench_sweep_") as tmp:
        for b in backends:
            one = _run(spec, b, 1, Path(tmp) / f"{b}_1")
            many = _run(spec, b, workers, Path(tmp) / f"{b}_{workers}")
            tables += [one.pop("table"), many.pop("table")]
            names += [f"{b}_1", f"{b}_{workers}"]
            out.update(_backend_figures(b, one, many, workers))
    out["worker_peak_rss_mb"] = max(v for b in backends for v in out[f"{b}_worker_peak_rss_mb"].values())
    out["tables_differing"] = {name: table_difference(tables[0], t) for name, t in zip(names[1:], tables[1:])
                               if t != tables[0]}
    out["tables_identical"] = not out["tables_differing"]
    return out


def table_difference(first: bytes, other: bytes) -> dict[str, Any]:
    """Where the sweep table ``other`` differs from ``first`` (both ``results.csv``'s bytes).

    Returns ``rows`` (how many rows differ, or are in one table only), ``columns`` (the
    columns with a difference) and ``largest_relative_difference`` (|a − b| / max(|a|, |b|)
    over the differing numbers; NaN where only one is NaN, or the rows do not pair up).
    """
    import csv
    import io
    import math

    a, b = (list(csv.reader(io.StringIO(t.decode()))) for t in (first, other))
    header = a[0] if a else []
    rows = abs(len(a) - len(b))
    columns: set[str] = set()
    largest = 0.0 if len(a) == len(b) else math.nan
    for ra, rb in zip(a[1:], b[1:]):
        diff = [i for i, (x, y) in enumerate(zip(ra, rb)) if x != y]
        if not diff and len(ra) == len(rb):
            continue
        rows += 1
        columns.update(header[i] if i < len(header) else str(i) for i in diff)
        for i in diff:
            try:
                x, y = float(ra[i]), float(rb[i])
            except ValueError:
                x = y = math.nan
            if math.isnan(x) or math.isnan(y):
                largest = math.nan  # and stays: max(nan, r) is nan
            else:
                largest = max(largest, abs(x - y) / (max(abs(x), abs(y)) or 1.0))
    return {"rows": rows, "columns": sorted(columns), "largest_relative_difference": largest}
