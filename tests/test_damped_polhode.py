"""The full model along a damped polhode (models.damped_polhode) against the direct model."""

import math

import numpy as np
import pytest

from models.damped_polhode import (
    SUB_BLOCK,
    TAYLOR_ORDER,
    block_samples,
    derivative_bound,
    filtered_taylor,
    taylor_harmonics,
)
from models.layouts import layout
from models.plant import Plant
from models.readout import full_harmonics
from models.scenario import scenario_from_dict
from models.testmass import rough_shape
from models.validation import InputValueError


def _scenario(model, *, gamma, theta=0.3, l_max=40, tolerance=1e-20, **sections):
    base = {"testmass": {"l_max": l_max, "k1": 0.1},
            "spin": {"frequency": 10.0, "polhode_angle": theta, "polhode_damping_rate": gamma,
                     "polhode_phase": 0.7, "initial_phase": 0.3},
            "sensors": {"layout": "icosahedral", "count": 12, "model": model, "noise_asd": 0.0,
                        "line_tolerance": tolerance},
            "antialias": {"enabled": False}, "motion": {"residual_asd": 0.0}, "simulation": {"seed": 3}}
    for k, v in sections.items():
        base.setdefault(k, {}).update(v)
    return scenario_from_dict(base)


def test_taylor_terms_are_the_derivatives_of_eq12():
    # Order 0 is full_harmonics (the same sums, to rounding of |C| ~ 2e-7 m); orders 1 and 2
    # against central differences with h = 1e-4 rad, whose truncation error is at most
    # h²/12·B_4 (second) and h²/6·B_3 (first) with the bounds B_k of the module notes.
    shape = rough_shape(radius=0.0375, l_max=40, mc_offset_rms=300e-9, shape_amplitude=30e-9,
                        spectral_index=1.0, rng=np.random.default_rng(1))
    dirs, theta, band, h = layout("icosahedral", 12), 0.2, 12, 1e-4
    c = taylor_harmonics(shape, dirs, 30, theta, band=band, order=2)
    f0, fp, fm = (full_harmonics(shape, dirs, 30, theta + s, band=band) for s in (0.0, h, -h))
    assert np.abs(c[0] - f0).max() < 1e-20
    assert np.abs(c[1] - (fp - fm) / (2 * h)).max() < h**2 / 6 * derivative_bound(shape, 3) + 1e-16 * 1e-6 / h
    assert np.abs(c[2] - (fp - 2 * f0 + fm) / h**2).max() < h**2 / 12 * derivative_bound(shape, 4) + 1e-22 / h**2
    assert np.abs(c[1]).max() > 1e-8  # a real derivative was compared


def test_filtered_taylor_is_the_taylor_polynomial_of_the_product():
    # C = e^{2θ}, G = 1/(1 + iθ) at θ = 0.3, used 0.007 rad away within delta = 0.01 rad: the
    # product's order-6 Taylor remainder is ~(2·0.007)^7/7! ~ 2e-17 and the gain's degree-6
    # interpolation error ~delta^7 ~ 1e-14 times 1/7!; the rest is rounding of values ~2.5.
    order, theta, delta, x = 6, 0.3, 0.01, 0.007
    c = np.stack([np.full((1, 2, 3), 2.0**k * math.exp(2 * theta), complex) for k in range(order + 1)])
    out = filtered_taylor(c, lambda t: np.full((2, 3), 1 / (1 + 1j * t)), theta, delta)
    approx = sum(out[k] * x**k / math.factorial(k) for k in range(order + 1))
    exact = math.exp(2 * (theta + x)) / (1 + 1j * (theta + x))
    assert np.abs(approx - exact).max() < 1e-14
    assert np.array_equal(filtered_taylor(c, lambda t: np.full((2, 3), 0.5), theta, 0.0), 0.5 * c)


