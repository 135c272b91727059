"""Tests of models.rigidbody (Eq. 1-4, damped symmetric motion), models.rotations and models.euler.

Tolerances are stated next to each assert.  "Rounding" means a few units of double
precision (eps = 2.2e-16) times the number of operations that feed the compared value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp
from scipy.special import sici

from models.euler import (
    STEPS_PER_SPIN_PERIOD,
    EulerSolution,
    initial_state,
    integrate_euler,
    torque_free_rhs,
)
from models.rigidbody import (
    SymmetricMotion,
    approximate_polhode_rate,
    principal_moments,
    ratio_k2,
    symmetric_rates,
)
from models.rotations import (
    euler_from_rotation,
    quaternion_to_rotation,
    rotation_from_euler,
    rotation_to_quaternion,
)
from models.validation import InputShapeError, InputTypeError, InputValueError

SPIN = 2.0 * math.pi * 10.0  # 10 Hz, the LISA-band MGRS spin (paper Sec. I) [rad/s]
PERIOD = 2.0 * math.pi / SPIN  # spin period [s]
EULER_GAMMA = 0.5772156649015329  # Euler-Mascheroni constant

angles = st.floats(-math.pi, math.pi)
polar = st.floats(0.0, math.pi)


def wrapped(a):
    """Difference of angles mapped to [-pi, pi) [rad]."""
    return np.remainder(np.asarray(a) + np.pi, 2.0 * np.pi) - np.pi


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# --- Eq. 1 -------------------------------------------------------------------------------


@given(st.floats(1e-6, 1.0), st.floats(0.0, 0.9), st.floats(1e-6, 1e3))
def test_principal_moments_round_trip(k1, k3, i1):
    m1, m2, m3 = principal_moments(k1, k3, i1=i1)
    assert m1 == i1 and m1 <= m2 < m3 <= m1 + m2 * (1 + 1e-15)
    # Rounding: each ratio is a difference of moments built from k1, k3 in ~5 operations;
    # the difference I3 - I2 ~ k1 I1 loses log10(I3/(k1 I1)) digits, so scale by I3/I1.
    tol = 20 * np.finfo(float).eps * m3 / m1
    assert abs((m3 - m2) / m1 - k1) <= tol * max(k1, 1.0)
    assert abs((m2 - m1) / m3 - k3) <= tol
    k2 = ratio_k2(k1, k3)
    assert abs((m1 - m3) / m2 - k2) <= tol
    # The identity of Eq. 1 is exact algebra; rounding of four O(1) terms.
    assert abs(k1 + k2 + k3 + k1 * k2 * k3) <= 1e-15


def test_principal_moments_example():
    # Paper Sec. III example: k1 = 0.1, k3 = 1e-3.  Exact values in rational arithmetic
    # are I3 = 1.1/0.999 and I2 = I3 - 0.1; compared to rounding (1e-15).
    i1, i2, i3 = principal_moments(0.1, 1e-3, i1=2.0)
    assert i1 == 2.0
    assert i3 == pytest.approx(2.0 * 1.1 / 0.999, rel=1e-15)
    assert i2 == pytest.approx(2.0 * (1.1 / 0.999 - 0.1), rel=1e-15)


@pytest.mark.parametrize(
    ("k1", "k3", "match"),
    [(0.0, 0.0, "k1"), (-0.1, 0.0, "k1"), (1.5, 0.0, "k1"), (math.nan, 0.0, "k1"),
     (0.1, -1e-3, "k3"), (0.1, 1.0, "k3")],
)  # fmt: skip
def test_ratio_validation(k1, k3, match):
    with pytest.raises(InputValueError, match=rf"^{match}: expected a (finite number|number in)"):
        principal_moments(k1, k3)
    with pytest.raises(InputValueError, match=rf"^{match}: expected a (finite number|number in)"):
        ratio_k2(k1, k3)


def test_eq2_is_eq3_4_at_theta_zero():
    # Eq. 2, Omega_p ~ k1 omega_s, is exact for a symmetric body at theta_p = 0, where Eq. 3-4
    # give (I3 - I1)/I1 omega_s: the same number by another route of ~6 roundings (Eq. 1's
    # moments, the square root, two quotients), so 1e-15 relative (about 4.5 ulp).
    i1, _, i3 = principal_moments(0.1, 0.0)
    _, big_omega_p = symmetric_rates(SPIN, 0.0, i1, i3)
    assert approximate_polhode_rate(SPIN, 0.1) == pytest.approx(float(big_omega_p), rel=1e-15)
    # Away from the axis the rule is approximate: 10 % off at theta_p = 0.5 rad for k1 = 0.1.
    _, tilted = symmetric_rates(SPIN, 0.5, i1, i3)
    assert abs(float(tilted) / approximate_polhode_rate(SPIN, 0.1) - 1.0) < 0.2
    with pytest.raises(InputValueError, match=r"^k1: expected a number in \(0, 1\] \[1\], got 0\.0$"):
        approximate_polhode_rate(SPIN, 0.0)


def test_moment_validation():
    with pytest.raises(ValueError, match=r"^i1: expected a number > 0 \[kg m\^2\], got 0\.0$"):
        principal_moments(0.1, 0.0, i1=0.0)
    with pytest.raises(InputValueError, match=r"^i3: expected a number in \[1, 2\] \[kg m\^2\], got 0\.9$"):
        symmetric_rates(SPIN, 0.1, 1.0, 0.9)
    with pytest.raises(InputValueError, match=r"^spin_rate: expected values >= 0 \[rad/s\], got -1\.0$"):
        symmetric_rates(-1.0, 0.1, 1.0, 1.1)
    with pytest.raises(InputTypeError, match=r"^i1: expected a real number \[kg m\^2\], got '1'$"):
        symmetric_rates(SPIN, 0.1, "1", 1.1)


# --- Eq. 3-4 -----------------------------------------------------------------------------


def test_rates_theta_zero_sum_to_minus_spin():
    # Sec. VI: theta_p -> 0 gives omega_p + Omega_p = -omega_s exactly; rounding (1e-15).
    i1, _, i3 = principal_moments(0.1, 0.0)
    omega_p, big_omega_p = symmetric_rates(SPIN, 0.0, i1, i3)
    assert omega_p + big_omega_p == pytest.approx(-SPIN, rel=1e-15)
    assert big_omega_p == pytest.approx(0.1 * SPIN, rel=1e-15)  # = k1 omega_s (Eq. 2)
    # Away from 0 the sum departs quadratically: |sum + omega_s| / omega_s ~ c theta^2
    # with c = O(k1); halving theta must quarter the departure (to 1e-3 relative, the
    # next term being O(theta^2) relative at theta = 1e-3).
    dev = [abs(sum(symmetric_rates(SPIN, t, i1, i3)) + SPIN) for t in (2e-3, 1e-3)]
    assert dev[0] / dev[1] == pytest.approx(4.0, rel=1e-3)


def test_rates_follow_angular_momentum_signs():
    # The lead's sign derivation: psi_p' = -L/I1, phi_p' = L cos(theta)(I3 - I1)/(I1 I3),
    # with L from the body state of initial_state.  Rounding (1e-14 relative).
    i1, _, i3 = principal_moments(0.1, 0.0)
    for theta in (0.0, 0.3, 1.2, 2.5):
        omega, _ = initial_state((i1, i1, i3), SPIN, theta)
        ell = np.linalg.norm(np.array([i1, i1, i3]) * omega)
        omega_p, big_omega_p = symmetric_rates(SPIN, theta, i1, i3)
        assert omega_p == pytest.approx(-ell / i1, rel=1e-14)
        expected = ell * math.cos(theta) * (i3 - i1) / (i1 * i3)
        assert big_omega_p == pytest.approx(expected, rel=1e-14, abs=1e-14 * SPIN)


def test_symmetric_motion_is_a_rotation_with_the_body_angular_velocity():
    # Independent check of the Euler-angle convention: differentiate R(t) built from
    # SymmetricMotion.angles numerically, omega_body = vee(R^T R').  Central differences
    # with dt = 1e-5 s: truncation ~ (omega dt)^2 / 6 ~ 6e-7 relative, rounding
    # eps / (omega dt) ~ 4e-13; tolerance 2e-6 relative.
    i1, _, i3 = principal_moments(0.1, 0.0)
    theta0, t, dt = 0.4, 0.0123, 1e-5
    motion = SymmetricMotion(i1, i3, SPIN, theta0, phi0=0.3, psi0=-0.7)
    rot = [rotation_from_euler(*motion.angles(t + s)) for s in (-dt, 0.0, dt)]
    skew = rot[1].T @ (rot[2] - rot[0]) / (2 * dt)
    omega_num = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    omega_ref, _ = initial_state(
        (i1, i1, i3), SPIN, theta0, phi_p=motion.angles(t)[0], psi_p=motion.angles(t)[2]
    )
    assert np.allclose(omega_num, omega_ref, rtol=0.0, atol=2e-6 * SPIN)
    # and L = R I omega points along +Z with |L| = motion.angular_momentum (rounding).
    ell = rot[1] @ (np.array([i1, i1, i3]) * omega_ref)
    assert np.allclose(ell, [0.0, 0.0, motion.angular_momentum], atol=1e-14 * ell[2])


# --- Numerical integration vs Eq. 3-4 ----------------------------------------------------


def test_integrated_symmetric_body_matches_euler_angles():
    # 200 spin periods of a symmetric body (k1 = 0.1, k3 = 0), theta_p = 0.3 rad.
    # Error of the order-6 Gauss-Legendre step on a rotation at rate omega: the
    # quaternion turns at omega/2, the Pade(3,3) phase error per step is
    # (h omega/2)^7 / 100800, the angle error twice that.  Summed over the steps this is
    # 9.8e-10 rad at 48 steps per period; tolerance 3x that (higher-order terms and the
    # slow polhode rotation of omega in the body) plus 1e-11 rad for rounding.
    i1, _, i3 = principal_moments(0.1, 0.0)
    motion = SymmetricMotion(i1, i3, SPIN, 0.3, phi0=0.4, psi0=-1.1)
    omega0, q0 = initial_state((i1, i1, i3), SPIN, 0.3, phi_p=0.4, psi_p=-1.1)
    sol = integrate_euler(
        (i1, i1, i3), omega0, q0, duration=200 * PERIOD,
        step=PERIOD / STEPS_PER_SPIN_PERIOD, output_every=8,
    )  # fmt: skip
    n_steps = round(sol.times[-1] / sol.step)
    tol = 3 * n_steps * 2 * (sol.step * SPIN / 2) ** 7 / 100800 + 1e-11
    numeric = euler_from_rotation(sol.rotation)
    exact = motion.angles(sol.times)
    for name, got, want in zip(("phi_p", "theta_p", "psi_p"), numeric, exact):
        assert np.abs(wrapped(got - want)).max() <= tol, name
    assert np.abs(wrapped(-(numeric[0] + numeric[2]) - motion.spin_phase(sol.times))).max() <= tol


def test_integrator_agrees_with_scipy_for_asymmetric_body():
    # Cross-check against an independent integrator (DOP853, rtol = atol = 1e-13) over
    # 5 spin periods of a strongly asymmetric body.  Gauss-Legendre error there, measured
    # against a 4x finer step: 5e-11 in q, 6e-12 relative in omega; DOP853's ~1e-11.
    # Tolerance 1e-9 (relative to |omega| for omega, absolute for the unit quaternion).
    moments = (1.0, 1.5, 2.0)
    omega0, q0 = initial_state(moments, SPIN, 0.3, phi_p=0.4, psi_p=0.2)
    sol = integrate_euler(moments, omega0, q0, duration=5 * PERIOD,
                          step=PERIOD / STEPS_PER_SPIN_PERIOD, output_every=12)  # fmt: skip
    ref = solve_ivp(torque_free_rhs, (0.0, sol.times[-1]), np.concatenate([omega0, q0]),
                    method="DOP853", t_eval=sol.times, rtol=1e-13, atol=1e-13,
                    args=(None, {"moments": moments}))  # fmt: skip
    assert ref.success
    assert np.abs(sol.omega_body - ref.y[:3].T).max() <= 1e-9 * SPIN
    assert np.abs(sol.q - ref.y[3:].T).max() <= 1e-9


@pytest.mark.parametrize(
    "moments",
    [principal_moments(0.1, 1e-3), (1.0, 1.5, 2.0)],
    ids=["k1=0.1,k3=1e-3", "asymmetric(1,1.5,2)"],
)
def test_conservation_over_1e4_spin_periods(moments):
    # Requirement: energy, inertial L vector and |q| conserved to <= 1e-10 relative over
    # 1e4 spin periods (theta_p = 0.3 rad).  Energy and |q|^2 are quadratic invariants,
    # exact for Gauss-Legendre up to rounding (~1e-14 here).  The inertial L is cubic:
    # its error is a bounded O(h^6) oscillation, measured 4.6e-13 (near-symmetric) and
    # 1.4e-11 (asymmetric) at 48 steps per period, so 1e-10 holds with a 7x margin.
    omega0, q0 = initial_state(moments, SPIN, 0.3, phi_p=0.4, psi_p=0.2)
    sol = integrate_euler(
        moments, omega0, q0, duration=1e4 * PERIOD,
        step=PERIOD / STEPS_PER_SPIN_PERIOD, output_every=10 * STEPS_PER_SPIN_PERIOD,
    )  # fmt: skip
    assert len(sol.times) == 1001 and sol.times[-1] == pytest.approx(1e4 * PERIOD, rel=1e-15)
    energy = sol.kinetic_energy
    ell = sol.angular_momentum_inertial
    assert np.abs(energy / energy[0] - 1.0).max() <= 1e-10
    assert np.linalg.norm(ell - ell[0], axis=1).max() <= 1e-10 * np.linalg.norm(ell[0])
    assert np.abs(np.linalg.norm(sol.q, axis=1) - 1.0).max() <= 1e-10
    # L stays on +Z (it started there): same bound as the vector.
    assert np.abs(ell[:, :2]).max() <= 1e-10 * ell[0, 2]


def test_integrate_euler_sampling_and_validation():
    omega0, q0 = initial_state((1.0, 1.2, 1.5), 1.0, 0.2)  # 1 rad/s: h = 0.25 s is fine
    sol = integrate_euler((1.0, 1.2, 1.5), omega0, q0, duration=1.0, step=0.3, output_every=2)
    # ceil(1.0/0.3) = 4 steps of 0.25 s; outputs at steps 0, 2, 4 (exact binary values).
    assert isinstance(sol, EulerSolution) and sol.step == 0.25
    assert np.array_equal(sol.times, [0.0, 0.5, 1.0])
    assert np.array_equal(sol.omega_body[0], omega0) and np.array_equal(sol.q[0], q0)
    with pytest.raises(ValueError, match=r"^duration: expected a number > 0 \[s\], got 0\.0$"):
        integrate_euler((1.0, 1.2, 1.5), omega0, q0, duration=0.0, step=0.1)
    with pytest.raises(InputValueError, match=r"^output_every: expected an integer >= 1, got 0$"):
        integrate_euler((1.0, 1.2, 1.5), omega0, q0, duration=1.0, step=0.1, output_every=0)
    with pytest.raises(InputTypeError, match=r"^output_every: expected an integer, got 2\.0$"):
        integrate_euler((1.0, 1.2, 1.5), omega0, q0, duration=1.0, step=0.1, output_every=2.0)
    with pytest.raises(InputValueError, match=r"^moments: expected moments > 0 \[kg m\^2\], got \[1\.0, -1\.2, 1\.5\]$"):
        integrate_euler((1.0, -1.2, 1.5), omega0, q0, duration=1.0, step=0.1)
    with pytest.raises(InputShapeError, match=r"^q0: expected shape \(4,\), got shape \(3,\)$"):
        integrate_euler((1.0, 1.2, 1.5), omega0, q0[:3], duration=1.0, step=0.1)
    with pytest.raises(RuntimeError, match="reduce step"):
        integrate_euler((1.0, 1.5, 2.0), 100.0 * omega0, q0, duration=10.0, step=10.0)


def test_torque_free_rhs_conserves_invariants_pointwise():
    # d/dt of E, |I omega|^2 and |q|^2 vanish identically; rounding of O(omega^3) terms.
    moments = np.array([1.0, 1.5, 2.0])
    omega0, q0 = initial_state(moments, SPIN, 0.7, phi_p=1.0, psi_p=2.0)
    dx = torque_free_rhs(0.0, np.concatenate([omega0, q0]), None, {"moments": moments})
    assert abs(np.dot(moments * omega0, dx[:3])) <= 1e-14 * SPIN**3
    assert abs(np.dot(moments**2 * omega0, dx[:3])) <= 1e-14 * SPIN**3 * 4
    assert abs(np.dot(q0, dx[3:])) <= 1e-15 * SPIN
    with pytest.raises(InputValueError, match=r"^params: expected a mapping with key 'moments', got \{\}$"):
        torque_free_rhs(0.0, np.concatenate([omega0, q0]), None, {})


def test_initial_state_geometry():
    # L along +Z, I3 at theta_p from L, |omega| = spin rate, Euler angles as given.
    # Rounding (1e-14 relative).
    moments = (1.0, 1.5, 2.0)
    omega, q = initial_state(moments, SPIN, 0.3, phi_p=0.4, psi_p=0.2)
    rot = quaternion_to_rotation(q)
    ell = rot @ (np.array(moments) * omega)
    assert np.allclose(ell[:2], 0.0, atol=1e-14 * ell[2]) and ell[2] > 0.0
    assert math.acos(rot[2, 2]) == pytest.approx(0.3, rel=1e-13)
    assert np.linalg.norm(omega) == pytest.approx(SPIN, rel=1e-15)
    assert np.allclose(euler_from_rotation(rot), (0.4, 0.3, 0.2), atol=1e-14)
    with pytest.raises(ValueError, match=r"^theta_p: expected a number in \[0, 3\.14159\] \[rad\], got -0\.1$"):
        initial_state(moments, SPIN, -0.1)


# --- Damped symmetric motion -------------------------------------------------------------


def damped(gamma=0.05, theta0=0.5):
    i1, _, i3 = principal_moments(0.1, 0.0)
    return SymmetricMotion(i1, i3, SPIN, theta0, damping_rate=gamma, phi0=0.2, psi0=0.1)


def test_phi_series_matches_quadrature():
    # phi_excess(t) = int_0^t [Omega_p(s) - Omega_p(inf)] ds with, from Eq. 4 and
    # theta(s) = theta0 exp(-gamma s), Omega_p(s) - Omega_p(inf) = -2 Omega_inf
    # sin^2(theta(s)/2) (written so that the integrand keeps full relative precision).
    # QUADPACK on this smooth decaying integrand (split at multiples of 1/gamma) is asked
    # for 1e-13 (absolute and relative on a ~8 rad result: tighter requests trip its
    # rounding detector; measured agreement is ~2e-15 rad).  Requirement: 1e-12 rad.
    motion = damped()
    omega_inf, gamma, theta0 = motion.phi_rate_final, motion.damping_rate, motion.theta0

    def integrand(s):
        return -2.0 * omega_inf * math.sin(0.5 * theta0 * math.exp(-gamma * s)) ** 2

    for t in (1e-3, 0.7, 13.0, 60.0, 500.0, 5000.0):
        edges = [0.0, *[e / gamma for e in (1, 3, 10, 30) if e < t * gamma], t]
        ref = sum(
            quad(integrand, a, b, epsabs=1e-13, epsrel=1e-13, limit=200)[0]
            for a, b in zip(edges[:-1], edges[1:])
        )
        assert abs(float(motion.phi_excess(t)) - ref) <= 1e-12, t
    # Long-time limit in closed form: -(L (I3-I1)/(I1 I3)/gamma) Cin(theta0),
    # Cin(x) = gamma_E + ln x - Ci(x) (scipy.special.sici).  Rounding 1e-13 relative.
    cin = EULER_GAMMA + math.log(motion.theta0) - sici(motion.theta0)[1]
    limit = -motion.phi_rate_final / motion.damping_rate * cin
    assert float(motion.phi_excess(1e4)) == pytest.approx(limit, rel=1e-13)


def test_phi_rate_is_derivative_of_phi():
    # Omega_p from rates() vs a central difference of angles(): truncation
    # |phi'''| dt^2 / 6 ~ Omega gamma^2 theta0 dt^2 ~ 1e-9 rad/s; rounding of
    # phi ~ 1e3 rad over 2 dt: 1e3 eps / 2e-3 ~ 1e-10 rad/s.  Tolerance 1e-8 rad/s.
    motion = damped()
    t = np.array([0.1, 3.0, 20.0, 200.0])
    dt = 1e-3
    numeric = (motion.angles(t + dt)[0] - motion.angles(t - dt)[0]) / (2 * dt)
    assert np.abs(numeric - motion.rates(t)[1]).max() <= 1e-8


def test_theta_decays_at_damping_rate_and_L_is_constant():
    motion = damped(gamma=0.05, theta0=0.5)
    t = np.linspace(0.0, 200.0, 41)
    theta = motion.theta(t)
    # d ln(theta)/dt = -gamma: rounding of the logs (~1e-16 absolute on O(10) values).
    slope = np.diff(np.log(theta)) / np.diff(t)
    assert np.allclose(slope, -0.05, rtol=1e-12)
    # |L| from the body angular velocity implied by the rates,
    # omega_body = -omega_p (sin th cos phi, sin th sin phi, cos th) - Omega_p e3, is the
    # configured constant (rounding 1e-14); the energy falls monotonically to L^2/(2 I3).
    omega_p, big_omega_p = motion.rates(t)
    i1, i3 = motion.i1, motion.i3
    ell_t = -omega_p * i1 * np.sin(theta)
    ell_a = i3 * (-omega_p * np.cos(theta) - big_omega_p)
    ell = np.hypot(ell_t, ell_a)
    assert np.allclose(ell, motion.angular_momentum, rtol=1e-14)
    assert np.all(omega_p == motion.psi_rate)
    energy = 0.5 * (ell_t**2 / i1 + ell_a**2 / i3)
    assert np.all(np.diff(energy) < 0.0)
    assert energy[-1] == pytest.approx(motion.angular_momentum**2 / (2 * i3), rel=1e-8)
    # The spin frequency tends to |omega|/2 pi of the aligned spin, L/I3 (Sec. VI).
    final = motion.spin_frequency(1e4)
    assert final == pytest.approx(motion.angular_momentum / i3 / (2 * math.pi), rel=1e-15)


def test_undamped_motion_is_linear_in_time():
    i1, _, i3 = principal_moments(0.1, 0.0)
    motion = SymmetricMotion(i1, i3, SPIN, 0.3, phi0=1.0, psi0=2.0)
    omega_p, big_omega_p = symmetric_rates(SPIN, 0.3, i1, i3)
    # Rounding only (1e-15 relative) between two evaluations of Eq. 3-4.
    assert motion.psi_rate == pytest.approx(omega_p, rel=1e-15)
    assert motion.phi_rate_final == pytest.approx(big_omega_p, rel=1e-15)
    t = np.array([0.0, 1.0, 1e5])
    assert np.all(motion.phi_excess(t) == 0.0)
    phi, theta, psi = motion.angles(t)
    assert np.allclose(phi, 1.0 + big_omega_p * t, rtol=1e-15)
    assert np.allclose(psi, 2.0 + omega_p * t, rtol=1e-15) and np.all(theta == 0.3)
    aligned = SymmetricMotion(i1, i3, SPIN, 0.0)
    assert aligned.spin_frequency(5.0) == pytest.approx(SPIN / (2 * math.pi), rel=1e-15)


def test_symmetric_motion_validation():
    i1, _, i3 = principal_moments(0.1, 0.0)
    with pytest.raises(ValueError, match=r"^theta0: expected a number in \[0, 1\.5708\] \[rad\], got 2\.0$"):
        SymmetricMotion(i1, i3, SPIN, 2.0, damping_rate=0.1)  # damping drives to theta = pi
    with pytest.raises(InputValueError, match=r"^damping_rate: expected a number >= 0 \[1/s\], got -1\.0$"):
        SymmetricMotion(i1, i3, SPIN, 0.3, damping_rate=-1.0)
    with pytest.raises(InputValueError, match=r"^spin_rate: expected a number > 0 \[rad/s\], got 0\.0$"):
        SymmetricMotion(i1, i3, 0.0, 0.3)
    with pytest.raises(InputValueError, match=r"^t: expected times >= 0 \[s\] for a damped polhode, got min -1\.0$"):
        damped().angles(-1.0)


# --- Rotations (hypothesis) --------------------------------------------------------------


def assert_rotation(r):
    # Orthonormality and det +1 to rounding of 3-term products of unit-size entries.
    assert np.abs(r @ r.T - np.eye(3)).max() <= 1e-14
    assert abs(np.linalg.det(r) - 1.0) <= 1e-14


@settings(deadline=None)
@given(angles, polar, angles)
def test_rotation_from_euler_is_the_passive_composition(phi, theta, psi):
    r = rotation_from_euler(phi, theta, psi)
    assert_rotation(r)
    # R = Rz(-psi) Ry(-theta) Rz(-phi) by explicit matrix products (rounding, 1e-15).
    assert np.allclose(r, rz(-psi) @ ry(-theta) @ rz(-phi), rtol=0.0, atol=1e-15)
    # I3 is at theta_p from Z; theta_p = 0 is a turn by the spin phase -(phi + psi).
    assert r[2, 2] == pytest.approx(math.cos(theta), abs=1e-15)
    assert np.allclose(rotation_from_euler(phi, 0.0, psi), rz(-(phi + psi)), atol=1e-15)


@settings(deadline=None)
@given(angles, st.floats(1e-3, math.pi - 1e-3), angles)
def test_euler_round_trip(phi, theta, psi):
    # Away from the poles the angles come back; each is an atan2 of entries with
    # rounding ~1e-16 and conditioning 1/sin(theta) <= 1e3, so 1e-12 rad.
    got = euler_from_rotation(rotation_from_euler(phi, theta, psi))
    assert abs(wrapped(got[0] - phi)) <= 1e-12
    assert abs(got[1] - theta) <= 1e-12
    assert abs(wrapped(got[2] - psi)) <= 1e-12


@settings(deadline=None)
@given(angles, st.one_of(polar, st.sampled_from([0.0, 1e-300, 1e-9, math.pi])), angles)
def test_euler_round_trip_reproduces_rotation_at_poles(phi, theta, psi):
    # At and near theta_p = 0 only phi + psi is defined; the matrix must still come back
    # (rounding, 1e-14) and the spin phase -(phi + psi) keeps full precision near 0.
    r = rotation_from_euler(phi, theta, psi)
    got = euler_from_rotation(r)
    assert np.abs(rotation_from_euler(*got) - r).max() <= 1e-14
    if theta < 1e-6:
        assert abs(wrapped(got[0] + got[2] - (phi + psi))) <= 1e-14
    if theta == 0.0:
        assert got[0] == 0.0 and got[1] == 0.0


quaternions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: sum(x * x for x in v) > 1e-6
)


@settings(deadline=None)
@given(quaternions, quaternions)
def test_quaternion_rotation_round_trip(a, b):
    qa, qb = np.array(a), np.array(b)
    ra = quaternion_to_rotation(qa)
    assert_rotation(ra)
    # Back to the normalised quaternion up to sign (rounding, 1e-14).
    back = rotation_to_quaternion(ra)
    unit = qa / np.linalg.norm(qa)
    assert min(np.abs(back - unit).max(), np.abs(back + unit).max()) <= 1e-14
    assert back[0] >= 0.0
    # Hamilton product composes rotations: R(a (x) b) = R(a) R(b) (rounding, 1e-14).
    aw, av, bw, bv = qa[0], qa[1:], qb[0], qb[1:]
    prod = np.concatenate([[aw * bw - av @ bv], aw * bv + bw * av + np.cross(av, bv)])
    assert np.abs(quaternion_to_rotation(prod) - ra @ quaternion_to_rotation(qb)).max() <= 1e-14


def test_rotations_are_vectorised_and_validate():
    rng = np.random.default_rng(7)
    phi, theta, psi = rng.uniform(-3, 3, (2, 5)), rng.uniform(0, 3, 5), rng.uniform(-3, 3, (2, 1))
    r = rotation_from_euler(phi, theta, psi)  # broadcast (2, 5), (5,), (2, 1)
    assert r.shape == (2, 5, 3, 3)
    q = rotation_to_quaternion(r)
    assert q.shape == (2, 5, 4)
    assert np.abs(quaternion_to_rotation(q) - r).max() <= 1e-14  # rounding
    assert all(a.shape == (2, 5) for a in euler_from_rotation(r))
    with pytest.raises(InputValueError, match=r"^rotation: expected orthonormal matrices \(\|R R\^T - 1\| <= 1e-6\), got 3$"):
        euler_from_rotation(2.0 * np.eye(3))
    with pytest.raises(InputShapeError, match=r"^q: expected shape \(\.\.\., 4\), got shape \(3,\)$"):
        quaternion_to_rotation(np.ones(3))
    with pytest.raises(InputValueError, match=r"^q: expected non-zero quaternions"):
        quaternion_to_rotation(np.zeros(4))
