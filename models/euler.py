r"""Numerical integration of the torque-free Euler equations with the attitude quaternion (paper Sec. II).

Any rigid body, symmetric or not: ``I omega' = (I omega) x omega`` for the body angular
velocity and ``q' = q (x) (0, omega)/2`` for the body-to-inertial quaternion (frames and
conventions in :mod:`models.rotations`), by the 3-stage Gauss-Legendre method.  The
analytic symmetric body of Eq. 1-4 is :mod:`models.rigidbody`; the plant uses this module
for an asymmetric one (k3 > 0).

State arrays: ``x = [omega_1, omega_2, omega_3, q_w, q_x, q_y, q_z]`` with shape ``(7,)``;
histories are ``omega_body (n_time, 3)`` [rad/s] and ``q (n_time, 4)``.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rotations import (
    _quaternions,
    _stack_rows,
    quaternion_product,
    quaternion_to_rotation,
    rotation_from_euler,
    rotation_to_quaternion,
)
from .validation import (
    InputShapeError,
    fail,
    in_range,
    integer,
    non_negative,
    positive,
    real,
    real_array,
)

__all__ = ["STEPS_PER_SPIN_PERIOD", "EulerSolution", "initial_state", "integrate_euler", "torque_free_rhs"]

FloatArray = NDArray[np.float64]

#: Recommended Gauss-Legendre steps per spin period ``2 pi/|omega|`` (its errors are checked
#: by tests/test_rigidbody.py).
STEPS_PER_SPIN_PERIOD = 48

_EPS = float(np.finfo(float).eps)


def _moments(moments: ArrayLike) -> FloatArray:
    """Principal moments (3,) [kg m^2], checked: finite and > 0."""
    out = real_array("moments", moments, (3,), "kg m^2")
    if np.any(out <= 0.0):
        fail("moments", "moments > 0 [kg m^2]", out.tolist())
    return out


def initial_state(
    moments: ArrayLike, spin_rate: float, theta_p: float, *, phi_p: float = 0.0,
    psi_p: float = 0.0,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Body angular velocity and attitude with ``L`` along inertial ``+Z`` (Sec. II).

    Parameters
    ----------
    moments : array_like, shape (3,)
        Principal moments ``(I1, I2, I3)`` [kg m^2]; any body, symmetric or not.
    spin_rate : float
        Angular speed ``|omega|`` [rad/s], >= 0.
    theta_p : float
        Polhode angle between ``I3`` and ``L`` [rad], in ``[0, pi]``.
    phi_p, psi_p : float, optional
        Polhode and precession phases [rad].

    Returns
    -------
    omega_body : ndarray, shape (3,)
        ``L R^T e_Z / I`` [rad/s] with ``L`` chosen so that ``|omega| = spin_rate``; for
        ``I1 = I2`` this is Eq. 3, the state of :class:`SymmetricMotion` at ``t = 0``.
    q : ndarray, shape (4,)
        Quaternion of ``rotation_from_euler(phi_p, theta_p, psi_p)``.
    """
    inertia = _moments(moments)
    rate = non_negative("spin_rate", spin_rate, "rad/s")
    theta = in_range("theta_p", theta_p, 0.0, math.pi, "rad")
    phi, psi = real("phi_p", phi_p, "rad"), real("psi_p", psi_p, "rad")
    s = math.sin(theta)
    per_l = np.array([s * math.cos(phi), s * math.sin(phi), math.cos(theta)]) / inertia
    q = rotation_to_quaternion(rotation_from_euler(phi, theta, psi))
    return rate * per_l / np.linalg.norm(per_l), q


def torque_free_rhs(
    t: float, x: ArrayLike, u: ArrayLike | None = None, params: Mapping[str, Any] | None = None
) -> FloatArray:
    """``x' = [omega', q']`` of ``I omega' = (I omega) x omega``, ``q' = q (x) (0, omega)/2``.

    Signature of python-control's ``updfcn(t, x, u, params)``: `t` [s] and `u` are unused
    (autonomous, no torque), ``x = [omega_body [rad/s] (3), q (4)]``, and `params` must
    hold ``"moments"`` (3,) [kg m^2].  Returns shape (7,): ``[rad/s^2] * 3, [1/s] * 4``.
    """
    if params is None or "moments" not in params:
        fail("params", "a mapping with key 'moments'", params)
    i1, i2, i3 = _moments(params["moments"])
    state = real_array("x", x, (7,))
    w1, w2, w3 = state[:3]
    omega_dot = [(i2 - i3) / i1 * w2 * w3, (i3 - i1) / i2 * w3 * w1, (i1 - i2) / i3 * w1 * w2]
    return np.concatenate([omega_dot, 0.5 * quaternion_product(state[3:], np.array([0.0, w1, w2, w3]))])


