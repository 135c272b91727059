r"""Torque-free rigid-body motion of the MGRS test mass (paper Sec. II, III and VI).

Frames
------
* **Body frame**: origin at the test-mass (TM) mass centre, axes along the principal axes
  with moments :math:`I_1 \le I_2 \le I_3` [kg m^2]; :math:`I_1 = I_2` is the symmetric body
  of paper Sec. III (symmetric about :math:`I_3`).
* **Inertial frame**: origin at the TM mass centre, :math:`Z` along the conserved angular
  momentum :math:`\mathbf L` (paper Sec. II, Fig. 2b).

Attitude
--------
* Quaternions are scalar-first ``[w, x, y, z]`` and map body to inertial components,
  :math:`v_\mathrm{inertial} = R(q)\, v_\mathrm{body}`; the kinematics are
  :math:`\dot q = \tfrac12\, q \otimes (0, \boldsymbol\omega_\mathrm{body})`.
* The paper's Euler angles -- polhode phase :math:`\phi_p`, polhode angle :math:`\theta_p`,
  precession phase :math:`\psi_p` (Sec. II) -- are *passive* frame rotations: the inertial
  axes are obtained from the body axes by turning the frame by :math:`\phi_p` about
  :math:`I_3`, then by :math:`\theta_p` about the new :math:`y` axis, then by :math:`\psi_p`
  about the new :math:`z` axis.  Hence

  .. math:: R_{\mathrm{body}\to\mathrm{inertial}}
            = R_z(-\psi_p)\, R_y(-\theta_p)\, R_z(-\phi_p),

  with :math:`R_z, R_y` the ordinary active rotation matrices.  This is the convention for
  which the paper's Eq. 9 agrees with the standard Wigner D matrix,
  :math:`Y_{lm}(R^{-1}\mathbf r) = \sum_n Y_{ln}(\mathbf r)\, D^l_{nm}(R)`,
  :math:`D^l_{nm}(\alpha,\beta,\gamma) = e^{-in\alpha} d^l_{nm}(\beta) e^{-im\gamma}`, with
  :math:`(\alpha, \beta, \gamma) = (-\psi_p, -\theta_p, -\phi_p)`.  :math:`I_3` is at the
  angle :math:`\theta_p` from :math:`\mathbf L`, whose body-frame direction is
  :math:`(\sin\theta_p\cos\phi_p, \sin\theta_p\sin\phi_p, \cos\theta_p)`.
* With :math:`\theta_p = 0` the body turns about :math:`Z` by the spin phase
  :math:`\phi_s = -(\phi_p + \psi_p)` (Sec. VI, Eq. 19).

Symmetric body (Eq. 1-4)
------------------------
:math:`k_1 = (I_3 - I_2)/I_1`, :math:`k_2 = (I_1 - I_3)/I_2`, :math:`k_3 = (I_2 - I_1)/I_3`,
:math:`k_1 + k_2 + k_3 + k_1 k_2 k_3 = 0` (Eq. 1).  For :math:`I_1 = I_2` and angular speed
:math:`\omega_s = |\boldsymbol\omega|`, Eq. 3-4 give with this convention
:math:`\omega_p = \dot\psi_p = -[\sin^2\theta_p + (I_1\cos\theta_p/I_3)^2]^{-1/2}\,\omega_s
= -L/I_1` and :math:`\Omega_p = \dot\phi_p = -(I_3 - I_1)/I_3\,\cos\theta_p\,\omega_p
= L\cos\theta_p\,(I_3 - I_1)/(I_1 I_3)`.  As :math:`\theta_p \to 0`,
:math:`\omega_p + \Omega_p = -\omega_s` (Sec. VI); the spin frequency seen in sensor data
is :math:`-(\omega_p + \Omega_p)/2\pi` [Hz].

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

__all__ = [
    "principal_moments", "ratio_k2", "symmetric_rates", "SymmetricMotion",
    "rotation_from_euler", "euler_from_rotation", "quaternion_to_rotation",
    "rotation_to_quaternion", "initial_state", "torque_free_rhs", "EulerSolution",
    "integrate_euler", "STEPS_PER_SPIN_PERIOD",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: Recommended Gauss-Legendre steps per spin period ``2 pi/|omega|``; the errors it gives
#: are listed in :func:`integrate_euler`.
STEPS_PER_SPIN_PERIOD = 48

_EPS = float(np.finfo(float).eps)

# --- Input checks


def _finite(name: str, value: float, unit: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number [{unit}], got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite [{unit}], got {value!r}")
    return out


def _positive(name: str, value: float, unit: str) -> float:
    out = _finite(name, value, unit)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0 {unit}, got {value!r}")
    return out


def _check_ratios(k1: float, k3: float) -> tuple[float, float]:
    k1, k3 = _finite("k1", k1, "1"), _finite("k3", k3, "1")
    # k1 <= 1 is the triangle inequality I3 <= I1 + I2 of a rigid body (I2 = I3 - k1 I1).
    if not 0.0 < k1 <= 1.0:
        raise ValueError(f"k1 = (I3 - I2)/I1 must be in (0, 1] (I2 < I3 <= I1 + I2), got {k1!r}")
    if not 0.0 <= k3 < 1.0:
        raise ValueError(f"k3 = (I2 - I1)/I3 must be in [0, 1) (I1 <= I2), got {k3!r}")
    return k1, k3


def _check_symmetric(i1: float, i3: float) -> tuple[float, float]:
    i1, i3 = _positive("i1", i1, "kg m^2"), _positive("i3", i3, "kg m^2")
    if not i1 <= i3 <= 2.0 * i1:
        raise ValueError(
            f"i3 must lie in [i1, 2 i1] = [{i1!r}, {2.0 * i1!r}] kg m^2 (I3 the largest "
            f"moment, I3 <= I1 + I2), got {i3!r}"
        )
    return i1, i3


def _moments(moments: ArrayLike) -> FloatArray:
    out = np.asarray(moments, dtype=float)
    if out.shape != (3,):
        raise ValueError(f"moments must have shape (3,) [kg m^2], got shape {out.shape}")
    if not np.all(np.isfinite(out)) or np.any(out <= 0.0):
        raise ValueError(f"moments must be finite and > 0 kg m^2, got {out.tolist()}")
    return out


def _theta_range(name: str, value: float, upper: float = math.pi) -> float:
    out = _finite(name, value, "rad")
    if not 0.0 <= out <= upper:
        raise ValueError(f"{name} must be in [0, {upper:.6g}] rad, got {value!r}")
    return out


def _wrap(angle: FloatArray) -> FloatArray:
    """Wrap angles to [-pi, pi) [rad]."""
    return np.remainder(angle + np.pi, 2.0 * np.pi) - np.pi


def _stack_rows(rows: tuple[tuple[ArrayLike, ...], ...]) -> FloatArray:
    """Matrices (..., n_rows, n_cols) from rows of broadcast-compatible entries."""
    flat = np.broadcast_arrays(*(entry for row in rows for entry in row))
    return np.stack(flat, axis=-1).reshape(flat[0].shape + (len(rows), len(rows[0])))


# --- Eq. 1-4


def principal_moments(k1: float, k3: float, *, i1: float = 1.0) -> tuple[float, float, float]:
    """Principal moments ``(I1, I2, I3)`` [kg m^2] from the difference ratios (Eq. 1).

    Parameters
    ----------
    k1 : float
        ``(I3 - I2)/I1`` [1], in ``(0, 1]`` (``k1 <= 1`` is ``I3 <= I1 + I2``).
    k3 : float
        ``(I2 - I1)/I3`` [1], in ``[0, 1)``; 0 for a symmetric body.
    i1 : float, optional
        Smallest moment ``I1`` [kg m^2], > 0.

    Returns
    -------
    tuple of float
        ``(I1, I2, I3)`` [kg m^2], ``I1 <= I2 < I3``: ``I3 = I1 (1 + k1)/(1 - k3)``,
        ``I2 = I1 + k3 I3``.  ValueError if a ratio or `i1` is out of range.
    """
    k1, k3 = _check_ratios(k1, k3)
    i1 = _positive("i1", i1, "kg m^2")
    i3 = i1 * (1.0 + k1) / (1.0 - k3)
    return i1, i1 + k3 * i3, i3


def ratio_k2(k1: float, k3: float) -> float:
    """Third difference ratio ``k2 = (I1 - I3)/I2 = -(k1 + k3)/(1 + k1 k3)`` [1] (Eq. 1).

    Follows from ``k1 + k2 + k3 + k1 k2 k3 = 0``; `k1`, `k3` as in :func:`principal_moments`.
    """
    k1, k3 = _check_ratios(k1, k3)
    return -(k1 + k3) / (1.0 + k1 * k3)


def symmetric_rates(
    spin_rate: ArrayLike, theta_p: ArrayLike, i1: float, i3: float
) -> tuple[FloatArray, FloatArray]:
    """Precession and polhode rates of a torque-free symmetric body (Eq. 3-4).

    Parameters
    ----------
    spin_rate : array_like
        Angular speed ``omega_s = |omega|`` [rad/s], >= 0.
    theta_p : array_like
        Polhode angle between ``I3`` and ``L`` [rad]; broadcast with `spin_rate`.
    i1, i3 : float
        Moments ``I1 = I2`` and ``I3`` [kg m^2], ``I1 <= I3 <= 2 I1``.

    Returns
    -------
    omega_p, Omega_p : ndarray
        Precession rate ``psi_p'`` (Eq. 3) and polhode rate ``phi_p'`` (Eq. 4) [rad/s].

    Raises
    ------
    ValueError
        For negative or non-finite `spin_rate`, non-finite `theta_p`, or bad moments.
    """
    i1, i3 = _check_symmetric(i1, i3)
    w, th = np.asarray(spin_rate, dtype=float), np.asarray(theta_p, dtype=float)
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError(f"spin_rate must be finite and >= 0 rad/s, got {spin_rate!r}")
    if not np.all(np.isfinite(th)):
        raise ValueError(f"theta_p must be finite [rad], got {theta_p!r}")
    omega_p = -w / np.sqrt(np.sin(th) ** 2 + (i1 / i3 * np.cos(th)) ** 2)
    return omega_p, -(i3 - i1) / i3 * np.cos(th) * omega_p


# --- Analytic symmetric body with polhode damping


@dataclass(frozen=True)
class SymmetricMotion:
    r"""Analytic motion of a torque-free symmetric body, optionally with polhode damping.

    The polhode angle decays as ``theta_p(t) = theta0 exp(-damping_rate t)`` while the
    angular momentum ``L`` stays constant (internal dissipation, paper Sec. II and V.B);
    the rates follow Eq. 3-4 at the instantaneous ``theta_p``: ``omega_p = -L/I1``
    (constant) and ``Omega_p(t) = L cos(theta_p(t)) (I3 - I1)/(I1 I3)``.  The slow
    ``theta_p'`` is left out of the angular velocity (``damping_rate << |Omega_p|``).
    The polhode phase is integrated exactly,
    :math:`\phi_p(t) = \phi_0 + \Omega_\infty t + \Delta\phi(t)`, with
    :math:`\Omega_\infty` = :attr:`phi_rate_final` and the bounded :math:`\Delta\phi` =
    :meth:`phi_excess` summed from

    .. math:: \int_0^t \left[\cos(\theta_0 e^{-\gamma s}) - 1\right] ds
              = \sum_{j\ge1} \frac{(-1)^j\theta_0^{2j}}{(2j)!}\,
                \frac{1 - e^{-2j\gamma t}}{2j\gamma}.

    Parameters
    ----------
    i1 : float
        Transverse moments ``I1 = I2`` [kg m^2], > 0.
    i3 : float
        Axial moment ``I3`` [kg m^2], ``i1 <= i3 <= 2 i1``.
    spin_rate : float
        Angular speed ``|omega|`` at ``t = 0`` [rad/s], > 0; fixes ``L`` through Eq. 3.
    theta0 : float
        Polhode angle at ``t = 0`` [rad], in ``[0, pi]``; ``[0, pi/2]`` when damped
        (dissipation drives ``theta_p`` to the nearer pole).
    damping_rate : float, optional
        Polhode decay rate ``gamma`` [1/s], >= 0 (default 0: constant ``theta_p``).
    phi0, psi0 : float, optional
        Polhode and precession phases at ``t = 0`` [rad].

    Notes
    -----
    Methods take times `t` [s] (arrays; >= 0 when damped).  Phases grow like
    ``|omega_p| t``: ~6e6 rad at 1e5 s and 10 Hz, resolved by a double to ~1e-9 rad; for
    more, use the linear rates :attr:`psi_rate`, :attr:`phi_rate_final` and
    :meth:`phi_excess` separately.
    """

    i1: float
    i3: float
    spin_rate: float
    theta0: float
    damping_rate: float = 0.0
    phi0: float = 0.0
    psi0: float = 0.0

    def __post_init__(self) -> None:
        i1, i3 = _check_symmetric(self.i1, self.i3)
        gamma = _finite("damping_rate", self.damping_rate, "1/s")
        if gamma < 0.0:
            raise ValueError(f"damping_rate must be >= 0 1/s, got {self.damping_rate!r}")
        upper = 0.5 * math.pi if gamma > 0.0 else math.pi
        for name, value in {
            "i1": i1, "i3": i3, "damping_rate": gamma,
            "spin_rate": _positive("spin_rate", self.spin_rate, "rad/s"),
            "theta0": _theta_range("theta0", self.theta0, upper),
            "phi0": _finite("phi0", self.phi0, "rad"), "psi0": _finite("psi0", self.psi0, "rad"),
        }.items():  # fmt: skip
            object.__setattr__(self, name, value)

    @property
    def angular_momentum(self) -> float:
        """Magnitude ``L`` of the (conserved) angular momentum [kg m^2/s] (Eq. 3)."""
        s, c = math.sin(self.theta0), math.cos(self.theta0)
        return self.i1 * self.spin_rate / math.sqrt(s * s + (self.i1 / self.i3 * c) ** 2)

    @property
    def psi_rate(self) -> float:
        """Precession rate ``omega_p = psi_p' = -L/I1`` [rad/s], constant (Eq. 3)."""
        return -self.angular_momentum / self.i1

    @property
    def _phi_scale(self) -> float:
        """``L (I3 - I1)/(I1 I3)`` [rad/s], so that ``Omega_p = _phi_scale cos(theta_p)``."""
        return self.angular_momentum * (self.i3 - self.i1) / (self.i1 * self.i3)

    @property
    def phi_rate_final(self) -> float:
        """Linear part of ``phi_p`` [rad/s]: ``Omega_p`` at ``theta_p -> 0`` when damped,
        else the constant ``Omega_p`` (Eq. 4)."""
        if self.damping_rate > 0.0:
            return self._phi_scale
        return self._phi_scale * math.cos(self.theta0)

    def _times(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(tt)):
            raise ValueError(f"t must be finite [s], got {t!r}")
        if self.damping_rate > 0.0 and np.any(tt < 0.0):
            raise ValueError(f"t must be >= 0 s for a damped polhode, got min {tt.min()!r}")
        return tt

    def theta(self, t: ArrayLike) -> FloatArray:
        """Polhode angle ``theta_p(t) = theta0 exp(-gamma t)`` [rad] at times `t` [s]."""
        return self.theta0 * np.exp(-self.damping_rate * self._times(t))

    def rates(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(omega_p, Omega_p)`` [rad/s] at times `t` [s] (Eq. 3-4 at ``theta_p(t)``)."""
        th = self.theta(t)
        return np.full_like(th, self.psi_rate), self._phi_scale * np.cos(th)

    def phi_excess(self, t: ArrayLike) -> FloatArray:
        """``phi_p(t) - phi0 - phi_rate_final t`` [rad] at times `t` [s]: 0 undamped,
        else bounded by ``|Omega_p(0) - phi_rate_final| / gamma``; summed to 1e-18."""
        tt = self._times(t)
        gamma, x2 = self.damping_rate, self.theta0**2
        total = np.zeros_like(tt)
        if gamma == 0.0 or x2 == 0.0:
            return total
        coeff = 1.0
        for j in range(1, 200):
            coeff *= -x2 / ((2 * j - 1) * (2 * j))  # (-1)^j theta0^(2j) / (2j)!
            total += coeff * (-np.expm1(-2.0 * j * gamma * tt)) / (2.0 * j * gamma)
            if abs(coeff) < 0.5e-18 * x2:  # later terms have smaller time factors too
                break
        return self._phi_scale * total

    def angles(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Euler angles ``(phi_p, theta_p, psi_p)`` [rad], unwrapped, at times `t` [s]."""
        tt = self._times(t)
        phi = self.phi0 + self.phi_rate_final * tt + self.phi_excess(tt)
        return phi, self.theta(tt), self.psi0 + self.psi_rate * tt

    def spin_phase(self, t: ArrayLike) -> FloatArray:
        """Spin phase ``phi_s = -(phi_p + psi_p)`` [rad] at times `t` [s] (Sec. VI)."""
        phi, _, psi = self.angles(t)
        return -(phi + psi)

    def spin_frequency(self, t: ArrayLike) -> FloatArray:
        """Spin frequency ``-(omega_p + Omega_p)/2 pi`` [Hz] at times `t` [s] (Sec. VI)."""
        omega_p, big_omega_p = self.rates(t)
        return -(omega_p + big_omega_p) / (2.0 * math.pi)


# --- Rotations


def rotation_from_euler(phi_p: ArrayLike, theta_p: ArrayLike, psi_p: ArrayLike) -> FloatArray:
    """Body-to-inertial matrix ``R = Rz(-psi_p) Ry(-theta_p) Rz(-phi_p)`` (Sec. II).

    Parameters
    ----------
    phi_p, theta_p, psi_p : array_like
        Polhode phase, polhode angle and precession phase [rad]; broadcast together.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R`` with ``v_inertial = R @ v_body`` (passive angles, see the module notes).
    """
    ca, sa = np.cos(psi_p), -np.sin(psi_p)
    cb, sb = np.cos(theta_p), -np.sin(theta_p)
    cc, sc = np.cos(phi_p), -np.sin(phi_p)
    return _stack_rows((
        (ca * cb * cc - sa * sc, -ca * cb * sc - sa * cc, ca * sb),
        (sa * cb * cc + ca * sc, -sa * cb * sc + ca * cc, sa * sb),
        (-sb * cc, sb * sc, cb),
    ))  # fmt: skip


def _matrices(rotation: ArrayLike) -> FloatArray:
    r = np.asarray(rotation, dtype=float)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("rotation must be finite")
    err = np.abs(r @ np.swapaxes(r, -1, -2) - np.eye(3)).max(initial=0.0)
    if err > 1e-6:
        raise ValueError(f"rotation must be orthonormal (|R R^T - 1| <= 1e-6), got {err:.3g}")
    return r


def euler_from_rotation(rotation: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The paper's Euler angles of a body-to-inertial rotation matrix (Sec. II).

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Orthonormal ``R`` with ``v_inertial = R @ v_body``.

    Returns
    -------
    phi_p, theta_p, psi_p : ndarray, shape (...)
        ``phi_p``, ``psi_p`` in ``[-pi, pi)`` and ``theta_p`` in ``[0, pi]`` [rad].

    Raises
    ------
    ValueError
        If `rotation` is not finite, orthonormal matrices of shape (..., 3, 3).

    Notes
    -----
    ``phi_p = atan2(R32, R31)`` is the azimuth of ``L`` in the body frame (0 when
    ``sin theta_p = 0``).  Near ``theta_p = 0`` only ``phi_p + psi_p`` is defined; it comes
    from the well-conditioned ``atan2(R21 - R12, R11 + R22) = -(phi_p + psi_p)``, so the
    spin phase (Sec. VI) keeps full precision and :func:`rotation_from_euler` of the result
    gives back `rotation` to rounding for every ``theta_p``.  Near ``theta_p = pi`` the
    difference ``atan2(-(R12 + R21), R22 - R11) = phi_p - psi_p`` is used likewise.
    """
    r = _matrices(rotation)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = np.moveaxis(r, (-2, -1), (0, 1))
    theta = np.arctan2(0.5 * (np.hypot(r31, r32) + np.hypot(r13, r23)), r33)
    has_azimuth = np.hypot(r31, r32) > 0.0
    phi = np.where(has_azimuth, np.arctan2(r32, np.where(has_azimuth, r31, 1.0)), 0.0)
    psi = np.where(
        r33 >= 0.0,
        -np.arctan2(r21 - r12, r11 + r22) - phi,
        phi - np.arctan2(-(r12 + r21), r22 - r11),
    )
    return phi[()], theta, _wrap(psi)[()]


def _quaternions(q: ArrayLike, name: str = "q") -> FloatArray:
    out = np.asarray(q, dtype=float)
    if out.ndim < 1 or out.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (..., 4), got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite")
    if np.any(np.einsum("...i,...i->...", out, out) == 0.0):
        raise ValueError(f"{name} must be non-zero (scalar-first [w, x, y, z])")
    return out


def quaternion_to_rotation(q: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(q)`` of scalar-first quaternions ``[w, x, y, z]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Body-to-inertial quaternions; non-unit ones are normalised (homogeneous form).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R`` with ``R @ v_body = v_inertial``, the vector part of ``q (0, v_body) q*``.
    """
    w, x, y, z = np.moveaxis(_quaternions(q), -1, 0)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return _stack_rows((
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    ))  # fmt: skip


def rotation_to_quaternion(rotation: ArrayLike) -> FloatArray:
    """Unit quaternions ``[w, x, y, z]`` with ``w >= 0`` of rotation matrices.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Orthonormal body-to-inertial matrices.

    Returns
    -------
    ndarray, shape (..., 4)
        ``q`` with ``quaternion_to_rotation(q) == rotation`` to rounding.

    Notes
    -----
    Shepperd's method: candidate ``i`` is ``4 q_i q``; the one with the largest ``4 q_i^2``
    (from the trace and the diagonal) is normalised, so nothing small is divided by.
    """
    r = _matrices(rotation)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = np.moveaxis(r, (-2, -1), (0, 1))
    candidates = _stack_rows((
        (1.0 + r11 + r22 + r33, r32 - r23, r13 - r31, r21 - r12),
        (r32 - r23, 1.0 + r11 - r22 - r33, r12 + r21, r13 + r31),
        (r13 - r31, r12 + r21, 1.0 - r11 + r22 - r33, r23 + r32),
        (r21 - r12, r13 + r31, r23 + r32, 1.0 - r11 - r22 + r33),
    ))  # fmt: skip
    pick = np.argmax(np.stack([r11 + r22 + r33, r11, r22, r33], axis=-1), axis=-1)
    q = np.take_along_axis(candidates, pick[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a (x) b`` of scalar-first quaternions, shapes (..., 4)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)  # fmt: skip


# --- Torque-free Euler equations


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
    rate = _finite("spin_rate", spin_rate, "rad/s")
    if rate < 0.0:
        raise ValueError(f"spin_rate must be >= 0 rad/s, got {spin_rate!r}")
    theta = _theta_range("theta_p", theta_p)
    phi, psi = _finite("phi_p", phi_p, "rad"), _finite("psi_p", psi_p, "rad")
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
        raise ValueError(f"params must be a mapping with key 'moments', got {params!r}")
    i1, i2, i3 = _moments(params["moments"])
    state = np.asarray(x, dtype=float)
    if state.shape != (7,):
        raise ValueError(f"x must have shape (7,), got shape {state.shape}")
    w1, w2, w3 = state[:3]
    omega_dot = [(i2 - i3) / i1 * w2 * w3, (i3 - i1) / i2 * w3 * w1, (i1 - i2) / i3 * w1 * w2]
    return np.concatenate([omega_dot, 0.5 * _quat_mul(state[3:], np.array([0.0, w1, w2, w3]))])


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
            raise ValueError(
                "times (n,), omega_body (n, 3) and q (n, 4) must agree, got shapes "
                f"{np.shape(self.times)}, {np.shape(self.omega_body)}, {np.shape(self.q)}"
            )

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
    (ha11, ha12, ha13), (ha21, ha22, ha23), (ha31, ha32, ha33) = (
        tuple(h * a for a in row) for row in _GL_A
    )
    hb1, hb2, hb3 = (h * b for b in _GL_B)
    (e11, e12, e13), (e21, e22, e23), (e31, e32, e33) = _GL_E
    w1, w2, w3, c1, c2, c3, k11, k12, k13, k21, k22, k23, k31, k32, k33, primed = state
    scale = max(abs(a1), abs(a2), abs(a3)) * (w1 * w1 + w2 * w2 + w3 * w3)  # ~ max |k|
    tol, floor = 2.0 * _EPS * scale, 1e3 * _EPS * scale
    stages, omegas = array("d"), array("d")
    push_stages, push_omega = stages.extend, omegas.extend
    for _ in range(n):
        if primed:
            k11, k21, k31 = (e11 * k11 + e12 * k21 + e13 * k31, e21 * k11 + e22 * k21
                             + e23 * k31, e31 * k11 + e32 * k21 + e33 * k31)  # fmt: skip
            k12, k22, k32 = (e11 * k12 + e12 * k22 + e13 * k32, e21 * k12 + e22 * k22
                             + e23 * k32, e31 * k12 + e32 * k22 + e33 * k32)  # fmt: skip
            k13, k23, k33 = (e11 * k13 + e12 * k23 + e13 * k33, e21 * k13 + e22 * k23
                             + e23 * k33, e31 * k13 + e32 * k23 + e33 * k33)  # fmt: skip
        else:
            k11 = k21 = k31 = a1 * w2 * w3
            k12 = k22 = k32 = a2 * w3 * w1
            k13 = k23 = k33 = a3 * w1 * w2
            primed = 1.0
        previous = math.inf
        for _it in range(_MAX_ITER):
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
        if not change <= floor:  # stopped above rounding level (or NaN): diverging
            raise RuntimeError(
                f"Gauss-Legendre stage iteration does not converge (change {change:.3g} "
                f"after {_it + 1} iterations); reduce step (h = {h!r} s)"
            )
        push_stages((u11, u12, u13, u21, u22, u23, u31, u32, u33))
        # Compensated (Kahan) update: the rounding of w + dw does not accumulate.
        d1 = hb1 * k11 + hb2 * k21 + hb3 * k31 + c1
        d2 = hb1 * k12 + hb2 * k22 + hb3 * k32 + c2
        d3 = hb1 * k13 + hb2 * k23 + hb3 * k33 + c3
        y1, y2, y3 = w1 + d1, w2 + d2, w3 + d3
        c1, c2, c3 = d1 - (y1 - w1), d2 - (y2 - w2), d3 - (y3 - w3)
        w1, w2, w3 = y1, y2, y3
        push_omega((w1, w2, w3))
    state[:] = [w1, w2, w3, c1, c2, c3, k11, k12, k13, k21, k22, k23, k31, k32, k33, primed]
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
        out[shift:] = early + late + _quat_mul(early, late)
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
    Errors at 48 steps per spin period over 1e4 spin periods with ``theta_p = 0.3 rad``
    (tests/test_rigidbody.py), relative: energy <= 3e-14 and ``|q|`` <= 1e-13 (rounding;
    ``|q|`` 2e-12 for an exactly symmetric body); inertial ``L`` vector 5e-13 for
    ``k1 = 0.1, k3 = 1e-3`` and 1.4e-11 for ``I = (1, 1.5, 2)``, scaling as ``h^6``
    (32 steps: 5e-12 and 1.7e-10).  Phases drift linearly: the quaternion turns at
    ``|omega|/2`` and the Pade(3,3) phase error is ``x^7/100800`` per step, ``x = h|omega|/2``,
    i.e. ``(2 pi)^7/(6.45e6 N^6)`` rad per spin period for N steps: 4.9e-12 rad at N = 48
    for a symmetric body (~2e-11 for ``I = (1, 1.5, 2)``, whose ``omega`` moves fast too).
    Cost ~10-20 us per step on one core (pure Python/NumPy).
    """
    inertia = _moments(moments)
    omega0 = np.asarray(omega_body0, dtype=float)
    if omega0.shape != (3,) or not np.all(np.isfinite(omega0)):
        raise ValueError(f"omega_body0 must be finite with shape (3,) [rad/s], got {omega0!r}")
    quat0 = _quaternions(q0, "q0")
    if quat0.shape != (4,):
        raise ValueError(f"q0 must have shape (4,), got shape {quat0.shape}")
    duration, step = _positive("duration", duration, "s"), _positive("step", step, "s")
    if isinstance(output_every, bool) or not isinstance(output_every, (int, np.integer)):
        raise TypeError(f"output_every must be an int, got {output_every!r}")
    if output_every < 1:
        raise ValueError(f"output_every must be >= 1, got {output_every!r}")
    every = int(output_every)
    n_steps = max(1, math.ceil(duration / step * (1.0 - 1e-12)))
    h = duration / n_steps

    i1, i2, i3 = map(float, inertia)  # Python floats: NumPy scalars are ~3x slower here
    alpha = ((i2 - i3) / i1, (i3 - i1) / i2, (i1 - i2) / i3)
    state = [*map(float, omega0), *([0.0] * 13)]
    n_out = n_steps // every + 1
    omega_out, q_out = np.empty((n_out, 3)), np.empty((n_out, 4))
    omega_out[0], q_out[0] = omega0, quat0
    q_now, done = quat0, 0
    while done < n_steps:
        m = min(_CHUNK, n_steps - done)
        stages, omegas = _omega_steps(alpha, state, m, h)
        qs = q_now + _quat_mul(q_now, _prefix_products(_attitude_increments(stages, h)))
        first = (-(done + 1)) % every  # index in this block of the first kept step
        start, count = (done + 1 + first) // every, len(range(first, m, every))
        omega_out[start : start + count] = omegas[first::every]
        q_out[start : start + count] = qs[first::every]
        q_now, done = qs[-1], done + m
    return EulerSolution(np.arange(n_out) * (every * h), omega_out, q_out, inertia.copy(), h)
