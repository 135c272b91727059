"""Validation of the sensor-output models (models.readout, models.plant) against each other
and against an independent evaluation."""

import math

import numpy as np
import pytest
from scipy.special import eval_legendre

from models.euler import initial_state, integrate_euler
from models.layouts import icosahedral_layout
from models.plant import Plant
from models.readout import (
    direct_output,
    full_harmonics,
    inertial_frame,
    inertial_surface,
    polhode_average,
    polhode_band,
    precession_average,
    simplified_harmonics,
    simplified_output,
)
from models.rotations import quaternion_to_rotation, rotation_from_euler
from models.scenario import scenario_from_dict
from models.synthesis import LineSeries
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
    inertial = plant.sensor_direction @ plant.frame.T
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
    from models.synthesis import UniformSpinSynth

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


@pytest.fixture(scope="module")
def small_shape():
    return rough_shape(radius=0.0375, l_max=24, rng=np.random.default_rng(5))


def _paper_eq15(shape, directions, theta_p):
    """Σ_l A_l0 c_l0 P_l(cos ξ) P_l(cos θ_p), Eq. 15, with scipy's Legendre polynomials."""
    l = np.arange(1, shape.l_max + 1)
    c_l0 = np.sqrt((2 * l + 1) / (4 * np.pi))
    cos_xi = directions[:, 2]
    p_xi = eval_legendre(l[:, None], cos_xi[None, :])
    return (shape.alm[1:, 0].real * c_l0 * eval_legendre(l, np.cos(theta_p))) @ p_xi


def test_eq14_polhode_average_is_eq15(small_shape):
    # Eq. 14 (Y_l0 from the Legendre recursion, d^l_00 from the Wigner recursion) against
    # Eq. 15 (scipy's P_l): two routes to the same 24-term sum of terms up to 3e-7 m, so a
    # few ulp of each term, ~1e-21 m; 1e-19 m allows for other CPUs' libm in cos and sqrt.
    dirs = icosahedral_layout() @ inertial_frame([0.3, -0.2, 1.0]).T
    for theta_p in (0.0, 0.2, 1.1):
        got = polhode_average(small_shape, dirs, theta_p)
        assert np.abs(got - _paper_eq15(small_shape, dirs, theta_p)).max() < 1e-19
    assert np.abs(got).max() > 1e-8  # a real signal was compared (the A_10 term)
    # The value itself, pinned: a 24-term sum with a condition of ~7 (terms up to 3e-7 m),
    # round-off ~1e-15 relative; 1e-12 for other CPUs' libm and BLAS kernels.
    assert got[0] == pytest.approx(4.470658900682608e-08, rel=1e-12)


def test_eq13_is_the_precession_average_of_eq10_and_averages_to_eq14(small_shape):
    # Eq. 13's H_0(φ_p) is the mean over ψ_p of the surface seen from the inertial frame
    # (Eq. 10, evaluated directly along rotation_from_euler); M = 2 l_max + 2 equally spaced
    # ψ_p average every e^{inψ_p}, |n| <= l_max, exactly. Its mean over φ_p is Eq. 14. Sums
    # of ~600 terms up to 3e-7 m: round-off ~1e-20 m; allowed 1e-18 m.
    dirs = icosahedral_layout() @ inertial_frame([0.3, -0.2, 1.0]).T
    theta_p = 0.4
    m = 2 * small_shape.l_max + 2
    grid = 2 * np.pi * np.arange(m) / m
    phi_values = np.array([-2.0, 0.3, 1.7])
    h0 = precession_average(small_shape, dirs, theta_p, phi_values)  # (3, K)
    assert h0.shape == (3, dirs.shape[0])
    for i, phi_p in enumerate(phi_values):
        rot = rotation_from_euler(phi_p, theta_p, grid)  # (M, 3, 3)
        surface = inertial_surface(small_shape, rot, np.broadcast_to(dirs, (m,) + dirs.shape))
        assert np.abs(surface.mean(axis=0) - h0[i]).max() < 1e-18
    assert np.ptp(h0, axis=0).max() > 1e-9  # modulated at the polhode phase: a real signal
    # Pinned: ~600 terms with a condition of ~7, round-off <= 5e-13 relative (OpenBLAS's
    # Sandybridge kernel gives 1 ulp less than SkylakeX and Haswell); allowed 1e-12.
    assert h0[1, 0] == pytest.approx(4.519485459748078e-08, rel=1e-12)
    h0_grid = precession_average(small_shape, dirs, theta_p, grid)
    assert np.abs(h0_grid.mean(axis=0) - polhode_average(small_shape, dirs, theta_p)).max() < 1e-18