@dataclass(frozen=True, eq=False)
class EulerSolution:
    """Sampled solution of the torque-free Euler equations (:func:`integrate_euler`).

    Attributes
    ----------
    times : ndarray, shape (n,)
        Output times from 0 [s].
    omega_body, q : ndarray, shapes (n, 3) and (n, 4)
        Body angular velocity [rad/s]; body-to-inertial quaternions (not renormalised).
    moments : ndarray, shape (3,)
        Principal moments [kg m^2].
    step : float
        Integration step used [s].
    """

    times: FloatArray
    omega_body: FloatArray
    q: FloatArray
    moments: FloatArray
    step: float

    def __post_init__(self) -> None:
        n = np.shape(self.times)[0] if np.ndim(self.times) == 1 else -1
        if n < 1 or np.shape(self.omega_body) != (n, 3) or np.shape(self.q) != (n, 4):
            fail("times, omega_body, q", "shapes (n,), (n, 3), (n, 4) with n >= 1",
                 f"{np.shape(self.times)}, {np.shape(self.omega_body)}, {np.shape(self.q)}", InputShapeError,
                 shown=True)

    @property
    def rotation(self) -> FloatArray:
        """Body-to-inertial matrices ``R(q)``, shape (n, 3, 3)."""
        return quaternion_to_rotation(self.q)

    @property
    def kinetic_energy(self) -> FloatArray:
        """``sum(I omega^2)/2`` [J], shape (n,)."""
        return 0.5 * np.einsum("i,ni->n", self.moments, self.omega_body**2)

    @property
    def angular_momentum_inertial(self) -> FloatArray:
        """``R(q) I omega`` [kg m^2/s], shape (n, 3); constant for the exact motion."""
        return np.einsum("nij,nj->ni", self.rotation, self.omega_body * self.moments)


_S15 = math.sqrt(15.0)
# Gauss-Legendre 3-stage Butcher tableau (order 6): nodes c, matrix A, weights b.
_GL_C = (0.5 - _S15 / 10.0, 0.5, 0.5 + _S15 / 10.0)
_GL_A = (
    (5.0 / 36.0, 2.0 / 9.0 - _S15 / 15.0, 5.0 / 36.0 - _S15 / 30.0),
    (5.0 / 36.0 + _S15 / 24.0, 2.0 / 9.0, 5.0 / 36.0 - _S15 / 24.0),
    (5.0 / 36.0 + _S15 / 30.0, 2.0 / 9.0 + _S15 / 15.0, 5.0 / 36.0),
)
_GL_B = (5.0 / 18.0, 4.0 / 9.0, 5.0 / 18.0)
_GL_A_ARRAY, _GL_B_ARRAY = np.array(_GL_A), np.array(_GL_B)
# Stage predictor: the derivative of the last step's collocation polynomial (the degree-2
# interpolant of its stage derivatives) evaluated at the next step's nodes, E_ij = l_j(1 + c_i).
_GL_E = tuple(
    tuple(math.prod((1.0 + ci - cm) / (cj - cm) for cm in _GL_C if cm != cj) for cj in _GL_C)
    for ci in _GL_C
)
_MAX_ITER = 60
_CHUNK = 4096  # steps per block of the vectorised attitude solve


def _predicted(k: tuple[float, ...]) -> tuple[float, ...]:
    """The next step's stage derivatives guessed from the last step's ``k = (k11, k12, …, k33)``:
    its collocation polynomial's derivative at the next nodes, ``E k``."""
    (e11, e12, e13), (e21, e22, e23), (e31, e32, e33) = _GL_E
    k11, k12, k13, k21, k22, k23, k31, k32, k33 = k
    return (e11 * k11 + e12 * k21 + e13 * k31, e11 * k12 + e12 * k22 + e13 * k32,
            e11 * k13 + e12 * k23 + e13 * k33,
            e21 * k11 + e22 * k21 + e23 * k31, e21 * k12 + e22 * k22 + e23 * k32,
            e21 * k13 + e22 * k23 + e23 * k33,
            e31 * k11 + e32 * k21 + e33 * k31, e31 * k12 + e32 * k22 + e33 * k32,
            e31 * k13 + e32 * k23 + e33 * k33)  # fmt: skip


