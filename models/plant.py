"""The MGRS plant: test mass, spin, sensors and noise, streamed sample by sample or in chunks.

:class:`Plant` turns a :class:`~models.scenario.Scenario` into sensor samples

    z^k(t_i) = F[p](t_i)·ŝ^k − F[shape lines](t_i) + n^k_i,

where the shape lines are the full (Eq. 11–12) or simplified (Eq. 20–21) model, F is the
analog anti-alias filter (applied exactly to each spin line through its response, and to
the MC motion p through its bilinear digital equivalent without prewarping, which matches
the analog filter at low frequency and so delays p by the stated DC group delay), and n^k is the sensor noise of the
sampled output (white at ``noise_asd``, optionally with a 1/f knee). Spacecraft attitude
angles α (the housing's small rotation vector [rad]) move the sensor directions and enter
to first order through the gradients of the line coefficients with respect to α (valid for
|α| ≪ 1/l_max).

Every random draw comes from ``numpy.random.SeedSequence(seed)``: children 0, 1, 2 (SFC64 bit generators) drive
the sensor noise, the drag-free residual and the attitude jitter; the shape has its own
``testmass.shape_seed``. Outputs depend only on the sample index, so any chunking of
``step`` gives bit-identical samples.
"""

from __future__ import annotations

import csv
import math
import warnings
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .antialias import AntiAliasFilter
from .damped_polhode import TAYLOR_ORDER, DampedLines, block_samples, block_terms
from .euler import STEPS_PER_SPIN_PERIOD, initial_state, integrate_euler
from .layouts import custom_layout, layout
from .noise import AttitudeJitter, DragFreeResidual, ScienceSignal, SensorNoise
from .phase import wrapped_phase
from .readout import (
    full_harmonics,
    full_output,
    inertial_frame,
    inertial_surface,
    mc_projection,
    polhode_band,
    rotate_about,
    simplified_harmonics,
    simplified_output,
)
from .rigidbody import SymmetricMotion, principal_moments
from .rotations import euler_from_rotation, quaternion_to_rotation, rotation_from_euler
from .scenario import Scenario, ScenarioError
from .scenario_toml import scenario_to_toml
from .synthesis import LineSeries, UniformSpinSynth
from .testmass import TestMassShape, degree_norm, rough_shape, shape_from_table
from .validation import InputError, fail, integer, real_array

__all__ = ["Plant", "PlantChunk", "build_shape", "sensor_direction", "sensor_directions"]

_ATTITUDE_STEP = 1e-6  # rad: central-difference step of the attitude gradients


@dataclass(frozen=True)
class PlantChunk:
    """Samples of one call to :meth:`Plant.step` (SI units).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s].
    z : ndarray, shape (n, K)
        Sensor outputs [m].
    p : ndarray, shape (n, 3)
        True MC motion [m].
    attitude : ndarray, shape (n, 3)
        Housing rotation vector [rad].
    spin_frequency : ndarray, shape (n,)
        True spin frequency [Hz].
    spin_phase : ndarray, shape (n,)
        True spin phase φ_s wrapped to [−π, π) [rad].
    polhode_phase, polhode_frequency : ndarray, shape (n,), or None
        True polhode phase φ_p wrapped to [−π, π) [rad] and Ω_p/2π [Hz] of a symmetric
        body with θ_p > 0; None otherwise.
    """

    time: np.ndarray
    z: np.ndarray
    p: np.ndarray
    attitude: np.ndarray
    spin_frequency: np.ndarray
    spin_phase: np.ndarray
    polhode_phase: np.ndarray | None = None
    polhode_frequency: np.ndarray | None = None


