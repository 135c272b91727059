"""Monte Carlo sweeps over seeds and scenario parameters (``mgrs sweep``).

A sweep is the Cartesian product of the ``--vary KEY=V1,V2,…`` lists (KEY a scenario key
``section.name``, e.g. ``sensors.count``, ``spin.frequency``, ``testmass.shape_amplitude``,
or ``estimator`` with values ``ls``/``kf``) times ``seeds`` noise seeds (the scenario's
``simulation.seed`` + 0 … seeds − 1). Each point simulates the scenario for ``duration``
(:func:`mgrs_fmu.runs.simulate.simulate_to_file`) and scores the estimators on it
(:func:`mgrs_fmu.runs.compare.compare_file`): one table row per point and estimator with the
spin-frequency error and its ratio to the Cramér–Rao bound at 20 s, and the largest
per-decade ratio of the MC error ASD to the noise floor after 10 s (NaN when the estimator
has fewer than 64 rows after that: the batch estimator at 1 Hz needs 75 s).

Where the points run: a local process pool (default, ``workers`` processes), or a Dask
cluster when ``scheduler`` is given (``dask.distributed.Client(scheduler)``; the workers
must have this package installed).

Files under ``output``:

- ``points/<key>.json``: one per finished point, written atomically as soon as it is
  done (``key`` a hash of the scenario, the point's values and seed, the duration and the
  estimators), so an interrupted sweep loses no finished point and a re-run of the same
  sweep skips them;
- ``results.csv`` and ``results.h5`` (one dataset per column, root attribute ``sweep``
  with the sweep's description): the table of every finished point of this sweep, rows
  sorted by the varied values, seed and estimator; rebuilt atomically once, when the run
  ends (the parent process then does not compete with the workers for the cores);
- ``summary.png``: against the first varied key, the RMS over seeds of the spin-frequency
  error over the bound, and the mean (± standard deviation) MC floor ratio, per estimator.

Timing and the worker's identity are kept in the point files (``wall_time_s``,
``cpu_time_s``, ``worker``, ``worker_pid``, ``worker_peak_rss_mb``, ``worker_setup_s``), not
in the table, so the same sweep gives the same table wherever it ran and on any number of
workers.

Scaling: each worker computes with one thread (BLAS, OpenMP, Numba; the points are the
parallelism), loads its libraries once (the first point's ``worker_setup_s``), and the
points are handed out one at a time, the costliest first (estimators × sensors), so the
workers finish together rather than one waiting on a long last point.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import socket
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimators import METHODS

__all__ = ["METRICS", "SweepSpec", "parse_vary", "peak_rss_mb", "run_point", "run_sweep", "sweep_points"]

METRICS = ("spin_rel_error", "crlb_ratio", "mc_floor_ratio_max")
TABLE_COLUMNS_FIXED = ("seed", "estimator") + METRICS
ONE_THREAD_ENVIRON = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                      "NUMBA_NUM_THREADS": "1"}
"""Thread counts set in a local pool's worker processes before they load their libraries."""