def _iterated(
    alpha: tuple[float, float, float], ha: tuple[tuple[float, ...], ...], w: tuple[float, float, float],
    k: tuple[float, ...], tol: float,
) -> tuple[tuple[float, ...], tuple[float, ...], float, int]:  # fmt: skip
    """The stage equations of one step from ``omega = w``, iterated from the guess ``k`` until
    the change is below ``tol`` or no longer shrinks: the stage values ``u``, derivatives ``k``
    (both ``(x11, x12, …, x33)``), the last change and the iterations made."""
    a1, a2, a3 = alpha
    (ha11, ha12, ha13), (ha21, ha22, ha23), (ha31, ha32, ha33) = ha
    w1, w2, w3 = w
    k11, k12, k13, k21, k22, k23, k31, k32, k33 = k
    previous = math.inf
    for it in range(_MAX_ITER):
        u11 = w1 + ha11 * k11 + ha12 * k21 + ha13 * k31
        u12 = w2 + ha11 * k12 + ha12 * k22 + ha13 * k32
        u13 = w3 + ha11 * k13 + ha12 * k23 + ha13 * k33
        u21 = w1 + ha21 * k11 + ha22 * k21 + ha23 * k31
        u22 = w2 + ha21 * k12 + ha22 * k22 + ha23 * k32
        u23 = w3 + ha21 * k13 + ha22 * k23 + ha23 * k33
        u31 = w1 + ha31 * k11 + ha32 * k21 + ha33 * k31
        u32 = w2 + ha31 * k12 + ha32 * k22 + ha33 * k32
        u33 = w3 + ha31 * k13 + ha32 * k23 + ha33 * k33
        n11, n12, n13 = a1 * u12 * u13, a2 * u13 * u11, a3 * u11 * u12
        n21, n22, n23 = a1 * u22 * u23, a2 * u23 * u21, a3 * u21 * u22
        n31, n32, n33 = a1 * u32 * u33, a2 * u33 * u31, a3 * u31 * u32
        change = max(abs(n11 - k11), abs(n12 - k12), abs(n13 - k13), abs(n21 - k21),
                     abs(n22 - k22), abs(n23 - k23), abs(n31 - k31), abs(n32 - k32),
                     abs(n33 - k33))  # fmt: skip
        k11, k12, k13, k21, k22, k23 = n11, n12, n13, n21, n22, n23
        k31, k32, k33 = n31, n32, n33
        if change <= tol or not change < previous:  # converged, or at rounding level
            break
        previous = change
    return ((u11, u12, u13, u21, u22, u23, u31, u32, u33), (k11, k12, k13, k21, k22, k23, k31, k32, k33),
            change, it + 1)


