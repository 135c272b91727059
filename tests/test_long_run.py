"""Long runs: memory that does not grow with the length of a run, and the long-run
scenario (scenarios/long_run.py) end to end on a short run. The 1e5 s figures come from
``python scenarios/long_run.py`` (README, measured figures)."""

import importlib.util
import json
import signal
import tracemalloc
from pathlib import Path

import pytest

from mgrs_fmu.runs.estimate import estimate_file
from mgrs_fmu.runs.simulate import simulate_to_file
from models.scenario_toml import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _peak(call) -> int:
    """Peak memory [B] that Python and numpy allocate during ``call()``."""
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_simulate_and_estimate_memory_does_not_grow_with_the_run(tmp_path):
    # 8x the length: holding the samples (12 sensors + truth, 144 B per sample) would add
    # 20 MB; a streamed run needs what one chunk needs at either length.
    sc = load_scenario(ROOT / "scenarios" / "paper.toml").replace("testmass", l_max=60)
    peaks = {}
    for duration in (20.0, 160.0):
        data = tmp_path / f"data{duration:g}.h5"
        peaks["simulate", duration] = _peak(
            lambda: simulate_to_file(sc.replace("simulation", duration=duration), data))
        for method in ("ls", "kf"):
            peaks[method, duration] = _peak(
                lambda: estimate_file(data, tmp_path / f"{method}{duration:g}.h5", method=method, chunk_samples=10_000))
    for stage in ("simulate", "ls", "kf"):
        short, long = peaks[stage, 20.0], peaks[stage, 160.0]
        assert long < 1.1 * short + 2e6, (stage, short, long)


@pytest.mark.slow
def test_long_run_scenario_short(tmp_path):
    spec = importlib.util.spec_from_file_location("long_run", ROOT / "scenarios" / "long_run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    r = module.run(duration=40.0, reference_duration=10.0, output=tmp_path, interrupt_after=3.0)
    assert r["phase"]["truth_phase_max_error_rad"] < 1e-9
    assert r["phase"]["truth_phase_last_index"] == 39_999
    # the filter's phase is noise-limited, not precision-limited, and does not drift away
    assert r["phase"]["kf_phase_rms_last_tenth_rad"] < 1e-5
    assert r["interrupted"]  # the runs below were interrupted, not skipped
    for item in r["interrupted"]:
        # A 40 s estimate may be over before the signal (it then replaced its output); the
        # simulations, asked for 400 s, are not.
        if item["signalled"]:
            # 130, or killed by SIGINT (-2, which a shell reports as 130 too): after mgrs has
            # handled the interrupt, CPython ends the process by SIGINT when the signal landed
            # while an extension module's import ran code (its unhandled-interrupt flag stays set).
            assert item["exit_status"] in ((130, -signal.SIGINT) if item["signal"] == "SIGINT" else (-9,)), item
            assert item["output_untouched"] and not [n for n in item["new_files"] if n.endswith(".h5")], item
            if item["signal"] == "SIGINT":
                assert item["new_files"] == [] and item["message"] == "mgrs: interrupted", item
    assert [item["signalled"] for item in r["interrupted"] if item["stage"] == "simulate"] == [True, True]
    assert r["long"]["estimate_kf"]["summary"]["batches"] > 0 and (tmp_path / "long_run.png").is_file()
    assert not list(tmp_path.glob("data_*.h5"))  # removed without keep
    json.dumps(r)
