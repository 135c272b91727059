"""Sweeps (mgrs_fmu/runs/sweep.py, mgrs sweep): local pool and a real Dask LocalCluster, resumable."""

import json
import os
import platform
import socket
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgrs_fmu.runs import sweep as sweep_module
from mgrs_fmu.runs.sweep import (
    SweepSpec,
    parse_vary,
    peak_rss_mb,
    run_sweep,
    sweep_points,
)
from models.scenario_toml import load_scenario, scenario_to_toml

ROOT = Path(__file__).resolve().parents[1]


def _spec(**kw):
    sc = load_scenario(ROOT / "scenarios" / "sweep_sensors.toml").replace("testmass", l_max=200)
    return SweepSpec(scenario_to_toml(sc), kw.pop("vary", {"sensors.count": [6, 12]}), kw.pop("seeds", 2),
                     kw.pop("methods", ("ls", "kf")), kw.pop("duration", 80.0))


def _check_workers(summary, n, prefix):
    """Every worker that ran a point reports a plausible peak memory and its pid."""
    assert summary["n_workers"] == n and 1 <= len(summary["workers"]) <= n
    assert sum(w["points"] for w in summary["workers"].values()) == summary["run"]
    for name, w in summary["workers"].items():
        assert name.startswith(prefix) and w["pid"] > 0
        assert 50 < w["peak_rss_mb"] < 8000 and w["busy_s"] > 0 and w["cpu_s"] > 0
    assert summary["worker_peak_rss_mb"] == max(w["peak_rss_mb"] for w in summary["workers"].values())
    assert summary["points_per_second"] == summary["run"] / summary["wall_time_s"] > 0
    assert 0 < summary["compute_time_s"] <= summary["wall_time_s"]


@pytest.mark.slow
def test_local_pool_and_local_cluster_give_the_same_table(tmp_path):
    from distributed import LocalCluster

    spec = _spec(seeds=1)  # 80 s: the MC spectrum needs 64 rows of the batch estimator after its settling
    pool = run_sweep(spec, tmp_path / "pool", workers=2)
    assert pool["points"] == 2 and pool["run"] == 2 and len(pool["rows"]) == 4
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert dask["where"].startswith("dask scheduler tcp://")
    _check_workers(pool, 2, f"{socket.gethostname()}:")
    _check_workers(dask, 2, "tcp://")
    point = json.loads(next((tmp_path / "dask" / "points").glob("*.json")).read_text())
    assert point["worker"] in dask["workers"] and point["worker_pid"] == dask["workers"][point["worker"]]["pid"]
    assert 50 < point["worker_peak_rss_mb"] < 8000 and point["wall_time_s"] > 0
    assert (tmp_path / "pool" / "results.csv").read_text() == (tmp_path / "dask" / "results.csv").read_text()
    rows = pool["rows"]
    assert [r["sensors.count"] for r in rows] == [6, 6, 12, 12]
    assert all(np.isfinite(r[m]) for r in rows for m in ("spin_rel_error", "crlb_ratio", "mc_floor_ratio_max"))
    # the Kalman filter is far nearer the bound than the batch estimator at 20 s
    kf = np.array([r["crlb_ratio"] for r in rows if r["estimator"] == "kf"])
    ls = np.array([r["crlb_ratio"] for r in rows if r["estimator"] == "ls"])
    assert np.sqrt(np.mean(kf**2)) < 3 and np.sqrt(np.mean(ls**2)) > 20
    with h5py.File(tmp_path / "pool" / "results.h5", "r") as f:
        assert json.loads(f.attrs["sweep"])["vary"] == {"sensors.count": [6, 12]}
        np.testing.assert_array_equal(f["sensors.count"][...], [6, 6, 12, 12])
        assert [v.decode() for v in f["estimator"][...]][:2] == ["kf", "ls"]
        np.testing.assert_array_equal(f["crlb_ratio"][...], [r["crlb_ratio"] for r in rows])
    assert Path(pool["plot"]).stat().st_size > 0


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_finished_points_and_resumes(tmp_path):
    spec = _spec(vary={"estimator": ["kf"], "spin.frequency": [9.9, 10.3]}, seeds=2, duration=30.0)
    calls = []

    def stop_after_two(record):
        calls.append(record["key"])
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "s", workers=1, on_point=stop_after_two)
    kept = sorted(p.stem for p in (tmp_path / "s" / "points").glob("*.json"))
    assert kept == sorted(calls) and len(kept) == 2
    again = run_sweep(spec, tmp_path / "s", workers=2)
    assert again["skipped"] == 2 and again["run"] == 2 and again["points"] == 4
    run_sweep(spec, tmp_path / "fresh", workers=2)
    assert (tmp_path / "s" / "results.csv").read_text() == (tmp_path / "fresh" / "results.csv").read_text()
    assert {r["estimator"] for r in again["rows"]} == {"kf"}
    assert run_sweep(spec, tmp_path / "s")["run"] == 0


