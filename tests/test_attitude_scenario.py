"""scenarios/attitude.py on a short horizon: its table scores the attitude stage against the
floor and the tilt's bound, and its command line refuses bad options."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("attitude_scenario", ROOT / "scenarios" / "attitude.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("attitude")
    s = _load().run(duration=60.0, settle=20.0, seeds=1, shapes=["paper"], jitter=(0.0, 30e-6), output=out)
    return s, out


def test_no_jitter_leaves_the_estimates_and_scores_them_at_the_floor(short):
    """Without jitter "auto" gives "off"'s rows bit for bit, there is no tilt to score, and
    the MC error in 0.1–1 Hz is the floor: within 4σ of the spectrum's own scatter plus 5%
    (the filter's own excess at the floor, as tests/test_scenarios.py's Kalman MC check)."""
    s, _ = short
    row = next(r for r in s["levels"] if r["jitter"] == 0.0)
    assert row["auto_equals_off"] and row["auto"]["tilt"] is None and "misses" not in row
    ratio, sigma = np.asarray(row["auto"]["mc"][0])[:, 1], np.asarray(row["auto"]["mc_statistical"])[:, 1]
    assert np.all(np.abs(ratio - 1.0) < 4 * sigma + 0.05), (ratio, sigma)


def test_jitter_is_scored_against_the_floor_and_the_tilt_bound(short):
    """30 µrad/√Hz: "off" keeps the attitude systematic on the tilted axes (measured 3.0 and
    3.5 x the floor in 0.1–1 Hz, 2 asked); the stage's tilt follows the truth to scale
    (measured 0.94 and 1.05 over these 40 s, within 2% over 240 s; 10% asked) with an error
    no estimator brings below the Cramér–Rao bound (measured 4.4 and 3.6 x; the ASD's
    scatter over the band is a few %: 0.8 asked); the misses marked are the cells over their
    targets."""
    s, out = short
    row = next(r for r in s["levels"] if r["jitter"] == 30e-6)
    off = np.asarray(row["off"]["mc"][0])
    assert np.all(off[:2, 1] > 2.0), off
    tilt = row["auto"]["tilt"]
    assert all(abs(x - 1.0) < 0.1 for x in tilt["scale"][0]), tilt["scale"]
    assert all(x > 0.8 for x in tilt["tilt_ratio"][0]), tilt["tilt_ratio"]
    assert row["tilt_bound"][0] <= row["tilt_bound"][1]  # best read first
    mc = np.asarray(row["auto"]["mc"][0])
    assert row["misses"]["mc"] == (mc > s["targets"]["mc"]).tolist()
    assert row["misses"]["tilt_ratio"] == [x > s["targets"]["tilt"] for x in tilt["tilt_ratio"][0]]
    for name in ("jitter_0urad.png", "jitter_30urad.png"):
        assert (out / name).stat().st_size > 10_000
    json.dumps(s)
    rel = row["auto"]["spin_rel"][0]
    assert math.isfinite(rel[0]) and math.isnan(rel[1])  # 100 s is past a 60 s run


@pytest.mark.parametrize("argv, word", [(["--shapes", "paper,cube"], "shapes"), (["--jitter=-3"], "jitter"),
                                        (["--duration", "30"], "duration"), (["--seeds", "0"], "seeds"),
                                        (["--polhode", "maybe"], "polhode")])
def test_bad_options_exit_2_naming_the_option(argv, word, capsys):
    with pytest.raises(SystemExit) as exc:
        _load().main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err