def _value(text: str) -> Any:
    """A --vary value: a TOML scalar (integer, float, boolean) or else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_vary(text: str) -> tuple[str, list[Any]]:
    """``"sensors.count=6,12,18"`` → ``("sensors.count", [6, 12, 18])``."""
    if "=" not in text:
        raise ValueError(f"--vary: expected KEY=V1,V2,..., got {text!r}")
    key, values = text.split("=", 1)
    key = key.strip()
    items = [_value(v.strip()) for v in values.split(",") if v.strip()]
    if not items:
        raise ValueError(f"--vary {key}: expected at least one value, got none")
    if key != "estimator" and key.count(".") != 1:
        raise ValueError(f"--vary: expected a key section.name (e.g. sensors.count) or 'estimator', got {key!r}")
    if key == "estimator":
        bad = [v for v in items if v not in METHODS]
        if bad:
            raise ValueError(f"--vary estimator: expected {' or '.join(METHODS)}, got {bad[0]!r}")
    return key, items


@dataclass
class SweepSpec:
    """What to sweep (see the module notes); every point's scenario is checked on creation.

    Attributes
    ----------
    scenario_toml : str
        The base scenario, as TOML text (:func:`models.scenario_toml.scenario_to_toml`).
    vary : dict of str to list
        Each varied key (``section.name`` of the scenario, or ``estimator``) and its values;
        the sweep is their Cartesian product.
    seeds : int
        Noise seeds per point, >= 1: the scenario's ``simulation.seed`` + 0 … seeds − 1.
    methods : tuple of str
        Estimators scored at each point (``ls``, ``kf``) when ``estimator`` is not varied.
    duration : float
        Simulated time per point [s], >= 25 (the bound and the 20 s checkpoint need it).
    """

    scenario_toml: str
    vary: dict[str, list[Any]] = field(default_factory=dict)
    seeds: int = 1
    methods: tuple[str, ...] = METHODS
    duration: float = 100.0

    def __post_init__(self) -> None:
        from models.validation import choice, in_range, integer

        self.seeds = integer("seeds", self.seeds, minimum=1)
        self.duration = in_range("duration", self.duration, 25.0, math.inf, "s", high_open=True)
        for m in self.methods:
            choice("methods", m, METHODS)
        # every point's scenario must validate before anything runs
        for point in sweep_points(self):
            _scenario(self.scenario_toml, point["values"], point["seed"], self.duration)

    def description(self) -> dict[str, Any]:
        return {"vary": self.vary, "seeds": self.seeds, "methods": list(self.methods), "duration": self.duration,
                "scenario_sha256": hashlib.sha256(self.scenario_toml.encode()).hexdigest()}


def sweep_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The points of the sweep: ``values`` (key → value), ``seed`` and ``key`` (its hash)."""
    from models.scenario import scenario_from_dict

    base_seed = scenario_from_dict(tomllib.loads(spec.scenario_toml)).simulation.seed
    keys = list(spec.vary)
    out = []
    for combo in itertools.product(*(spec.vary[k] for k in keys)):
        values = dict(zip(keys, combo))
        for i in range(spec.seeds):
            seed = base_seed + i
            ident = json.dumps({"scenario": spec.scenario_toml, "values": values, "seed": seed,
                                "duration": spec.duration, "methods": _methods(spec, values)}, sort_keys=True)
            out.append({"values": values, "seed": seed, "key": hashlib.sha256(ident.encode()).hexdigest()[:20]})
    return out


def _methods(spec: SweepSpec, values: dict[str, Any]) -> list[str]:
    return [values["estimator"]] if "estimator" in values else list(spec.methods)


def _scenario(toml_text: str, values: dict[str, Any], seed: int, duration: float):
    from models.scenario import scenario_from_dict

    data = tomllib.loads(toml_text)
    for key, value in values.items():
        if key == "estimator":
            continue
        section, name = key.split(".")
        data.setdefault(section, {})[name] = value
    data.setdefault("simulation", {}).update(seed=int(seed), duration=float(duration))
    return scenario_from_dict(data)


_libraries_loaded = False


def _load_libraries() -> float:
    """Import what a point uses, once per process; returns the time it took [s], 0 after.

    Done before :func:`run_point` limits the thread pools, so that the limit reaches every
    BLAS and OpenMP library (scipy's OpenBLAS, FINUFFT's OpenMP and Numba, which speckit
    uses, are otherwise loaded during the first point, after the limit was set).
    """
    global _libraries_loaded
    if _libraries_loaded:
        return 0.0
    start = time.perf_counter()
    import finufft  # noqa: F401
    import h5py  # noqa: F401
    import scipy.linalg  # noqa: F401

    from estimators.spectra import load_speckit

    from . import compare, simulate  # noqa: F401

    load_speckit()
    _libraries_loaded = True
    return time.perf_counter() - start


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """BLAS, OpenMP and Numba limited to one thread in the calling thread, restored after."""
    from threadpoolctl import threadpool_limits

    numba = sys.modules.get("numba")
    saved = numba.get_num_threads() if numba is not None else None
    try:
        if numba is not None:
            numba.set_num_threads(1)
        with threadpool_limits(1):
            yield
    finally:
        if numba is not None:
            numba.set_num_threads(saved)


def _worker_id() -> str:
    """The Dask worker's address inside a Dask worker, else ``host:pid``."""
    if "distributed" in sys.modules:
        try:
            return sys.modules["distributed"].get_worker().address
        except ValueError:  # not in a Dask worker
            pass
    return f"{socket.gethostname()}:{os.getpid()}"