def test_block_length_meets_its_bound():
    shape = rough_shape(radius=0.0375, l_max=40, mc_offset_rms=300e-9, shape_amplitude=30e-9,
                        spectral_index=1.0, rng=np.random.default_rng(1))
    rate, fs, tol, k = 0.015, 1000.0, 1e-18, 3
    p = block_samples(shape, rate, fs, tol, order=k)

    def bound(n):
        return derivative_bound(shape, k + 1) * (rate * n / (2 * fs)) ** (k + 1) / math.factorial(k + 1)
    assert bound(p) <= tol < bound(p + 1)
    assert block_samples(shape, 0.0, fs, tol) == 2**30
    with pytest.raises(InputValueError, match=r"^theta_rate: expected a finite rate >= 0 \[rad/s\], got -1$"):
        block_samples(shape, -1, fs, tol)


@pytest.mark.parametrize("sub_block", [SUB_BLOCK, 200])
def test_damped_full_model_against_direct_evaluation(sub_block):
    # l_max = 30; θ_p falls from 0.3 to 0.294 rad in 1 s (γ = 0.02/s, 1e4 times the paper's
    # limit rate); unfiltered and noise-free, so both models give the same surface along the
    # same motion. The difference allowed is the Taylor remainder bound of the blocks,
    # B_{K+1} (γθ_0 P/2fs)^{K+1}/(K+1)! (<= the line_tolerance 1e-20 m by the block choice),
    # the synthesis' share (the left-out terms and the weights' fit, <= line_tolerance/2, and
    # the FFTs, line_tolerance/2 or their floor 1e-14 relative, ~3e-21 m here), and the
    # 1e-18 m of rounding and line truncation that the undamped full model has against the
    # direct one (test_plant). One sub-block of 1000 samples, or five.
    n, gamma = 1000, 0.02
    full, direct = (Plant(_scenario(model, gamma=gamma, l_max=30)) for model in ("full", "direct"))
    full.readout.body_lines.sub_block = sub_block
    a, b = full.step(n), direct.step(n)
    k = TAYLOR_ORDER
    remainder = (derivative_bound(full.shape, k + 1) * (gamma * 0.3 * full.readout.body_lines.block / 2000.0) ** (k + 1)
                 / math.factorial(k + 1))
    assert np.abs(a.z - b.z).max() < remainder + 1e-20 + 1e-18
    assert np.abs(np.angle(np.exp(1j * (a.spin_phase - b.spin_phase)))).max() < 1e-12
    assert np.abs(a.polhode_phase - b.polhode_phase).max() < 1e-12
    # Guards: θ_p changed, and the output moved far from the model at a constant θ_0.
    theta = full.motion.symmetric_motion.theta(a.time)
    assert theta[0] - theta[-1] > 0.005
    frozen = Plant(_scenario("full", gamma=0.0, l_max=30)).step(n)
    assert np.abs(frozen.z - b.z)[-200:].max() > 1e4 * (remainder + 1e-18)


def test_damped_full_model_is_the_same_whatever_the_chunking():
    sc = _scenario("full", gamma=2.0, l_max=20, tolerance=1e-15, attitude={"jitter_asd": 1e-6},
                   sensors={"noise_asd": 3e-12}, antialias={"enabled": True})
    first, plant = Plant(sc), Plant(sc)
    first.readout.body_lines.sub_block = plant.readout.body_lines.sub_block = 150
    one = first.step(1500)
    assert plant.readout.body_lines.block < 700  # several blocks and sub-blocks, and chunk edges inside them
    parts = [plant.step(n) for n in (1, 299, 7, 1193)]
    for name in ("z", "spin_phase", "spin_frequency", "polhode_phase", "polhode_frequency"):
        assert np.array_equal(np.concatenate([getattr(c, name) for c in parts]), getattr(one, name)), name
    spin, polhode = plant.phases(np.arange(1500))  # Plant.phases follows the damped motion too
    assert np.array_equal(spin, one.spin_phase) and np.array_equal(polhode, one.polhode_phase)


