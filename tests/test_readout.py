"""Validation of the sensor-output models (models.readout, models.plant) against each other
and against an independent evaluation."""

import math

import numpy as np
import pytest

from models.euler import initial_state, integrate_euler
from models.plant import Plant
from models.readout import (
    LineSeries,
    direct_output,
    full_harmonics,
    inertial_frame,
    polhode_band,
    simplified_harmonics,
)
from models.rotations import quaternion_to_rotation
from models.scenario import scenario_from_dict
from models.sensors import icosahedral_layout
from models.testmass import rough_shape


@pytest.fixture(scope="module")
def paper_shape():
    return rough_shape(radius=0.0375, l_max=1000, rng=np.random.default_rng(11))


def test_full_model_at_zero_polhode_equals_simplified(paper_shape):
    # Eq. 11-12 with θ_p = 0 reduce to Eq. 20-21 (d^l(0) = identity). Both are evaluated
    # at l_max = 1000 and summed at the same sample phases; the requirement is 1e-15 m and
    # the two paths differ only by rounding (~1e-20 m for 1e-7 m signals).
    dirs = icosahedral_layout() @ inertial_frame([0.2, -0.5, 1.0]).T
    n_max = 120
    h = simplified_harmonics(paper_shape, dirs, n_max)
    c = full_harmonics(paper_shape, dirs, n_max, 0.0, band=3)
    # Coefficients: the same sums over l in another order (rounding, measured 4e-21 m).
    assert np.abs(c[:, :, 3] - h).max() < 1e-19
    assert np.abs(np.delete(c, 3, axis=2)).max() == 0.0
    rng = np.random.default_rng(0)
    spin = rng.uniform(-np.pi, np.pi, 2000)
    pol = rng.uniform(-np.pi, np.pi, 2000)
    z_simple = LineSeries(h[None, :, :, None]).evaluate(spin)
    z_full = LineSeries(c[None]).evaluate(spin, pol)
    assert np.abs(z_full - z_simple).max() <= 1e-15


def test_full_model_against_direct_evaluation_with_integrated_attitude():
    # The plant's full model (phases from Eq. 3-4, coefficients from Wigner d) against the
    # surface evaluated directly in the body frame, with the attitude from the numerical
    # Euler integration: l_max = 50, θ_p = 0.3 rad, 20 spin periods. Requirement 1e-14 m;
    # the integration's attitude error (~1e-12 rad) times the surface slope (~1e-6 m/rad)
    # and the NUFFT tolerance (1e-14 relative of the coefficient sum) stay below 1e-17 m.
    sc = scenario_from_dict({
        "testmass": {"l_max": 50, "shape_seed": 4, "k1": 0.1},
        "spin": {"frequency": 10.0, "polhode_angle": 0.3, "axis": [1.0, 2.0, 2.0],
                 "initial_phase": 0.4, "polhode_phase": -1.1},
        "sensors": {"model": "full", "noise_asd": 0.0, "line_tolerance": 1e-22},
        "antialias": {"enabled": False},
        "motion": {"residual_asd": 0.0},
    })
    plant = Plant(sc)
    n = 2000  # 2 s = 20 spin periods at 1 kHz
    z = plant.step(n).z
    i1, _, i3 = plant.moments
    theta = sc.spin.polhode_angle
    spin_rate = -plant.precession_rate * math.sqrt(math.sin(theta) ** 2 + (i1 / i3 * math.cos(theta)) ** 2)
    psi0 = -sc.spin.initial_phase - sc.spin.polhode_phase
    w0, q0 = initial_state(plant.moments, spin_rate, theta, phi_p=sc.spin.polhode_phase, psi_p=psi0)
    sub = 20
    sol = integrate_euler(plant.moments, w0, q0, duration=(n - 1) / 1000.0, step=1e-3 / sub, output_every=sub)
    rot = quaternion_to_rotation(sol.q)  # (n, 3, 3) body -> inertial
    assert rot.shape[0] == n
    inertial = plant.sensor_directions @ plant.frame.T
    body = np.einsum("nji,kj->nki", rot, inertial)
    z_direct = direct_output(plant.shape, body)
    assert np.abs(z - z_direct).max() <= 1e-14
    assert np.abs(z).max() > 1e-8  # a real signal was compared


def test_polhode_band_covers_the_coefficients(paper_shape):
    # Sidebands beyond the chosen band B are below the tolerance: recompute with a band
    # 10 wider and check the extra coefficients.
    dirs = icosahedral_layout()[:4]
    tol = 1e-17
    b = polhode_band(paper_shape.truncated(300), 30, 0.01, tolerance=tol)
    c = full_harmonics(paper_shape.truncated(300), dirs, 30, 0.01, band=b + 10)
    outside = np.concatenate([c[:, :, :10], c[:, :, -10:]], axis=2)
    assert np.abs(outside).max() < 10 * tol
    assert np.abs(c[:, :, 10:-10]).max() > 1e-9


def test_uniform_block_synthesis_equals_the_nufft_path(paper_shape):
    # Two independent evaluations of the same 1-D series: exact block products
    # (UniformSpinSynth) and the non-uniform FFT (tolerance 1e-14 of the coefficient sum,
    # ~1e-20 m here), over a stretch that crosses block and group boundaries.
    from models.phase import wrapped_phase
    from models.readout import UniformSpinSynth

    dirs = icosahedral_layout()
    h = simplified_harmonics(paper_shape, dirs, 150)
    series = LineSeries(np.stack([h, 0.5 * h])[..., None])
    rate, offset = 10.0037 / 1000.0, 0.123
    synth = UniformSpinSynth(series, rate, offset, block=100, group=3)
    start, count = 250, 900
    got = synth.values(start, count)
    idx = np.arange(start, start + count)
    phase = wrapped_phase(idx, rate, offset=offset)
    ref = series.evaluate(phase, weights=np.tile([1.0, 0.0], (count, 1)))
    ref2 = series.evaluate(phase, weights=np.tile([0.0, 1.0], (count, 1)))
    assert np.abs(got[0].T - ref).max() < 1e-19
    assert np.abs(got[1].T - ref2).max() < 1e-19