def test_bad_sweeps_are_refused_before_anything_runs(tmp_path, capsys):
    from mgrs_fmu.cli import main

    assert parse_vary("sensors.count=6,12") == ("sensors.count", [6, 12])
    assert parse_vary("estimator=ls,kf") == ("estimator", ["ls", "kf"])
    with pytest.raises(ValueError, match="expected KEY=V1,V2"):
        parse_vary("sensors.count")
    with pytest.raises(ValueError, match="estimator: expected ls or kf, got 'ekf'"):
        parse_vary("estimator=ekf")
    with pytest.raises(ValueError, match="sensors.count"):
        _spec(vary={"sensors.count": [6, 7]})  # odd K has no opposing pairs
    scenario = ROOT / "scenarios" / "sweep_sensors.toml"
    assert main(["-q", "sweep", str(scenario), "--vary", "sensors.cont=6", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "sensors.cont" in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
    assert len(sweep_points(_spec(seeds=3))) == 6
    # settings named as the options that gave them; no scheduler at the address
    assert main(["-q", "sweep", str(scenario), "--duration", "10", "-o", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err == "mgrs: error: --duration: expected a number in [25, inf) [s], got 10.0\n"
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(["-q", "sweep", str(scenario), "--scheduler", "tcp://127.0.0.1:1", "--duration", "25",
                     "-o", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mgrs: error: --scheduler: expected the address of a running Dask scheduler, got "
                          "'tcp://127.0.0.1:1' (") and err.count("\n") == 1
    assert not (tmp_path / "y").exists()  # nor the directories it would have filled


@pytest.mark.slow
def test_two_workers_give_the_one_worker_table_bit_for_bit(tmp_path):
    spec = _spec(methods=("kf",), seeds=1, duration=25.0)  # 2 points: on one worker, the second is not its first
    one = run_sweep(spec, tmp_path / "one", workers=1)
    two = run_sweep(spec, tmp_path / "two", workers=2)
    assert (tmp_path / "one" / "results.csv").read_bytes() == (tmp_path / "two" / "results.csv").read_bytes()
    with h5py.File(tmp_path / "one" / "results.h5", "r") as a, h5py.File(tmp_path / "two" / "results.h5", "r") as b:
        assert sorted(a) == sorted(b) and dict(a.attrs) == dict(b.attrs)
        for name in a:
            x, y = a[name][...], b[name][...]
            assert x.dtype == y.dtype and (x.tolist() == y.tolist() if x.dtype.kind == "O" else x.tobytes() == y.tobytes())
    _check_workers(one, 1, f"{socket.gethostname()}:")
    _check_workers(two, 2, f"{socket.gethostname()}:")
    # each worker loads its libraries once, at its first point
    for summary in (one, two):
        assert all(w["setup_s"] > 0 for w in summary["workers"].values())
    setups = [json.loads(p.read_text())["worker_setup_s"] for p in (tmp_path / "one" / "points").glob("*.json")]
    assert sum(s > 0 for s in setups) == 1


def test_points_run_costliest_first_and_workers_are_checked(tmp_path):
    spec = _spec(vary={"sensors.count": [6, 18, 12], "estimator": ["kf", "ls"]}, seeds=1)
    order = sweep_module._costliest_first(spec, sweep_points(spec))
    assert [p["values"]["sensors.count"] for p in order] == [18, 18, 12, 12, 6, 6]
    assert [p["values"]["estimator"] for p in order[:2]] == ["kf", "ls"]  # the sweep's order among equals
    with pytest.raises(ValueError, match="workers.*an integer >= 1"):
        run_sweep(spec, tmp_path / "w", workers=0)
    assert not (tmp_path / "w").exists()
    assert 1 < peak_rss_mb() < 8000


def test_pool_workers_start_with_one_thread_and_the_parent_keeps_its_environment(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    got = {}
    names = list(sweep_module.ONE_THREAD_ENVIRON)
    sweep_module._run_on_pool(os.getenv, [(n,) for n in names], names, 1, got.__setitem__)
    assert got == sweep_module.ONE_THREAD_ENVIRON
    assert os.environ["OMP_NUM_THREADS"] == "3" and "NUMBA_NUM_THREADS" not in os.environ


def test_the_sweep_benchmark_says_where_two_tables_differ():
    import math

    from mgrs_fmu.runs.bench_sweep import table_difference

    x = 0.1 + 0.2
    first = f"sensors.count,seed,estimator,spin_rel_error\n12,100,kf,{x!r}\n12,100,ls,{1.5e-7!r}\n".encode()
    nudged = first.replace(repr(x).encode(), repr(math.nextafter(x, 1.0)).encode())
    d = table_difference(first, nudged)
    # one value one ulp away: one row, its column, the relative size of an ulp of 0.3
    assert d["rows"] == 1 and d["columns"] == ["spin_rel_error"]
    assert d["largest_relative_difference"] == (math.nextafter(x, 1.0) - x) / math.nextafter(x, 1.0)
    short = table_difference(first, first.rsplit(b"\n", 2)[0] + b"\n")
    assert short["rows"] == 1 and short["columns"] == [] and math.isnan(short["largest_relative_difference"])
    nan = table_difference(first, first.replace(b"1.5e-07", b"nan"))
    assert nan["rows"] == 1 and math.isnan(nan["largest_relative_difference"])
    assert math.isnan(table_difference(first.replace(b"1.5e-07", b"nan"), first)["largest_relative_difference"])


@pytest.mark.slow
def test_the_sweep_benchmark_reports_rates_memory_and_the_floor(tmp_path, monkeypatch):
    from mgrs_fmu.runs import bench_sweep as bench_module

    small = load_scenario(ROOT / "scenarios" / "sweep_sensors.toml").replace("testmass", l_max=200)
    (tmp_path / "small.toml").write_text(scenario_to_toml(small))
    monkeypatch.setattr(bench_module, "CONFIG", tmp_path / "small.toml")
    r = bench_module.bench_sweep(points=2, duration=25.0, backends=("pool",), methods=("kf",))
    assert r["tables_identical"] and r["tables_differing"] == {} and r["points"] == 2 and r["workers"] == 2
    assert r["pool_rate_1_per_s"] > 0 and r["pool_rate_w_per_s"] > 0
    assert r["pool_speedup"] == r["pool_rate_w_per_s"] / r["pool_rate_1_per_s"]
    assert r["pool_floor_ratio"] == pytest.approx(2 / r["pool_speedup"])
    assert 1 <= len(r["pool_worker_peak_rss_mb"]) <= 2
    assert r["worker_peak_rss_mb"] == max(r["pool_worker_peak_rss_mb"].values()) and 50 < r["worker_peak_rss_mb"] < 8000
    assert 0 <= r["pool_idle_fraction"] < 1 and r["pool_point_slowdown"] > 0
    json.dumps(r)


def test_the_sweep_benchmark_refuses_bad_input():
    from mgrs_fmu.runs.bench_sweep import bench_sweep

    with pytest.raises(ValueError, match="points.*an integer >= 2"):
        bench_sweep(points=1)
    with pytest.raises(ValueError, match="workers.*an integer >= 2"):
        bench_sweep(workers=1)
    with pytest.raises(ValueError, match="duration"):
        bench_sweep(duration=10.0)
    with pytest.raises(ValueError, match="backends"):
        bench_sweep(backends=("slurm",))
    with pytest.raises(ValueError, match="backends"):
        bench_sweep(backends="pool")


_HEAP_PROBE = """
import ctypes, json
import numpy as np
from mgrs_fmu.runs._malloc import point_heap

libc = ctypes.CDLL("libc.so.6")
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]
libc.mallinfo2.restype = Info

def mapped(nbytes):
    before = libc.mallinfo2().hblkhd
    a = np.ones(nbytes // 8)
    return libc.mallinfo2().hblkhd - before

out = {"outside": mapped(2**21)}
with point_heap():
    out["inside"] = mapped(2**21)
    held = [np.ones(2**17) for _ in range(48)]  # 48 MiB from the heap
    del held
    out["heap_inside"] = libc.mallinfo2().arena  # kept for the point's next arrays
out["heap_after"] = libc.mallinfo2().arena
out["after"] = mapped(2**21)
print(json.dumps(out))
"""


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc")
def test_a_point_keeps_its_arrays_in_the_heap_where_the_worker_fixed_glibcs_thresholds():
    # Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which turns off glibc's
    # dynamic mmap threshold: each array above 128 KiB is mapped afresh, a point 29-37 % slower
    # (measured; mgrs_fmu/runs/_malloc.py). In such a process a 2 MiB array is mapped outside
    # point_heap and comes from the heap inside it; after it, the thresholds are the
    # environment's again and the heap the point grew (48 MiB, kept for reuse while the point
    # runs) is handed back (malloc_trim).
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    run = subprocess.run([sys.executable, "-c", _HEAP_PROBE], env=env, capture_output=True, text=True, check=True)
    out = json.loads(run.stdout)
    assert out["outside"] >= 2**21 and out["after"] >= 2**21
    assert out["inside"] == 0
    assert out["heap_inside"] >= 48 * 2**20 and out["heap_after"] < out["heap_inside"] - 40 * 2**20


def test_the_point_heap_reads_the_thresholds_the_environment_sets(monkeypatch):
    from mgrs_fmu.runs import _malloc

    for name in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "GLIBC_TUNABLES"):
        monkeypatch.delenv(name, raising=False)
    assert _malloc._set_thresholds() == {}  # glibc dynamic: point_heap leaves it alone
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.mmap_threshold=0x40000:glibc.malloc.arena_max=2")
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    assert _malloc._set_thresholds() == {"MALLOC_TRIM_THRESHOLD_": 65536, "MALLOC_MMAP_THRESHOLD_": 0x40000}
