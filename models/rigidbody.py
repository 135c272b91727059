r"""Torque-free rigid-body motion of the MGRS test mass (paper Sec. II, III and VI).

Frames and the Euler-angle convention are those of :mod:`models.rotations`; the numerical
integration of the Euler equations for any body is :mod:`models.euler`.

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

"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validation import fail, in_range, non_negative, positive, real, real_array

__all__ = ["SymmetricMotion", "approximate_polhode_rate", "principal_moments", "ratio_k2", "symmetric_rates"]

FloatArray = NDArray[np.float64]


def _ratios(k1: float, k3: float) -> tuple[float, float]:
    """The difference ratios, checked: k1 <= 1 is the triangle inequality I3 <= I1 + I2."""
    return (in_range("k1", k1, 0.0, 1.0, "1", low_open=True),
            in_range("k3", k3, 0.0, 1.0, "1", high_open=True))


def _symmetric_moments(i1: float, i3: float) -> tuple[float, float]:
    """I1 = I2 and I3 of a symmetric body, checked: I3 the largest moment, I3 <= I1 + I2."""
    i1 = positive("i1", i1, "kg m^2")
    return i1, in_range("i3", i3, i1, 2.0 * i1, "kg m^2")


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
    k1, k3 = _ratios(k1, k3)
    i1 = positive("i1", i1, "kg m^2")
    i3 = i1 * (1.0 + k1) / (1.0 - k3)
    return i1, i1 + k3 * i3, i3


def ratio_k2(k1: float, k3: float) -> float:
    """Third difference ratio ``k2 = (I1 - I3)/I2 = -(k1 + k3)/(1 + k1 k3)`` [1] (Eq. 1).

    Follows from ``k1 + k2 + k3 + k1 k2 k3 = 0``; `k1`, `k3` as in :func:`principal_moments`.
    """
    k1, k3 = _ratios(k1, k3)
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
    i1, i3 = _symmetric_moments(i1, i3)
    w, th = real_array("spin_rate", spin_rate, unit="rad/s"), real_array("theta_p", theta_p, unit="rad")
    if np.any(w < 0.0):
        fail("spin_rate", "values >= 0 [rad/s]", spin_rate)
    omega_p = -w / np.sqrt(np.sin(th) ** 2 + (i1 / i3 * np.cos(th)) ** 2)
    return omega_p, -(i3 - i1) / i3 * np.cos(th) * omega_p


def approximate_polhode_rate(spin_rate: ArrayLike, k1: float) -> FloatArray:
    """Polhode rate of a body spinning close to its ``I3`` axis, ``Omega_p ~ k1 omega_s`` (Eq. 2).

    The paper's design rule (Sec. II-III): ``k1 >= 0.1`` puts a 10 Hz spin's polhode above
    1 Hz.  For a symmetric body (``k3 = 0``) aligned with ``I3`` (``theta_p = 0``) Eq. 3-4
    give exactly ``Omega_p = (I3 - I1)/I1 omega_s = k1 omega_s``; :func:`symmetric_rates`
    gives the rate at any ``theta_p``.

    Parameters
    ----------
    spin_rate : array_like
        Angular speed ``omega_s`` [rad/s], >= 0.
    k1 : float
        ``(I3 - I2)/I1`` [1], in ``(0, 1]``.

    Returns
    -------
    ndarray
        ``Omega_p`` [rad/s], the shape of `spin_rate`.
    """
    k1 = in_range("k1", k1, 0.0, 1.0, "1", low_open=True)
    w = real_array("spin_rate", spin_rate, unit="rad/s")
    if np.any(w < 0.0):
        fail("spin_rate", "values >= 0 [rad/s]", spin_rate)
    return k1 * w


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
        i1, i3 = _symmetric_moments(self.i1, self.i3)
        gamma = non_negative("damping_rate", self.damping_rate, "1/s")
        upper = 0.5 * math.pi if gamma > 0.0 else math.pi
        for name, value in {
            "i1": i1, "i3": i3, "damping_rate": gamma,
            "spin_rate": positive("spin_rate", self.spin_rate, "rad/s"),
            "theta0": in_range("theta0", self.theta0, 0.0, upper, "rad"),
            "phi0": real("phi0", self.phi0, "rad"), "psi0": real("psi0", self.psi0, "rad"),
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
        tt = real_array("t", t, unit="s")
        if self.damping_rate > 0.0 and np.any(tt < 0.0):
            fail("t", "times >= 0 [s] for a damped polhode", f"min {float(tt.min())!r}", shown=True)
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
        """Spin phase ``phi_s = -(phi_p + psi_p)`` [rad] at times `t` [s] (Sec. VI, the angle of Eq. 19)."""
        phi, _, psi = self.angles(t)
        return -(phi + psi)

    def spin_frequency(self, t: ArrayLike) -> FloatArray:
        """Spin frequency ``-(omega_p + Omega_p)/2 pi`` [Hz] at times `t` [s] (Sec. VI)."""
        omega_p, big_omega_p = self.rates(t)
        return -(omega_p + big_omega_p) / (2.0 * math.pi)

