"""Sweeps (mgrs_fmu/runs/sweep.py, mgrs sweep): local pool and a real Dask LocalCluster, resumable."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from mgrs_fmu.runs.sweep import SweepSpec, parse_vary, run_sweep, sweep_points
from models.scenario import load_scenario, scenario_to_toml

ROOT = Path(__file__).resolve().parents[1]


def _spec(**kw):
    sc = load_scenario(ROOT / "scenarios" / "sweep_sensors.toml").replace("testmass", l_max=200)
    return SweepSpec(scenario_to_toml(sc), kw.pop("vary", {"sensors.count": [6, 12]}), kw.pop("seeds", 2),
                     ("ls", "kf"), kw.pop("duration", 80.0))


@pytest.mark.slow
def test_local_pool_and_local_cluster_give_the_same_table(tmp_path):
    from distributed import LocalCluster

    spec = _spec()
    pool = run_sweep(spec, tmp_path / "pool", workers=2)
    assert pool["points"] == 4 and pool["run"] == 4 and len(pool["rows"]) == 8
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert dask["where"].startswith("dask scheduler tcp://")
    assert (tmp_path / "pool" / "results.csv").read_text() == (tmp_path / "dask" / "results.csv").read_text()
    rows = pool["rows"]
    assert [r["sensors.count"] for r in rows] == [6, 6, 6, 6, 12, 12, 12, 12]
    assert all(np.isfinite(r[m]) for r in rows for m in ("spin_rel_error", "crlb_ratio", "mc_floor_ratio_max"))
    # the Kalman filter is far nearer the bound than the batch estimator at 20 s
    kf = np.array([r["crlb_ratio"] for r in rows if r["estimator"] == "kf"])
    ls = np.array([r["crlb_ratio"] for r in rows if r["estimator"] == "ls"])
    assert np.sqrt(np.mean(kf**2)) < 3 and np.sqrt(np.mean(ls**2)) > 20
    with h5py.File(tmp_path / "pool" / "results.h5", "r") as f:
        assert json.loads(f.attrs["sweep"])["vary"] == {"sensors.count": [6, 12]}
        np.testing.assert_array_equal(f["sensors.count"][...], [6, 6, 6, 6, 12, 12, 12, 12])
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
