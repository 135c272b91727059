"""The test mass's rotation in a scenario: spin and polhode phases, rates and attitude.

:class:`SpinMotion` turns the ``spin`` and ``testmass`` sections of a
:class:`~models.scenario.Scenario` into what the readout needs of the rotation:

* the precession and polhode rates ω_p and Ω_p of Eq. 3–4, from the observed spin
  frequency f = −(ω_p + Ω_p)/2π and the principal moments;
* the spin phase φ_s = −(φ_p + ψ_p) and the polhode phase φ_p at sample indices, linear in
  time (with a constant spin drift, which scales both rates alike), evaluated exactly on
  the integer sample index (:func:`models.phase.wrapped_phase`);
* where the readout follows the body's own motion rather than linear phases — the full
  model of a symmetric body with a polhode (damped, or undamped without spin drift) and the
  direct model — the torque-free (or damped) motion of a symmetric body
  (:class:`~models.rigidbody.SymmetricMotion`), or, for an asymmetric body (k3 > 0, direct
  model only), the Euler equations integrated chunk by chunk (:mod:`models.euler`);
* the true spin and polhode frequencies that a plant reports with its samples.
"""

from __future__ import annotations

import math

import numpy as np

from .euler import STEPS_PER_SPIN_PERIOD, initial_state, integrate_euler
from .phase import wrapped_phase
from .rigidbody import SymmetricMotion, principal_moments
from .rotations import euler_from_rotation, quaternion_to_rotation, rotation_from_euler
from .scenario import Scenario, ScenarioError
from .validation import fail

__all__ = ["SpinMotion"]