def peak_rss_mb() -> float:
    """The calling process's peak resident memory so far [MB] (``getrusage``'s ``ru_maxrss``)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10  # bytes on macOS, KiB elsewhere


def run_point(scenario_toml: str, values: dict[str, Any], seed: int, duration: float,
              methods: Sequence[str]) -> dict[str, Any]:
    """Simulate and score one point (runs in a worker process); returns its record.

    The record holds the table rows (``rows``) and, kept out of the table, the point's
    wall and CPU time [s] and the worker's identity, pid, peak resident memory after the
    point [MB] and library set-up time [s] (non-zero only for a process's first point).
    """
    setup = _load_libraries()
    from ._malloc import point_heap
    from .compare import compare_file
    from .simulate import simulate_to_file

    start, cpu_start = time.perf_counter(), time.process_time()
    scenario = _scenario(scenario_toml, values, seed, duration)
    checkpoint = 20.0
    with point_heap(), _one_thread(), tempfile.TemporaryDirectory(prefix="mgrs_sweep_") as tmp:
        data = simulate_to_file(scenario, Path(tmp) / "data.h5")
        scores = compare_file(data, methods=tuple(methods), output_dir=tmp, checkpoints=(checkpoint,), plots=False)
    rows = []
    for method in methods:
        s = scores[method]
        rows.append({**values, "seed": int(seed), "estimator": method,
                     "spin_rel_error": _num(s.get(f"spin_rel_error_{checkpoint:g}s")),
                     "crlb_ratio": _num(s.get(f"crlb_ratio_{checkpoint:g}s")),
                     "mc_floor_ratio_max": _num(s.get("asd_ratio_to_floor_max"))})
    return {"values": values, "seed": int(seed), "rows": rows, "checkpoint_s": checkpoint,
            "wall_time_s": time.perf_counter() - start, "cpu_time_s": time.process_time() - cpu_start,
            "worker": _worker_id(), "worker_pid": os.getpid(), "worker_peak_rss_mb": peak_rss_mb(),
            "worker_setup_s": setup}


def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and v is not None else math.nan


def _write_atomic(path: Path, text: str) -> None:
    from ..io import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(text)


def run_sweep(spec: SweepSpec, output: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              on_point: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run the points not yet finished under ``output``; rebuild the table and the plot.

    Parameters
    ----------
    spec : SweepSpec
        What to sweep.
    output : str or path-like
        The sweep's directory (created if missing); finished points there are skipped.
    scheduler : str, optional
        Address of a Dask scheduler to run the points on; default: a local process pool.
    workers : int, optional
        Worker processes of the local pool, >= 1 (default: the CPU count); ignored with
        ``scheduler``.
    on_point : callable, optional
        Called in this process with each point's record once its file is written; an
        exception from it stops the sweep (the points finished so far are kept).

    Returns
    -------
    dict
        ``points`` (total), ``run`` (now), ``skipped`` (finished before), ``where`` they ran,
        ``n_workers`` (pool processes, or the Dask workers' threads), ``wall_time_s`` (the
        whole call) [s], ``compute_time_s`` (from the first point handed out to the last one
        back) [s], ``points_per_second`` (``run`` over ``wall_time_s``) [1/s], ``workers``
        (per worker that ran a point now: ``pid``, ``points``, ``busy_s``, ``cpu_s``,
        ``setup_s`` [s], ``peak_rss_mb`` [MB]), ``worker_peak_rss_mb`` (the largest over the
        workers, None when none ran) [MB],
        ``rows`` (the table as a list of dicts) and the paths ``csv``, ``hdf5``, ``plot``.
    """
    from models.validation import integer

    start = time.perf_counter()
    if workers is not None:
        workers = integer("workers", workers, minimum=1)
    out_dir = Path(output)
    points_dir = out_dir / "points"
    created = [d for d in (out_dir, points_dir) if not d.exists()]  # removed if no scheduler answers
    points_dir.mkdir(parents=True, exist_ok=True)
    points = sweep_points(spec)
    todo = _costliest_first(spec, [p for p in points if not (points_dir / f"{p['key']}.json").is_file()])
    where = "local process pool"
    finished = _Collector(points_dir, len(todo), workers or os.cpu_count() or 1, on_point)
    args = [(spec.scenario_toml, p["values"], p["seed"], spec.duration, _methods(spec, p["values"])) for p in todo]
    compute_start = time.perf_counter()
    if todo and scheduler is not None:
        where = f"dask scheduler {scheduler}"
        compute_start = _run_on_dask(scheduler, args, todo, finished, created)
    elif todo:
        _run_on_pool(run_point, args, todo, finished.n_workers, finished)
    compute_time = time.perf_counter() - compute_start if todo else 0.0
    rows = _table(spec, points, points_dir)
    paths = _write_table(spec, rows, out_dir)
    plot = str(_plot(spec, rows, out_dir / "summary.png"))
    wall = time.perf_counter() - start
    return {"points": len(points), "run": len(todo), "skipped": len(points) - len(todo), "where": where,
            "n_workers": finished.n_workers, "wall_time_s": wall, "compute_time_s": compute_time,
            "points_per_second": len(todo) / wall, **_worker_figures(finished.records), "rows": rows, **paths,
            "plot": plot}


def _worker_figures(records: list[dict[str, Any]]) -> dict[str, Any]:
    """``workers`` (:func:`_per_worker`) and ``worker_peak_rss_mb``, the largest [MB] (None
    when no worker ran a point)."""
    per_worker = _per_worker(records)
    return {"workers": per_worker,
            "worker_peak_rss_mb": max((w["peak_rss_mb"] for w in per_worker.values()), default=None)}


class _Collector:
    """What becomes of each finished point: its file written at once (atomically), its record
    kept and handed to ``on_point``; when a worker falls idle (nothing left to hand out) the
    table's libraries are loaded on its core."""

    def __init__(self, points_dir: Path, n_todo: int, n_workers: int,
                 on_point: Callable[[dict[str, Any]], None] | None) -> None:
        self.points_dir, self.n_todo, self.n_workers, self.on_point = points_dir, n_todo, n_workers, on_point
        self.records: list[dict[str, Any]] = []

    def __call__(self, point: dict[str, Any], record: dict[str, Any]) -> None:
        record["key"] = point["key"]
        _write_atomic(self.points_dir / f"{point['key']}.json", json.dumps(record, sort_keys=True))
        self.records.append(record)
        if self.on_point is not None:
            self.on_point(record)
        if self.n_todo - len(self.records) == self.n_workers - 1:  # a worker fell idle: nothing is left to hand out
            _load_table_libraries()


def _run_on_dask(scheduler: str, args: list[tuple[Any, ...]], todo: list[dict[str, Any]], finished: _Collector,
                 created: list[Path]) -> float:
    """Run the points on the Dask scheduler at ``scheduler``, the costliest first; return
    when the computing started (``time.perf_counter``). ``finished.n_workers`` becomes the
    points that can run at once (the workers' threads). An address with no scheduler is a
    ValueError, before any point is handed out, and the directories ``created`` by this
    sweep (still empty) are removed."""
    from distributed import Client, as_completed

    try:
        client = Client(scheduler)
    except OSError as error:  # nothing there, or not a scheduler: before any point is handed out
        for d in reversed(created):  # the directories this call made, still empty
            d.rmdir()
        raise ValueError(f"scheduler: expected the address of a running Dask scheduler, got {scheduler!r} "
                         f"({error})") from None
    with client:
        finished.n_workers = sum(client.nthreads().values())  # the points that can run at once
        compute_start = time.perf_counter()
        # the costliest first: a higher priority runs earlier
        futures = {client.submit(run_point, *a, pure=False, priority=len(todo) - i): p
                   for i, (a, p) in enumerate(zip(args, todo))}
        for future in as_completed(futures):
            finished(futures[future], future.result())
    return compute_start


def _load_table_libraries() -> None:
    """Import what the table and the plot use (h5py, matplotlib with Agg), in this process.

    Called at the sweep's tail, when the first worker has nothing left to do: the import
    then takes the idle core's time instead of adding to the end of the run.
    """
    import h5py  # noqa: F401
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    from . import plots  # noqa: F401


def _costliest_first(spec: SweepSpec, todo: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The points in order of falling estimated cost (estimators × sensors; the sweep's
    order among equals), so that no long point is left to run alone at the end."""
    from models.plant import sensor_direction

    def cost(point: dict[str, Any]) -> int:
        scenario = _scenario(spec.scenario_toml, point["values"], point["seed"], spec.duration)
        return len(_methods(spec, point["values"])) * sensor_direction(scenario).shape[0]

    costs = [cost(p) for p in todo]
    order = sorted(range(len(todo)), key=lambda i: -costs[i])
    return [todo[i] for i in order]


def _run_on_pool(function: Callable[..., dict[str, Any]], args: list[tuple[Any, ...]], todo: list[dict[str, Any]],
                 n_workers: int, finished: Callable[[dict[str, Any], dict[str, Any]], None]) -> None:
    """Run ``function(*a)`` for each ``a`` of ``args`` on ``n_workers`` spawned processes.

    Points are handed out one per idle worker, in order, so at most ``n_workers`` run at
    a time: when ``finished`` raises, only those finish (their results are dropped) and
    the exception goes on.
    """
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from unittest import mock

    # one thread per worker from its start (OpenBLAS and OpenMP read these when loaded);
    # this process's environment is given back after
    with mock.patch.dict(os.environ, ONE_THREAD_ENVIRON), ProcessPoolExecutor(
            max_workers=n_workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        queue = list(zip(args, todo))[::-1]
        running: dict[Any, dict[str, Any]] = {}
        while queue or running:
            while queue and len(running) < n_workers:
                a, p = queue.pop()
                running[pool.submit(function, *a)] = p
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                finished(running.pop(future), future.result())


def _per_worker(records: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per worker that ran points now: pid, points, busy and CPU time [s], set-up time [s]
    and peak resident memory [MB]."""
    out: dict[str, dict[str, Any]] = {}
    for r in records:
        w = out.setdefault(r["worker"], {"pid": r["worker_pid"], "points": 0, "busy_s": 0.0, "cpu_s": 0.0,
                                         "setup_s": 0.0, "peak_rss_mb": 0.0})
        w["points"] += 1
        w["busy_s"] += r["wall_time_s"]
        w["cpu_s"] += r["cpu_time_s"]
        w["setup_s"] += r["worker_setup_s"]
        w["peak_rss_mb"] = max(w["peak_rss_mb"], r["worker_peak_rss_mb"])
    return dict(sorted(out.items()))


def _table(spec: SweepSpec, points: list[dict[str, Any]], points_dir: Path) -> list[dict[str, Any]]:
    rows = []
    for p in points:
        path = points_dir / f"{p['key']}.json"
        if path.is_file():
            rows.extend(json.loads(path.read_text())["rows"])
    order = {k: {v: i for i, v in enumerate(vals)} for k, vals in spec.vary.items()}
    rows.sort(key=lambda r: tuple(order[k][r[k]] for k in spec.vary) + (r["seed"], r["estimator"]))
    return rows


def _columns(spec: SweepSpec) -> list[str]:
    return [k for k in spec.vary if k != "estimator"] + list(TABLE_COLUMNS_FIXED)


def _write_table(spec: SweepSpec, rows: list[dict[str, Any]], out_dir: Path) -> dict[str, str]:
    import csv
    import io

    import h5py

    from ..io import atomic_path

    cols = _columns(spec)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in rows:
        writer.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in cols])
    csv_path = out_dir / "results.csv"
    _write_atomic(csv_path, buf.getvalue())
    h5_path = out_dir / "results.h5"
    with atomic_path(h5_path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["sweep"] = json.dumps(spec.description(), sort_keys=True)
        for c in cols:
            values = [r[c] for r in rows]
            if all(isinstance(v, str) for v in values):
                f.create_dataset(c, data=np.array(values, dtype=h5py.string_dtype()))
            else:
                f.create_dataset(c, data=np.array(values, dtype=float if any(isinstance(v, float) for v in values)
                                                  else np.int64))
    return {"csv": str(csv_path), "hdf5": str(h5_path)}


def _plot(spec: SweepSpec, rows: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import save_figure

    keys = [k for k in spec.vary if k != "estimator"]
    key = keys[0] if keys else "estimator"
    values = spec.vary.get(key, [None])
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    x = np.array(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for method in sorted({r["estimator"] for r in rows}):
        rms, mean, std = [], [], []
        for v in values:
            sel = [r for r in rows if r["estimator"] == method and (key == "estimator" or r[key] == v)]
            crlb = np.array([r["crlb_ratio"] for r in sel], dtype=float)
            floor = np.array([r["mc_floor_ratio_max"] for r in sel], dtype=float)
            rms.append(math.sqrt(np.nanmean(crlb**2)) if np.any(np.isfinite(crlb)) else math.nan)
            mean.append(np.nanmean(floor) if np.any(np.isfinite(floor)) else math.nan)
            std.append(np.nanstd(floor) if np.any(np.isfinite(floor)) else math.nan)
        ax1.semilogy(x, rms, "o-", label=method)
        ax2.errorbar(x, mean, yerr=std, fmt="o-", capsize=3, label=method)
    ax1.set_ylabel("spin-frequency error / CRLB\n(RMS over seeds, at 20 s)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8)
    ax1.set_title(f"{len({r['seed'] for r in rows})} seeds per point")
    if not numeric:
        ax2.set_xticks(x, [str(v) for v in values])
    return save_figure(fig, ax2, path, key, "MC error ASD / floor\n(largest per decade)")
