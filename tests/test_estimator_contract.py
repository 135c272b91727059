"""The estimator contract (estimators/base.py) and the equations (estimators/equations.py).

Both estimators are :class:`estimators.base.Estimator` objects: checked by ``isinstance`` and
by what the contract promises (the output filter's unit sum, a latency >= 0, the same
numbers whatever the chunking), and their :class:`~estimators.base.Estimates` go through
the estimate file's writer and reader unchanged.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from estimators import Estimates, Estimator, make_estimator
from estimators.equations import (
    elapsed_phase,
    first_harmonic_phase,
    mass_centre,
    spin_rate,
)
from mgrs_fmu.io import EstimateWriter, read_estimate
from models.plant import Plant
from models.scenario import scenario_from_dict
from models.sensors import pseudo_inverse

METHODS = ("ls", "kf")


@pytest.fixture(scope="module")
def data():
    """12 s of the default plant (12 sensors, 1 kHz) with a small shape (l_max 40)."""
    plant = Plant(scenario_from_dict({"testmass": {"l_max": 40}, "spin": {"frequency": 10.0037},
                                      "simulation": {"seed": 5}}))
    return plant, plant.step(12_000).z


def _estimator(method, plant):
    return make_estimator(method, plant.sample_rate, plant.sensor_direction, delay=plant.antialias.group_delay_at_dc(),
                          start_time=0.5)


@pytest.mark.parametrize("method", METHODS)
def test_both_estimators_keep_the_contract(data, method):
    plant, z = data
    est = _estimator(method, plant)
    assert isinstance(est, Estimator)
    assert est.samples_needed > 0 and isinstance(est.samples_needed, int)
    out = Estimates.concatenate([est.step(z), est.finish()], est.finish())
    assert len(out) > 0
    taps = est.output_filter
    assert taps.ndim == 1 and taps.size > 1
    # Unit DC gain: a sum of L taps of round-off ~eps each; L < 2000 here, so 1e-12 is
    # round-off, not a tolerance on the design.
    assert abs(float(np.sum(taps)) - 1.0) < 1e-12
    assert est.latency >= 0.0
    assert out.attributes["output_filter"].tobytes() == taps.tobytes()
    assert est.samples_needed <= z.shape[0]
    for name, values in out.extras.items():
        assert values.shape[0] == len(out), name
    assert out.extras["z0"].shape == (len(out), z.shape[1])


@pytest.mark.parametrize("method", METHODS)
def test_chunking_does_not_change_the_estimates(data, method):
    plant, z = data
    one = _estimator(method, plant)
    whole = Estimates.concatenate([one.step(z), one.finish()], one.finish())
    many = _estimator(method, plant)
    cuts = [0, 1, 777, 3001, 3002, 9999, z.shape[0]]
    parts = [many.step(z[a:b]) for a, b in itertools.pairwise(cuts)] + [many.finish()]
    split = Estimates.concatenate(parts, many.finish())
    assert len(whole) > 0
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        assert getattr(whole, name).tobytes() == getattr(split, name).tobytes(), name
    assert whole.extras.keys() == split.extras.keys() and whole.extras
    for name in whole.extras:
        assert whole.extras[name].tobytes() == split.extras[name].tobytes(), name


def test_no_estimate_before_enough_samples(data):
    plant, z = data
    for method in METHODS:
        est = _estimator(method, plant)
        out = est.step(z[: est.samples_needed - 1])
        assert len(out) == 0 and out.p.shape == (0, 3) and out.p_covariance.shape == (0, 3, 3)
        assert out.extras["z0"].shape == (0, z.shape[1])


@pytest.mark.parametrize("method", METHODS)
def test_estimates_round_trip_through_the_estimate_file(data, method, tmp_path):
    plant, z = data
    est = _estimator(method, plant)
    out = Estimates.concatenate([est.step(z), est.finish()], est.finish())
    path = tmp_path / "estimate.h5"
    with EstimateWriter(path, method=method) as writer:
        writer.append(out.time, out.p, out.p_covariance, out.spin_frequency, out.spin_frequency_std,
                      extra=out.extras)
        writer.set_attrs(**out.attributes)
    back = read_estimate(path)
    assert back.method == method and len(out) > 0
    for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std"):
        assert getattr(back, name).tobytes() == getattr(out, name).tobytes(), name
    assert np.asarray(back.attrs["output_filter"]).tobytes() == out.attributes["output_filter"].tobytes()
    assert back.attrs["config"] == out.attributes["config"]
    with h5py.File(path) as f:
        for name, values in out.extras.items():
            assert f[name][()].tobytes() == values.tobytes(), name


# ---------------------------------------------------------------------------- equations
def test_phase_from_the_first_harmonic_advances_with_the_spin_phase():
    # Eq. 20 with Eq. 22: the first-harmonic terms −H_1 e^{−iφ_s} + c.c. with φ_s = φ + φ_ref
    # (φ the fit's phase, zero at the reference) are A cos φ + B sin φ with A = −2 Re G,
    # B = −2 Im G, G = H_1 e^{−iφ_ref}; the returned phase is φ_ref − arg H_1 − π/2.
    h1 = 0.3 - 0.4j
    phases = np.linspace(-3.0, 3.0, 13)
    got = []
    for phi in phases:
        # the fit's coefficients at a reference where the spin phase is phi
        a = -2.0 * (h1 * np.exp(-1j * phi)).real
        b = -2.0 * (h1 * np.exp(-1j * phi)).imag
        got.append(first_harmonic_phase(np.array([a]), np.array([b]))[0])
    expected = phases - np.angle(h1) - 0.5 * math.pi
    wrapped = np.angle(np.exp(1j * (np.array(got) - expected)))  # the difference modulo 2π
    np.testing.assert_allclose(wrapped, 0.0, rtol=0, atol=1e-14)


def test_phase_differencing_counts_whole_cycles():
    # 10.25 Hz over 1 s: 10 whole cycles and a quarter; a prior off by 0.3 Hz still counts them.
    f, dt = 10.25, 1.0
    phase_1 = np.array([0.1, -2.0])
    phase_2 = np.mod(phase_1 + 2.0 * math.pi * f * dt + math.pi, 2.0 * math.pi) - math.pi
    for prior in (10.0, 10.25, 10.5):
        advance = elapsed_phase(phase_1, phase_2, prior, dt)
        np.testing.assert_allclose(spin_rate(advance, dt) / (2.0 * math.pi), f, rtol=1e-14)


def test_mass_centre_inverts_the_sensor_projection():
    s = np.vstack([np.eye(3), -np.eye(3), [[0.6, 0.8, 0.0]]])
    p = np.array([1e-9, -2e-9, 0.5e-9])
    offsets = np.zeros(s.shape[0])
    np.testing.assert_allclose(mass_centre(pseudo_inverse(s), s @ p + offsets), p, rtol=1e-12, atol=0)


def test_the_package_exports_every_public_name():
    import importlib

    import estimators

    modules = ("base", "equations", "batch_ls", "kalman", "spin_acquisition", "metrics", "spectra", "crlb", "scores",
               "factory", "dropouts")
    for name in modules:
        module = importlib.import_module(f"estimators.{name}")
        assert module.__all__, name
        assert set(module.__all__) <= set(estimators.__all__), (name, set(module.__all__) - set(estimators.__all__))
    for name in estimators.__all__:
        assert getattr(estimators, name) is not None, name


@pytest.mark.parametrize(("statement", "modules"), [
    ("import estimators.equations", ["estimators", "estimators.equations"]),
    ("from estimators import METHODS, POLHODE_MODES", ["estimators", "estimators.choices"]),
])
def test_the_package_imports_a_submodule_alone(statement, modules):
    """The package imports its submodules on first use of a name: a light one loads neither
    scipy nor filterpy, nor the other estimators (a fresh process, so nothing is cached)."""
    import json
    import subprocess
    import sys

    probe = (f"{statement}\nimport json, sys\n"
             "print(json.dumps([sorted(m for m in sys.modules if m.split('.')[0] == 'estimators'),"
             " 'scipy' in sys.modules, 'filterpy' in sys.modules]))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == [modules, False, False]


def test_screen_spikes_marks_as_mark_spikes_and_tells_the_complete_sensors():
    """The estimators' glitch screen hands back the block itself when it has no spike, else
    the marked copy, with which sensors have every sample: the same samples as mark_spikes."""
    from estimators._robust import mark_spikes, screen_spikes

    rng = np.random.default_rng(5)
    for trial in range(600):
        m, k = int(rng.integers(1, 60)), int(rng.integers(1, 4))
        scale = 10.0 ** rng.integers(-12, 3)
        z = rng.standard_normal((m, k)) * scale
        kind = trial % 5
        if kind == 1:  # a spike
            z[rng.integers(0, m), rng.integers(0, k)] += rng.choice([1, -1]) * 10.0 ** rng.integers(-3, 4)
        elif kind == 2:  # a constant sensor
            z[:, 0] = 1.0
        elif kind == 3:  # a missing sample
            z[rng.integers(0, m), 0] = np.nan
        elif kind == 4:  # a random walk with a step
            z = np.cumsum(z, axis=0)
            z[m // 2 :] += 5.0
        previous = None if trial % 2 else rng.standard_normal(k) * scale
        marked, good = screen_spikes(z, previous)
        expected = mark_spikes(z, previous)
        assert np.array_equal(marked, expected, equal_nan=True)
        assert np.array_equal(good, np.all(np.isfinite(expected), axis=0))
        if kind == 0:
            assert marked is z  # white noise: no copy