def test_synthesis_meets_its_bound_against_the_sum_of_the_lines():
    # The sub-block synthesis (re-centred orders, bend expansion, Chebyshev weights, type-1
    # FFTs) against the lines of the block's Taylor polynomial summed directly at every
    # sample's phases: within the tolerance it is given (line_tolerance: half for the terms
    # left out and the fit, half for the FFTs). Fast decay (θ_p from 0.3 at 0.5/s), attitude
    # terms, filtered lines; blocks of ~1000 samples in sub-blocks of 250.
    tol = 1e-18
    sc = _scenario("full", gamma=0.5, l_max=20, tolerance=tol, attitude={"jitter_asd": 1e-6},
                   antialias={"enabled": True})
    plant = Plant(sc)
    lines = plant.readout.body_lines
    lines.sub_block = 250
    n = 2500
    att = 1e-3 * np.random.default_rng(5).standard_normal((n, 3))
    got = lines.values(0, n, att)
    fs, motion = lines.sample_rate, lines.motion
    t = np.arange(n) / fs
    phi, theta, psi = motion.angles(t)
    want = np.zeros_like(got)
    for a in range(n // lines.block + 1):
        part = slice(a * lines.block, min(n, (a + 1) * lines.block))
        block = lines._block_lines(a)
        c = block.coefficients  # (K+1, Q, S, L), w_n included
        delta = theta[part] - block.theta
        powers = np.array([delta**k / math.factorial(k) for k in range(c.shape[0])])  # (K+1, T)
        poly = (powers.T @ c.reshape(c.shape[0], -1)).reshape((-1,) + c.shape[1:])  # (T, Q, S, L)
        wave = np.exp(1j * (np.outer(block.n, psi[part]) + np.outer(block.m, phi[part])))  # (L, T)
        vals = np.einsum("tqsl,lt->qst", poly, wave).real
        want[part] = vals[0].T + np.einsum("qst,tq->ts", vals[1:], att[part])
    assert lines.block < n / 2 and lines.sub_block < lines.block  # several blocks and sub-blocks
    assert np.abs(got - want).max() < tol
    assert np.abs(want).max() > 3e-8


def test_bend_is_the_integral_of_the_polhode_rate():
    # ε(τ) = ∫_0^τ [Ω_p(t + u) − Ω_p(t)] du, against quadrature, for a fast decay and the paper's;
    # its series to 1e-12 relative (the closed form of g loses ~1e-13 at x = 1e-3).
    from scipy.integrate import quad

    from models.block_synthesis import _bend
    from models.rigidbody import SymmetricMotion

    for gamma, theta, t in ((0.5, 0.3, 10.0), (6e-5, 0.01, 100.0)):
        m = SymmetricMotion(i1=1.0, i3=1.1, spin_rate=63.0, theta0=theta, damping_rate=gamma)
        th = float(m.theta(t))

        def rate_change(u, th=th, gamma=gamma, scale=m.phi_rate_final):
            tu = th * math.exp(-gamma * u)  # Ω_p(t + u) − Ω_p(t) = Ω_∞ (cos θ_u − cos θ), without the cancellation
            return -2.0 * scale * math.sin(0.5 * (tu + th)) * math.sin(0.5 * (tu - th))
        for tau in (-8.0, -1e-3, 0.0, 2e-2, 5.0):
            want = quad(rate_change, 0.0, tau, epsabs=0, epsrel=1e-12)[0]
            assert abs(_bend(m, t, np.array([tau]))[0] - want) <= 1e-12 * abs(want) + 1e-20


def test_vanishing_damping_is_the_undamped_full_model_to_rounding():
    # γ = 0 takes the undamped path itself (bit for bit, by construction). The damped path in
    # the limit γ = 1e-300/s is not bit-identical to it: its rates come from L (Eq. 3) and
    # the phase excess, the undamped ones from f, which round differently (~1e-16 relative
    # in the rates, ~1e-13 rad in the phases after 1 s), and its coefficients are summed by
    # taylor_harmonics. The outputs agree to that rounding, < 1e-19 m of a 3e-7 m signal.
    a = Plant(_scenario("full", gamma=1e-300)).step(1000)
    b = Plant(_scenario("full", gamma=0.0)).step(1000)
    assert np.abs(a.z - b.z).max() < 1e-19
    assert np.abs(b.z).max() > 1e-7