def build_shape(scenario: Scenario) -> TestMassShape:
    """The test-mass shape of a scenario: a table file or the seeded rough model."""
    tm = scenario.testmass
    if tm.shape_table:
        path = Path(tm.shape_table)
        if not path.is_absolute() and scenario.source:
            path = Path(scenario.source).parent / path
        try:
            with path.open(newline="") as fh:
                rows = [
                    tuple(float(x) for x in row)
                    for row in csv.reader(fh)
                    if row and not row[0].lstrip().startswith("#")
                ]
        except FileNotFoundError:
            fail("testmass.shape_table", "an existing CSV file", f"{path} (not found)", ScenarioError, shown=True)
        except ValueError as exc:
            fail("testmass.shape_table", "rows of numbers l, m, re, im", str(exc), ScenarioError, shown=True)
        try:
            return shape_from_table(rows, radius=tm.radius)
        except ValueError as exc:
            fail("testmass.shape_table", "a valid shape table", str(exc), ScenarioError, shown=True)
    # One shape per set of its parameters while any plant holds it: plants that differ only
    # in what does not change the shape (noise seeds and levels, layout, spin) share its
    # A_lm (16 MB at l = 1000). A TestMassShape is immutable.
    key = (tm.radius, tm.l_max, tm.mc_offset_rms, tm.shape_amplitude, tm.spectral_index, tm.shape_seed)
    shape = _SHAPES.get(key)
    if shape is None:
        shape = _SHAPES[key] = rough_shape(
            radius=tm.radius,
            l_max=tm.l_max,
            mc_offset_rms=tm.mc_offset_rms,
            shape_amplitude=tm.shape_amplitude,
            spectral_index=tm.spectral_index,
            rng=np.random.default_rng(tm.shape_seed),
        )
    return shape


#: the seeded rough shapes in use, by their parameters (see build_shape)
_SHAPES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


def sensor_direction(scenario: Scenario) -> np.ndarray:
    """Sensor unit vectors ŝ^k of a scenario in the housing frame, shape (K, 3) [1]."""
    s = scenario.sensors
    try:
        if s.layout == "custom":
            return custom_layout(np.array(s.sensor_direction, dtype=float))
        return layout(s.layout, s.count)
    except InputError as exc:
        raise ScenarioError("sensors.sensor_direction", exc.expected, exc.got) from None


def sensor_directions(scenario: Scenario) -> np.ndarray:
    """Deprecated spelling of :func:`sensor_direction` (the data format's name)."""
    warnings.warn("models.plant.sensor_directions is deprecated and will be removed in the next release; "
                  "use models.plant.sensor_direction",
                  DeprecationWarning, stacklevel=2)
    return sensor_direction(scenario)