class SpinMotion:
    """Spin and polhode of the test mass in one scenario (Eq. 3–4).

    Parameters
    ----------
    scenario : Scenario

    Raises
    ------
    ScenarioError
        For a damped polhode with a spin drift, a damped asymmetric body, or a damped
        polhode with ``sensors.model = 'simplified'``.

    Attributes
    ----------
    sample_rate : float
        Sample rate fs [Hz].
    moments : tuple of float
        Principal moments (I1, I2, I3) [I1 = 1].
    precession_rate, polhode_rate : float
        ω_p and Ω_p of Eq. 3–4 [rad/s].
    spin_cycles, polhode_cycles : float
        Rates of φ_s and φ_p at t = 0 [cycles/sample].
    spin_drift, polhode_drift : float
        Their rates of change [cycles/sample²].
    symmetric_motion : SymmetricMotion or None
        The symmetric body's motion where the readout follows it (see the module notes);
        None where the phases are linear or the body is asymmetric.
    steady : bool
        The full model's undamped polhode of a symmetric body without spin drift: its
        phases are the torque-free motion's, linear in time.
    """

    def __init__(self, scenario: Scenario) -> None:
        sc = scenario
        self._spin = sc.spin
        fs = self.sample_rate = sc.sensors.sample_rate
        f = sc.spin.frequency
        theta = sc.spin.polhode_angle
        self.moments = principal_moments(sc.testmass.k1, sc.testmass.k3)
        i1, _, i3 = self.moments
        # Observed spin frequency f = −(ω_p + Ω_p)/2π with Ω_p = −(I3−I1)/I3 cosθ ω_p (Eq. 4).
        omega_p = -2.0 * math.pi * f / (1.0 - (i3 - i1) / i3 * math.cos(theta))
        big_omega_p = -(i3 - i1) / i3 * math.cos(theta) * omega_p
        self.precession_rate = omega_p
        self.polhode_rate = big_omega_p
        self.spin_cycles = f / fs
        self.polhode_cycles = big_omega_p / (2.0 * math.pi * fs)
        # A constant spin drift scales both rates alike.
        relative_drift = sc.spin.frequency_drift / f
        self.spin_drift = sc.spin.frequency_drift / fs**2
        self.polhode_drift = self.polhode_cycles * relative_drift / fs
        self.symmetric_motion: SymmetricMotion | None = None
        self._euler_state = None
        damped = sc.spin.polhode_damping_rate > 0
        # The full model of a symmetric body with a polhode and no spin drift: its phases are
        # the torque-free motion's, linear in time, and its lines are synthesised by sub-blocks
        # (models.damped_polhode) as for a damped polhode, with no θ_p-derivatives.
        steady = (sc.sensors.model == "full" and theta > 0 and sc.testmass.k3 == 0
                  and sc.spin.frequency_drift == 0)
        self.steady = steady and not damped
        if sc.sensors.model == "direct" or (damped and sc.sensors.model == "full") or steady:
            self._follow_body(sc, omega_p, damped)
        elif damped:
            fail("spin.polhode_damping_rate",
                 f"0 with sensors.model = '{sc.sensors.model}' (a damped polhode needs model 'full' or 'direct')",
                 sc.spin.polhode_damping_rate, ScenarioError)

    def _follow_body(self, sc: Scenario, omega_p: float, damped: bool) -> None:
        """The symmetric body's motion, or the asymmetric body's Euler state."""
        f = sc.spin.frequency
        theta = sc.spin.polhode_angle
        i1, _, i3 = self.moments
        psi0 = -sc.spin.initial_phase - sc.spin.polhode_phase
        if damped and sc.spin.frequency_drift != 0:
            fail("spin.frequency_drift", "0 with a damped polhode (torque-free motion)",
                 sc.spin.frequency_drift, ScenarioError)
        if sc.testmass.k3 > 0:
            # Asymmetric body: integrate the Euler equations chunk by chunk; the spin
            # frequency is then the angular speed |ω|/2π at t = 0.
            if damped:
                fail("spin.polhode_damping_rate", "0 for an asymmetric body (k3 > 0)",
                     sc.spin.polhode_damping_rate, ScenarioError)
            w0, q0 = initial_state(self.moments, 2 * math.pi * f, theta, phi_p=sc.spin.polhode_phase, psi_p=psi0)
            self._euler_state = (w0, q0)
            self._euler_substeps = max(1, math.ceil(STEPS_PER_SPIN_PERIOD * f / self.sample_rate))
        else:
            spin_rate = -omega_p * math.sqrt(math.sin(theta) ** 2 + (i1 / i3 * math.cos(theta)) ** 2)
            self.symmetric_motion = SymmetricMotion(i1=i1, i3=i3, spin_rate=spin_rate, theta0=theta,
                                                    damping_rate=sc.spin.polhode_damping_rate,
                                                    phi0=sc.spin.polhode_phase, psi0=psi0)

    # ------------------------------------------------------------------ linear phases
    def spin_phase(self, index: np.ndarray) -> np.ndarray:
        """Spin phase φ_s at sample indices, linear in time (with the drift), wrapped [rad]."""
        return wrapped_phase(index, self.spin_cycles, offset=self._spin.initial_phase / (2 * math.pi),
                             drift=self.spin_drift)

    def polhode_phase(self, index: np.ndarray) -> np.ndarray:
        """Polhode phase φ_p at sample indices, linear in time (with the drift), wrapped [rad]."""
        return wrapped_phase(index, self.polhode_cycles, offset=self._spin.polhode_phase / (2 * math.pi),
                             drift=self.polhode_drift)

    def phases(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(φ_s, φ_p) at sample indices, linear in time, wrapped [rad]."""
        return self.spin_phase(index), self.polhode_phase(index)

    def line_frequencies(self, n: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Frequency [Hz] of the line e^{−inφ_s + ijφ_p} at t = 0: −n f_s + j f_p."""
        fs = self.sample_rate
        return -n * self.spin_cycles * fs + j * self.polhode_cycles * fs

    # ------------------------------------------------------------------ truth
    def spin_frequency(self, t: np.ndarray) -> np.ndarray:
        """True spin frequency at times ``t`` (n,) [s], [Hz]."""
        sp = self._spin
        if self.symmetric_motion is not None and not self.steady:
            return self.symmetric_motion.spin_frequency(t)
        if sp.frequency_drift == 0:
            return np.full(t.size, float(sp.frequency))  # = f + 0·t
        return sp.frequency + sp.frequency_drift * t

    def polhode_frequency(self, t: np.ndarray, index: np.ndarray) -> np.ndarray:
        """True Ω_p/2π at times ``t`` [s] (sample indices ``index``), [Hz]."""
        if self.symmetric_motion is not None:
            return self.symmetric_motion.rates(t)[1] / (2 * math.pi)
        return (self.polhode_cycles + self.polhode_drift * index) * self.sample_rate

    # ------------------------------------------------------------------ the body itself
    def rotations(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Body-to-inertial rotations at the sample times ``t`` (n,) [s], (n, 3, 3), with the
        spin phase −(φ_p + ψ_p) and, for a symmetric body, the polhode phase φ_p, wrapped
        [rad]. An asymmetric body's Euler state advances by the n samples."""
        if self.symmetric_motion is not None:
            phi, theta, psi = self.symmetric_motion.angles(t)
            rotation = rotation_from_euler(phi, theta, psi)
            polhode = np.angle(np.exp(1j * phi))
        else:
            n = t.size
            w, q = self._euler_state
            sub = self._euler_substeps
            sol = integrate_euler(self.moments, w, q, duration=n / self.sample_rate,
                                  step=1.0 / (self.sample_rate * sub), output_every=sub)
            self._euler_state = (sol.omega_body[n], sol.q[n])
            rotation = quaternion_to_rotation(sol.q[:n])
            phi, _, psi = euler_from_rotation(rotation)
            polhode = None
        return rotation, np.angle(np.exp(-1j * (phi + psi))), polhode