def _omega_steps(
    alpha: tuple[float, float, float], state: list[float], n: int, h: float
) -> tuple[FloatArray, FloatArray]:
    """Advance Euler's equations ``n`` Gauss-Legendre steps in scalar float arithmetic.

    ``omega_i' = alpha_i omega_j omega_k`` with ``alpha = ((I2-I3)/I1, (I3-I1)/I2,
    (I1-I2)/I3)``.  `state` = ``[w1, w2, w3, c1, c2, c3, k11 .. k33, primed]`` (Kahan
    compensation ``c``, last stage derivatives ``k``) is updated in place.  The stage
    equations are iterated until the change is at rounding level (below 2 eps or no longer
    shrinking).  Returns the stage values (n, 3, 3) and ``omega`` after each step (n, 3).
    """
    a1, a2, a3 = alpha
    ha = tuple(tuple(h * a for a in row) for row in _GL_A)
    hb1, hb2, hb3 = (h * b for b in _GL_B)
    w1, w2, w3, c1, c2, c3 = state[:6]
    k, primed = tuple(state[6:15]), state[15]
    scale = max(abs(a1), abs(a2), abs(a3)) * (w1 * w1 + w2 * w2 + w3 * w3)  # ~ max |k|
    tol, floor = 2.0 * _EPS * scale, 1e3 * _EPS * scale
    stages, omegas = array("d"), array("d")
    push_stages, push_omega = stages.extend, omegas.extend
    for _ in range(n):
        if primed:
            k = _predicted(k)
        else:
            k = (a1 * w2 * w3, a2 * w3 * w1, a3 * w1 * w2) * 3
            primed = 1.0
        u, k, change, iterations = _iterated(alpha, ha, (w1, w2, w3), k, tol)
        if not change <= floor:  # stopped above rounding level (or NaN): diverging
            raise RuntimeError(
                f"Gauss-Legendre stage iteration does not converge (change {change:.3g} "
                f"after {iterations} iterations); reduce step (h = {h!r} s)"
            )
        push_stages(u)
        k11, k12, k13, k21, k22, k23, k31, k32, k33 = k
        # Compensated (Kahan) update: the rounding of w + dw does not accumulate.
        d1 = hb1 * k11 + hb2 * k21 + hb3 * k31 + c1
        d2 = hb1 * k12 + hb2 * k22 + hb3 * k32 + c2
        d3 = hb1 * k13 + hb2 * k23 + hb3 * k33 + c3
        y1, y2, y3 = w1 + d1, w2 + d2, w3 + d3
        c1, c2, c3 = d1 - (y1 - w1), d2 - (y2 - w2), d3 - (y3 - w3)
        w1, w2, w3 = y1, y2, y3
        push_omega((w1, w2, w3))
    state[:] = [w1, w2, w3, c1, c2, c3, *k, primed]
    as_array = np.frombuffer
    return as_array(stages, dtype=float).reshape(n, 3, 3), as_array(omegas).reshape(n, 3)


def _attitude_increments(stages: FloatArray, h: float) -> FloatArray:
    """Per-step factors ``1 + D`` with ``q_{n+1} = q_n (x) (1 + D)``; D of shape (m, 4).

    Given the angular-velocity stages ``W_j``, the Gauss-Legendre stage equations of
    ``q' = q (x) (0, w)/2`` are linear: ``Q_i = q_n (x) (1 + X_i)`` with
    ``X_i = h/2 sum_j a_ij (1 + X_j) (x) (0, W_j)``, a 12 x 12 system per step solved
    directly (no iteration error).  Solving for the small ``X_i`` and ``D`` instead of
    ``1 + X_i`` keeps the rounding of the 1 -- the same every step for a steady spin, so
    a linear drift of ``|q|`` -- out of the result.
    """
    m = stages.shape[0]
    w1, w2, w3 = np.moveaxis(stages, -1, 0)
    zero = np.zeros_like(w1)
    # p (x) (0, W_j) = mw[:, j] @ p; shape (m, 3, 4, 4).  Its first column is (0, W_j).
    mw = _stack_rows((
        (zero, -w1, -w2, -w3), (w1, zero, w3, -w2), (w2, -w3, zero, w1), (w3, w2, -w1, zero),
    ))  # fmt: skip
    pure = mw[..., 0]
    blocks = (-0.5 * h) * _GL_A_ARRAY[None, :, None, :, None] * np.swapaxes(mw, 1, 2)[:, None]
    matrix = blocks.reshape(m, 12, 12) + np.eye(12)
    rhs = (0.5 * h) * np.einsum("ij,mjr->mir", _GL_A_ARRAY, pure).reshape(m, 12, 1)
    x = np.linalg.solve(matrix, rhs)[..., 0].reshape(m, 3, 4)
    return (0.5 * h) * (_GL_B_ARRAY @ pure + np.einsum("j,mjrc,mjc->mr", _GL_B_ARRAY, mw, x))


def _prefix_products(d: FloatArray) -> FloatArray:
    """``(1 + d_0) (x) ... (x) (1 + d_k) - 1`` for every k, by a log-depth scan."""
    out = d.copy()
    shift = 1
    while shift < out.shape[0]:
        early, late = out[:-shift], out[shift:]
        out[shift:] = early + late + quaternion_product(early, late)
        shift *= 2
    return out