class Plant:
    """Streaming MGRS plant for one scenario and seed.

    Parameters
    ----------
    scenario : Scenario
    seed : int, optional
        Seed of the noise, residual and jitter draws; default ``scenario.simulation.seed``.
    attitude_input : bool
        Prepare the attitude gradient terms even when the scenario has no jitter, so that
        attitude angles can be passed to :meth:`step` (an FMU input does this).

    Attributes
    ----------
    sample_rate : float
        Sample rate fs [Hz].
    n_sensors : int
        Number of sensors K [1].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k in the housing frame [1].
    shape : TestMassShape
        The test-mass shape A_lm [m].
    frame : ndarray, shape (3, 3)
        Housing-to-inertial rotation (inertial Z along the spin axis) [1].
    n_harmonics : int
        Highest spin harmonic kept [1].
    n_sidebands : int
        Polhode sidebands B kept on each side of a spin harmonic [1].
    precession_rate, polhode_rate : float
        ω_p and Ω_p of Eq. 3–4 [rad/s].
    """

    def __init__(self, scenario: Scenario, *, seed: int | None = None, attitude_input: bool = False) -> None:
        self.scenario = scenario
        self.seed = scenario.simulation.seed if seed is None else integer("seed", seed, minimum=0)
        s = scenario.sensors
        self.sample_rate = s.sample_rate
        self.sensor_direction = sensor_direction(scenario)
        self.n_sensors = self.sensor_direction.shape[0]
        self.shape = build_shape(scenario)
        self.frame = inertial_frame(np.array(scenario.spin.axis))
        self._dirs_inertial = self.sensor_direction @ self.frame.T
        aa = scenario.antialias
        self.antialias = AntiAliasFilter(aa.order, aa.cutoff, s.sample_rate) if aa.enabled else None
        self._setup_motion()
        self._with_attitude = attitude_input or scenario.attitude.jitter_asd > 0
        if s.model == "direct":
            self._series = None
            self.n_harmonics = self.shape.l_max
            self.n_sidebands = 0
        else:
            self._series = self._build_series()
        self._uniform = self._damped = None
        if self._series is not None and self._motion is not None:  # Eq. 11 along the polhode, by sub-blocks
            theta_rate = scenario.spin.polhode_damping_rate * scenario.spin.polhode_angle  # |θ_p'| at t = 0
            order = TAYLOR_ORDER if theta_rate > 0 else 0
            block = block_samples(self.shape, theta_rate, s.sample_rate, s.line_tolerance, order=order)
            terms = self._taylor_terms if theta_rate > 0 else self._steady_terms
            self._damped = DampedLines(self._motion, s.sample_rate, terms, block=block,
                                       tolerance=s.line_tolerance, order=order)
        elif self._series is not None and self._series.coefficients.shape[3] == 1 and self._spin_drift == 0:
            self._uniform = UniformSpinSynth(self._series, self._spin_cycles,
                                             scenario.spin.initial_phase / (2 * math.pi))
        children = np.random.SeedSequence(self.seed).spawn(3)
        rng_noise, rng_motion, rng_attitude = (np.random.Generator(np.random.SFC64(c)) for c in children)
        self._noise = SensorNoise(self.n_sensors, s.sample_rate, s.noise_asd,
                                  knee_frequency=s.noise_knee_frequency, rng=rng_noise)
        m = scenario.motion
        self._residual = (DragFreeResidual(s.sample_rate, m.residual_asd, m.residual_corner, rng=rng_motion)
                          if m.residual_asd > 0 else None)
        self._signal = (ScienceSignal(np.array([l.amplitude for l in m.signal]),
                                      np.array([l.frequency for l in m.signal]),
                                      np.array([l.phase for l in m.signal]))
                        if m.signal else None)
        self._jitter = (AttitudeJitter(s.sample_rate, scenario.attitude.jitter_asd,
                                       corner=scenario.attitude.jitter_corner, rng=rng_attitude)
                        if scenario.attitude.jitter_asd > 0 else None)
        # p is slow: it goes through the filter matched to the analog one at low frequency,
        # so it lags by the stated antialias_group_delay (analog, DC).
        self._p_filter = self.antialias.new_state(3, match="dc") if self.antialias else None
        # The direct model samples the unfiltered surface; its filter is the digital equivalent.
        self._direct_filter = (self.antialias.new_state(self.n_sensors)
                               if self.antialias and s.model == "direct" else None)
        self._index = 0

    # ------------------------------------------------------------------ set-up
    def _setup_motion(self) -> None:
        """Rates of the spin and polhode phases [cycles/sample] (Eq. 3–4)."""
        sc = self.scenario
        fs = sc.sensors.sample_rate
        f = sc.spin.frequency
        theta = sc.spin.polhode_angle
        self.moments = principal_moments(sc.testmass.k1, sc.testmass.k3)
        i1, _, i3 = self.moments
        # Observed spin frequency f = −(ω_p + Ω_p)/2π with Ω_p = −(I3−I1)/I3 cosθ ω_p (Eq. 4).
        omega_p = -2.0 * math.pi * f / (1.0 - (i3 - i1) / i3 * math.cos(theta))
        big_omega_p = -(i3 - i1) / i3 * math.cos(theta) * omega_p
        self.precession_rate = omega_p  # ω_p [rad/s]
        self.polhode_rate = big_omega_p  # Ω_p [rad/s]
        self._spin_cycles = f / fs
        self._polhode_cycles = big_omega_p / (2.0 * math.pi * fs)
        # A constant spin drift scales both rates alike.
        self._relative_drift = sc.spin.frequency_drift / f
        self._spin_drift = sc.spin.frequency_drift / fs**2
        self._polhode_drift = self._polhode_cycles * self._relative_drift / fs
        self._motion = None
        self._euler_state = None
        damped = sc.spin.polhode_damping_rate > 0
        # The full model of a symmetric body with a polhode and no spin drift: its phases are
        # the torque-free motion's, linear in time, and its lines are synthesised by sub-blocks
        # (models.damped_polhode) as for a damped polhode, with no θ_p-derivatives.
        steady = (sc.sensors.model == "full" and theta > 0 and sc.testmass.k3 == 0
                  and sc.spin.frequency_drift == 0)
        self._steady = steady and not damped
        if sc.sensors.model == "direct" or (damped and sc.sensors.model == "full") or steady:
            psi0 = -sc.spin.initial_phase - sc.spin.polhode_phase
            if damped and sc.spin.frequency_drift != 0:
                fail("spin.frequency_drift", "0 with a damped polhode (torque-free motion)",
                     sc.spin.frequency_drift, ScenarioError)
            if sc.testmass.k3 > 0:
                # Asymmetric body: integrate the Euler equations chunk by chunk; the spin
                # frequency is then the angular speed |ω|/2π at t = 0.
                if sc.spin.polhode_damping_rate > 0:
                    fail("spin.polhode_damping_rate", "0 for an asymmetric body (k3 > 0)",
                         sc.spin.polhode_damping_rate, ScenarioError)
                w0, q0 = initial_state(self.moments, 2 * math.pi * f, theta, phi_p=sc.spin.polhode_phase,
                                       psi_p=psi0)
                self._euler_state = (w0, q0)
                self._euler_substeps = max(1, math.ceil(STEPS_PER_SPIN_PERIOD * f / fs))
            else:
                spin_rate = -omega_p * math.sqrt(math.sin(theta) ** 2 + (i1 / i3 * math.cos(theta)) ** 2)
                self._motion = SymmetricMotion(i1=i1, i3=i3, spin_rate=spin_rate, theta0=theta,
                                               damping_rate=sc.spin.polhode_damping_rate,
                                               phi0=sc.spin.polhode_phase, psi0=psi0)
        elif damped:
            fail("spin.polhode_damping_rate",
                 f"0 with sensors.model = '{sc.sensors.model}' (a damped polhode needs model 'full' or 'direct')",
                 sc.spin.polhode_damping_rate, ScenarioError)

    def _line_frequencies(self, n: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Frequency [Hz] of the line e^{−inφ_s + ijφ_p}."""
        fs = self.sample_rate
        return -n * self._spin_cycles * fs + j * self._polhode_cycles * fs

    def _amplitude_bound(self) -> float:
        """Upper bound of any |H_n^k| [m]: Σ_l √(Σ_m |A_lm|²) √((2l+1)/4π)."""
        l = np.arange(self.shape.l_max + 1)
        return float(np.sum(degree_norm(self.shape) * np.sqrt((2 * l + 1) / (4 * np.pi))))

    def _harmonic_limit(self) -> int:
        """Highest n whose filtered line can exceed the tolerance, from the amplitude bound."""
        tol = self.scenario.sensors.line_tolerance
        l_max = self.shape.l_max
        if self.antialias is None:
            return l_max
        bound = self._amplitude_bound()
        n = np.arange(l_max + 1)
        gain = np.abs(self.antialias.response(n * self._spin_cycles * self.sample_rate))
        above = np.flatnonzero(gain * bound > tol)
        return int(above.max()) if above.size else 0

    def _coefficients(self, directions: np.ndarray, n_max: int, band: int) -> np.ndarray:
        """Unfiltered line coefficients (K, N+1, 2B+1) for inertial sensor directions."""
        theta = self.scenario.spin.polhode_angle
        if self.scenario.sensors.model == "simplified" or theta == 0.0:
            h = simplified_harmonics(self.shape, directions, n_max)
            out = np.zeros(h.shape + (2 * band + 1,), complex)
            out[..., band] = h
            return out
        return full_harmonics(self.shape, directions, n_max, theta, band=band)

    def _build_series(self) -> LineSeries:
        tol = self.scenario.sensors.line_tolerance
        theta = self.scenario.spin.polhode_angle
        n_limit = self._harmonic_limit()
        band = polhode_band(self.shape, n_limit, theta, tolerance=tol / 10) if theta > 0 else 0
        coeff = self._stacked(lambda dirs: self._coefficients(dirs, n_limit, band))  # (Q, K, N+1, J)
        n = np.arange(n_limit + 1)[:, None]
        j = np.arange(-band, band + 1)[None, :]
        if self.antialias is not None:
            coeff = coeff * self.antialias.response(self._line_frequencies(n, j))[None, None]
        # Drop harmonics and sidebands whose filtered lines all stay below the tolerance
        # (gradient terms judged at an attitude of 1 mrad).
        scale = np.array([1.0] + [1e-3] * (coeff.shape[0] - 1))[:, None, None, None]
        weight = np.where(n == 0, 1.0, 2.0)[None, None]
        big = np.abs(coeff) * scale * weight > tol
        keep_n = np.flatnonzero(big.any(axis=(0, 1, 3)))
        n_max = int(keep_n.max()) if keep_n.size else 0
        keep_j = np.flatnonzero(big.any(axis=(0, 1, 2)))
        b = int(np.max(np.abs(keep_j - band))) if keep_j.size else 0
        coeff = coeff[:, :, : n_max + 1, band - b: band + b + 1]
        self.n_harmonics = n_max
        self.n_sidebands = b
        self._line_coefficients = coeff
        return LineSeries(coeff)

    def _stacked(self, coefficients) -> np.ndarray:
        """``coefficients(directions)`` for the sensors and, with attitude, its gradients along
        the housing axes by central differences: stacked as (Q, ...)."""
        terms = [coefficients(self._dirs_inertial)]
        if self._with_attitude:
            eps = _ATTITUDE_STEP
            for a in range(3):
                axis = self.frame[:, a]  # housing axis a in inertial coordinates
                plus = coefficients(rotate_about(self._dirs_inertial, axis, eps))
                minus = coefficients(rotate_about(self._dirs_inertial, axis, -eps))
                terms.append((plus - minus) / (2 * eps))
        return np.stack(terms)

    def _taylor_terms(self, t: float, delta: float) -> np.ndarray:
        """The kept lines of the damped motion at θ_p(t) and their θ_p-derivatives, filtered
        along θ_p(t) ± delta (models.damped_polhode.block_terms)."""
        return block_terms(self.shape, self._stacked, self._motion, t, delta, self.n_harmonics, self.n_sidebands,
                           None if self.antialias is None else self.antialias.response)

    def _steady_terms(self, t: float, delta: float) -> np.ndarray:
        """The kept lines of the undamped motion, filtered (the ``terms`` of
        :class:`~models.damped_polhode.DampedLines` with no θ_p-derivative): (1, Q, S, N+1, 2B+1)."""
        return self._line_coefficients[None]

    @property
    def sensor_directions(self) -> np.ndarray:
        """Deprecated spelling of :attr:`sensor_direction`; warns, and goes in the next release."""
        warnings.warn("Plant.sensor_directions is deprecated and will be removed in the next release; "
                      "use Plant.sensor_direction", DeprecationWarning, stacklevel=2)
        return self.sensor_direction

    # ------------------------------------------------------------------ streaming
    @property
    def samples_done(self) -> int:
        """Number of samples produced so far [1]."""
        return self._index

    @property
    def time(self) -> float:
        """Time of the next sample [s]."""
        return self._index / self.sample_rate

    def phases(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spin phase φ_s and polhode phase φ_p at sample indices, wrapped [rad]."""
        if self._damped is not None:
            return self._damped.phases(index)
        sp = self.scenario.spin
        spin = wrapped_phase(index, self._spin_cycles, offset=sp.initial_phase / (2 * math.pi),
                             drift=self._spin_drift)
        polhode = wrapped_phase(index, self._polhode_cycles, offset=sp.polhode_phase / (2 * math.pi),
                                drift=self._polhode_drift)
        return spin, polhode

    def step(self, n_samples: int, *, p: np.ndarray | None = None,
             attitude: np.ndarray | None = None) -> PlantChunk:
        """The next ``n_samples`` samples.

        Parameters
        ----------
        n_samples : int
        p : ndarray of shape (n, 3), or callable, optional
            MC motion to use instead of the scenario's residual and signal [m]; a callable
            is called with the sample times (n,) [s] and returns (n, 3).
        attitude : ndarray, shape (n, 3), optional
            Housing rotation vector to use instead of the scenario's jitter [rad]; needs
            ``attitude_input=True`` or a scenario with jitter.

        Returns
        -------
        PlantChunk
        """
        n = integer("n_samples", n_samples, minimum=0)
        fs = self.sample_rate
        index = np.arange(self._index, self._index + n, dtype=np.int64)
        t = index / fs
        sp = self.scenario.spin
        series = self._series
        if series is not None:
            # Same numbers as self.phases(index); the polhode phase only where a series has sidebands.
            spin = wrapped_phase(index, self._spin_cycles, offset=sp.initial_phase / (2 * math.pi),
                                 drift=self._spin_drift)
        # MC motion
        if p is None:
            motion = self._residual.draw(n) if self._residual is not None else np.zeros((n, 3))
            if self._signal is not None:
                motion += self._signal.evaluate(t)
        else:
            motion = real_array("p", p(t) if callable(p) else p, (n, 3), "m")
        if attitude is None:
            att = self._jitter.draw(n) if self._jitter is not None else np.zeros((n, 3))
        else:
            att = real_array("attitude", attitude, (n, 3), "rad")
            if not self._with_attitude and np.any(att != 0):
                fail("attitude", "zeros unless Plant(..., attitude_input=True)", att)
        seen = self._p_filter.apply(motion) if self._p_filter is not None else motion
        gradients = att if self._with_attitude else None
        if self._damped is not None:  # Eq. 11 along the polhode, damped or not (models.damped_polhode)
            spin, polhode_arg = self._damped.phases(index)
            z = mc_projection(seen, self.sensor_direction)
            z -= self._damped.values(self._index, n, gradients)
        elif self._uniform is not None:  # Eq. 20 at a constant spin rate
            z = simplified_output(seen, self.sensor_direction, self._uniform.values(self._index, n), gradients)
        elif series is not None and series.coefficients.shape[3] > 1:  # Eq. 11 with polhode sidebands
            polhode_arg = wrapped_phase(index, self._polhode_cycles, offset=sp.polhode_phase / (2 * math.pi),
                                        drift=self._polhode_drift)
            z = full_output(seen, self.sensor_direction, series, spin, polhode_arg, gradients)
        elif series is not None:  # Eq. 20 (or Eq. 11 at θ_p = 0) with a drifting spin rate
            weights = None if gradients is None else np.concatenate([np.ones((n, 1)), gradients], axis=1)
            z = simplified_output(seen, self.sensor_direction, series.evaluate(spin, None, weights).T[None])
        else:  # Eq. 8 with the surface evaluated directly (Eq. 5 and 10)
            shape_part, spin = self._direct(t, att)
            z = mc_projection(seen, self.sensor_direction)
            z += shape_part
        z += self._noise.draw(n)
        self._index += n
        if self._motion is not None and not self._steady:
            freq = self._motion.spin_frequency(t)
        elif sp.frequency_drift == 0:
            freq = np.full(n, float(sp.frequency))  # = f + 0·t
        else:
            freq = sp.frequency + sp.frequency_drift * t
        polhode = polhode_freq = None
        if self.polhode_truth and self._damped is not None:
            polhode, polhode_freq = polhode_arg, self._motion.rates(t)[1] / (2 * math.pi)
        elif self.polhode_truth and self._motion is not None:  # direct model
            polhode, polhode_freq = np.angle(np.exp(1j * self._motion.angles(t)[0])), self._motion.rates(t)[1] / (2 * math.pi)
        elif self.polhode_truth:
            polhode, polhode_freq = self.phases(index)[1], (self._polhode_cycles + self._polhode_drift * index) * fs
        return PlantChunk(time=t, z=z, p=motion, attitude=att, spin_frequency=freq, spin_phase=spin,
                          polhode_phase=polhode, polhode_frequency=polhode_freq)

    @property
    def polhode_truth(self) -> bool:
        """Whether :meth:`step` gives the polhode phase and frequency: θ_p > 0, symmetric body."""
        return self.scenario.spin.polhode_angle > 0 and self.scenario.testmass.k3 == 0

    def sample_stepper(self, block: int = 1000) -> SampleStepper:
        """A one-sample-at-a-time view of :meth:`step` with p and attitude given per sample
        (see :class:`SampleStepper`)."""
        return SampleStepper(self, block)

    def _rotations(self, t: np.ndarray) -> np.ndarray:
        """Body-to-inertial rotations at the sample times, (n, 3, 3)."""
        if self._motion is not None:
            return rotation_from_euler(*self._motion.angles(t))
        n = t.size
        w, q = self._euler_state
        sub = self._euler_substeps
        sol = integrate_euler(self.moments, w, q, duration=n / self.sample_rate,
                              step=1.0 / (self.sample_rate * sub), output_every=sub)
        self._euler_state = (sol.omega_body[n], sol.q[n])
        return quaternion_to_rotation(sol.q[:n])

    def _direct(self, t: np.ndarray, att: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Shape part of z by direct evaluation of Eq. 5 in the body frame (slow), and the
        spin phase −(φ_p + ψ_p) of the motion, wrapped [rad]."""
        rot = self._rotations(t)
        dirs = np.broadcast_to(self.sensor_direction, (t.size,) + self.sensor_direction.shape)
        if np.any(att != 0):
            dirs = dirs + np.cross(att[:, None, :], dirs)
        out = -inertial_surface(self.shape, rot, dirs @ self.frame.T)
        if self._direct_filter is not None:
            out = self._direct_filter.apply(out)
        if self._motion is not None:
            phi, _, psi = self._motion.angles(t)
        else:
            phi, _, psi = euler_from_rotation(rot)
        return out, np.angle(np.exp(-1j * (phi + psi)))

    @property
    def metadata(self) -> dict[str, object]:
        """Scalar facts worth recording with the data [SI]."""
        sc = self.scenario
        meta: dict[str, object] = {
            "seed": self.seed,
            "shape_seed": sc.testmass.shape_seed,
            "sensor_model": sc.sensors.model,
            "noise_asd": sc.sensors.noise_asd,
            "spin_frequency_nominal": sc.spin.frequency,
            "spin_axis": np.asarray(sc.spin.axis, dtype=float),
            "polhode_angle": sc.spin.polhode_angle,
            "precession_rate": self.precession_rate,
            "polhode_rate": self.polhode_rate,
            "l_max": self.shape.l_max,
            "n_harmonics": self.n_harmonics,
            "n_sidebands": self.n_sidebands,
            "antialias_filter": "butterworth" if self.antialias else "none",
            "scenario": scenario_to_toml(sc),
        }
        if self.antialias is not None:
            meta.update(antialias_order=self.antialias.order, antialias_cutoff=self.antialias.cutoff,
                        antialias_group_delay=self.antialias.group_delay_at_dc())
        return meta


class SampleStepper:
    """:meth:`Plant.step` one sample at a time, with given p and attitude, faster.

    For the simplified model with constant spin (the :class:`~models.synthesis.UniformSpinSynth`
    path) everything that does not depend on the inputs — the spin lines and their attitude
    gradients, the sensor noise, the spin phase and frequency — is computed ahead for
    ``block`` samples at once; each call then only filters its p sample and combines, with
    the same operations as :meth:`Plant.step`, so the samples are bit-identical to it. Other
    models fall back to ``Plant.step(1, ...)``.
    """

    def __init__(self, plant: Plant, block: int = 1000) -> None:
        self.plant = plant
        self.block = max(1, int(block))
        self._fast = plant._uniform is not None and plant._with_attitude
        self._sections: list[tuple[float, ...]] | None = None
        self._pos = 0
        self._n = 0

    def _ahead(self) -> None:
        plant = self.plant
        n = self.block
        i0 = plant._index
        index = np.arange(i0, i0 + n, dtype=np.int64)
        sp = plant.scenario.spin
        self._spin = wrapped_phase(index, plant._spin_cycles, offset=sp.initial_phase / (2 * math.pi),
                                   drift=plant._spin_drift)
        self._lines = plant._uniform.values(i0, n)  # (Q, K, n)
        self._noise = plant._noise.draw(n)
        self._freq = float(sp.frequency)
        self._pos = 0
        self._n = n

    def step(self, p: np.ndarray, attitude: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Next sample: (z (K,), true spin phase [rad], true spin frequency [Hz])."""
        plant = self.plant
        if not self._fast:
            chunk = plant.step(1, p=np.asarray(p, dtype=float).reshape(1, 3),
                               attitude=np.asarray(attitude, dtype=float).reshape(1, 3))
            return chunk.z[0], float(chunk.spin_phase[0]), float(chunk.spin_frequency[0])
        px, py, pz = (float(v) for v in p)
        ax, ay, az = (float(v) for v in attitude)
        if not all(math.isfinite(v) for v in (px, py, pz, ax, ay, az)):
            fail("p, attitude", "finite values [m, rad]", [px, py, pz, ax, ay, az])
        if self._pos == self._n:
            self._ahead()
        j = self._pos
        seen = self._filter((px, py, pz))
        # Eq. 20 for one sample: the function and the shapes of Plant.step, so the same bits.
        z = simplified_output(seen, plant.sensor_direction, self._lines[:, :, j: j + 1], np.array([[ax, ay, az]]))
        z[0] += self._noise[j]
        self._pos += 1
        plant._index += 1
        return z[0], float(self._spin[j]), self._freq

    def _filter(self, x: tuple[float, float, float]) -> np.ndarray:
        """One sample of the plant's p filter: the transposed direct form II recursion of
        ``scipy.signal.sosfilt`` (the plant's own filter state is used and advanced)."""
        state = self.plant._p_filter
        if state is None:
            return np.array([x])
        if self._sections is None:
            self._sections = [tuple(float(c) for c in row) for row in state._sos]
        zi = state._zi
        if zi is None:
            state.apply(np.zeros((0, 3)))  # creates the zero state
            zi = state._zi
        # The state as Python floats and back in one call each: the same IEEE operations as
        # on NumPy's scalars, a fraction of their cost.
        flat = zi.ravel().tolist()  # (section, delay, axis), C order
        out = [0.0, 0.0, 0.0]
        for c in range(3):
            cur = x[c]
            for s, (b0, b1, b2, _, a1, a2) in enumerate(self._sections):
                at = 6 * s + c
                new = b0 * cur + flat[at]
                flat[at] = b1 * cur - a1 * new + flat[at + 3]
                flat[at + 3] = b2 * cur - a2 * new
                cur = new
            out[c] = cur
        zi[...] = np.reshape(flat, zi.shape)
        return np.array([out])