def test_eq20_output_one_sample_equals_a_chunk():
    # simplified_output is the one place Eq. 20 combines p and the lines. Its line and
    # attitude terms are elementwise, so one sample at a time gives the chunk's bits (the
    # sample stepper relies on it); p·ŝ is a BLAS product whose kernel may depend on the
    # number of rows, so p = 0 here and the product is checked with a tolerance below.
    rng = np.random.default_rng(3)
    s = icosahedral_layout()
    lines, att = rng.normal(size=(4, 12, 50)) * 1e-7, rng.normal(size=(50, 3)) * 1e-6
    zero = np.zeros((50, 3))
    chunk = simplified_output(zero, s, lines, att)
    one = np.vstack([simplified_output(zero[i: i + 1], s, lines[:, :, i: i + 1], att[i: i + 1]) for i in range(50)])
    assert np.array_equal(chunk, one)
    p = rng.normal(size=(50, 3)) * 1e-9
    expected = (p[:, None, :] * s[None]).sum(axis=2) - lines[0].T - sum(lines[q].T * att[:, q - 1: q] for q in (1, 2, 3))
    # Round-off of terms up to ~4e-7 m: a few ulp, ~1e-22 m; allowed 1e-21 m.
    assert np.abs(simplified_output(p, s, lines, att) - expected).max() < 1e-21


def test_line_amplitudes_are_the_peaks_of_the_lines_in_the_output():
    """``SensorReadout.line_amplitudes`` gives each real line's peak as it is in z: with no
    polhode the lines are the spin harmonics n f_s, and a least-squares fit of those
    harmonics (f_s known, 10 s after the anti-alias filter's first second) to the output
    with no noise and no drag-free motion recovers each n >= 1 peak. The output is exactly that sum of lines, so the fit
    agrees to round-off of the line sums (1e-9 relative for the lines above 1e-3 of the
    largest; smaller lines carry the larger lines' round-off)."""
    scenario = scenario_from_dict({"testmass": {"l_max": 20, "shape_seed": 7},
                                   "spin": {"polhode_angle": 0.0}, "sensors": {"model": "full"},
                                   "motion": {"residual_asd": 0.0}, "simulation": {"duration": 11.0}})
    plant = Plant(scenario).without_noise()
    amp, n, j = plant.readout.line_amplitudes()
    band = (amp.shape[2] - 1) // 2
    fs = plant.sample_rate
    line_f = np.abs(plant.motion.line_frequencies(n, j))[1:, band]  # n f_s, n >= 1
    z = plant.step(int(round(11.0 * fs))).z[int(fs):]
    t = (np.arange(z.shape[0]) + int(fs)) / fs
    keep = line_f < 0.5 * fs - 1.0
    w = 2.0 * np.pi * line_f[keep]
    design = np.column_stack([np.ones_like(t), np.cos(np.outer(t, w)), np.sin(np.outer(t, w))])
    coef = np.linalg.lstsq(design, z, rcond=None)[0]
    m = int(keep.sum())
    fitted = np.hypot(coef[1:1 + m], coef[1 + m:])  # (harmonics, K)
    stated = amp[:, 1:, band][:, keep].T
    big = stated > 1e-3 * stated.max()
    assert big.sum() >= 10
    np.testing.assert_allclose(fitted[big], stated[big], rtol=1e-9)