def integrate_euler(
    moments: ArrayLike, omega_body0: ArrayLike, q0: ArrayLike, *, duration: float,
    step: float, output_every: int = 1,
) -> EulerSolution:  # fmt: skip
    """Integrate the torque-free Euler equations with the attitude quaternion (Sec. II).

    ``I omega' = (I omega) x omega``, ``q' = q (x) (0, omega)/2``, by the 3-stage
    Gauss-Legendre implicit Runge-Kutta method (order 6, symmetric).  Its quadratic
    invariants -- energy, ``|I omega|^2``, ``|q|^2`` -- hold to rounding: the angular-velocity
    stages are iterated to rounding level, then the attitude stages (linear once those are
    known) solved directly.  The inertial ``L = R(q) I omega`` is cubic; its error is a
    bounded ``O(h^6)`` oscillation (the method's modified equations conserve an inertial
    vector ``O(h^6)`` from ``L``), without drift.

    Parameters
    ----------
    moments : array_like, shape (3,)
        Principal moments ``(I1, I2, I3)`` [kg m^2].
    omega_body0 : array_like, shape (3,)
        Body angular velocity at ``t = 0`` [rad/s].
    q0 : array_like, shape (4,)
        Body-to-inertial quaternion at ``t = 0`` (scalar first).
    duration : float
        Integration time [s], > 0.
    step : float
        Largest step [s]; the step used is ``duration / ceil(duration / step)``.
        Recommended: ``2 pi/|omega| / STEPS_PER_SPIN_PERIOD``, 1/48 spin period.
    output_every : int, optional
        Keep ``t = 0`` and every ``output_every``-th step.

    Returns
    -------
    EulerSolution
        ``times (n,)`` [s], ``omega_body (n, 3)`` [rad/s], ``q (n, 4)``.

    Raises
    ------
    ValueError, TypeError
        For bad shapes, types or values of the arguments.
    RuntimeError
        If the stage iteration diverges (step far too large).

    Notes
    -----
    Phases drift linearly: the quaternion turns at ``|omega|/2`` and the Pade(3,3) phase
    error is ``x^7/100800`` per step, ``x = h|omega|/2``, i.e. ``(2 pi)^7/(6.45e6 N^6)`` rad
    per spin period for N steps.  The angular-velocity stages run in scalar Python floats,
    the attitude stages vectorised, in blocks of steps.
    """
    inertia = _moments(moments)
    omega0 = real_array("omega_body0", omega_body0, (3,), "rad/s")
    quat0 = _quaternions(real_array("q0", q0, (4,)), "q0")
    duration, step = positive("duration", duration, "s"), positive("step", step, "s")
    every = integer("output_every", output_every, minimum=1)
    n_steps = max(1, math.ceil(duration / step * (1.0 - 1e-12)))
    h = duration / n_steps
    omega_out, q_out = _stepped(inertia, omega0, quat0, n_steps, h, every)
    return EulerSolution(np.arange(omega_out.shape[0]) * (every * h), omega_out, q_out, inertia.copy(), h)


def _stepped(inertia: FloatArray, omega0: FloatArray, quat0: FloatArray, n_steps: int, h: float,
             every: int) -> tuple[FloatArray, FloatArray]:
    """``omega_body`` and ``q`` at ``t = 0`` and after every ``every``-th of ``n_steps`` steps of
    ``h``, block by block: the angular velocity stepped, then the attitude of the block."""
    i1, i2, i3 = map(float, inertia)  # Python floats: the scalar loop is much slower on NumPy scalars
    alpha = ((i2 - i3) / i1, (i3 - i1) / i2, (i1 - i2) / i3)
    state = [*map(float, omega0), *([0.0] * 13)]
    n_out = n_steps // every + 1
    omega_out, q_out = np.empty((n_out, 3)), np.empty((n_out, 4))
    omega_out[0], q_out[0] = omega0, quat0
    q_now, done = quat0, 0
    while done < n_steps:
        m = min(_CHUNK, n_steps - done)
        stages, omegas = _omega_steps(alpha, state, m, h)
        qs = q_now + quaternion_product(q_now, _prefix_products(_attitude_increments(stages, h)))
        first = (-(done + 1)) % every  # index in this block of the first kept step
        start, count = (done + 1 + first) // every, len(range(first, m, every))
        omega_out[start : start + count] = omegas[first::every]
        q_out[start : start + count] = qs[first::every]
        q_now, done = qs[-1], done + m
    return omega_out, q_out
