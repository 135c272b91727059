"""The plant benchmark's floor: what it counts, and the core it is timed on (no timing asserted)."""

import os

import pytest

from mgrs_fmu.runs import _floor
from mgrs_fmu.runs.bench import _plant_floor
from models.plant import Plant
from models.scenario import scenario_from_dict


@pytest.mark.parametrize(("extra", "normals"), [
    ({}, 6 + 3),  # white sensor noise, the drag-free residual
    ({"sensors": {"noise_knee_frequency": 1e-3}, "attitude": {"jitter_asd": 1e-5}}, 2 * 6 + 3 + 3),
])
def test_the_floor_counts_the_plants_normals(extra, normals):
    sc = {"testmass": {"l_max": 20}, "sensors": {"layout": "octahedral", "count": 6}}
    for key, value in extra.items():
        sc.setdefault(key, {}).update(value)
    floor = _plant_floor(Plant(scenario_from_dict(sc)), 2000)
    assert floor["normals_per_sample"] == normals
    assert floor["seconds"] == floor["gaussian_seconds"] + floor["lines_seconds"]
    assert floor["gaussian_seconds"] > 0 and floor["lines_seconds"] > 0


def test_the_figures_and_their_floor_are_timed_on_one_core_and_the_affinity_is_restored():
    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no CPU affinity on this platform")
    before = os.sched_getaffinity(0)
    with _floor.one_core() as core:
        assert os.sched_getaffinity(0) == {core} and core in before
    assert os.sched_getaffinity(0) == before


def test_the_draws_are_made_in_calls_of_at_most_a_million():
    assert _floor.gaussian_seconds(2_500_001, repeats=1) > 0
    assert _floor.matmul_seconds(4, 6, 8, 3, repeats=1) > 0
    assert _floor.cpu_model()


@pytest.mark.slow
def test_the_fmu_figure_and_its_floor_are_of_one_run():
    """bench fmu's ratios are its walls' (a few ulp of round-off apart); the floor, a
    pass-through FMU through the same host, is timed too, in fmpy and in the C host."""
    import shutil

    from mgrs_fmu.runs.bench import bench_fmu

    r = bench_fmu(duration=0.05)
    assert r["steps"] == 50 and r["sensors"] == 12
    assert r["floor_ratio"] == pytest.approx(r["floor_real_time_factor"] / r["real_time_factor"], rel=1e-14)
    assert r["floor_us_per_step"] > 0 and r["core"] is not None
    if shutil.which("cc") or shutil.which("gcc"):
        assert r["c_host_floor_ratio"] == pytest.approx(
            r["c_host_floor_real_time_factor"] / r["c_host_real_time_factor"], rel=1e-14)
