"""The sensors' readout of one scenario: z^k = F[p]·ŝ^k − F[shape lines], without noise.

:class:`SensorReadout` owns the sensor output model of a plant — Eq. 11–12 (full), Eq. 20–21
(simplified) or Eq. 5 evaluated directly — with its line tables, built once:

* **Line tables.** The coefficients C^k_{n,j} of the lines e^{−inφ_s + ijφ_p} for every
  sensor (Eq. 12, or Eq. 21 with j = 0 only), and with attitude their gradients along the
  housing axes by central differences of the sensor directions (first order in the housing
  rotation α, valid for |α| ≪ 1/l_max). Each line is multiplied by the analog anti-alias
  response at its frequency; harmonics n and sidebands j whose filtered lines stay below
  the scenario's ``line_tolerance`` are dropped (gradient terms judged at 1 mrad).
* **Synthesis** of the shape term at the sample phases: along the body's motion by blocks
  (:class:`~models.damped_polhode.DampedLines`, the full model of a symmetric body with a
  polhode), at a constant spin rate by blocks of line sums
  (:class:`~models.synthesis.UniformSpinSynth`), or by the non-uniform FFT of
  :class:`~models.synthesis.LineSeries` (a drifting spin rate, with or without sidebands).
  The direct model evaluates the surface at the rotated sensor directions (Eq. 5 and 10)
  and filters it with the filter's digital equivalent.
* **MC term.** The MC motion p goes through the bilinear equivalent of the analog filter
  without prewarping, which matches the analog filter at low frequency, so the sensors see
  p delayed by the filter's DC group delay (:func:`models.plant.readout_delay`).

Values depend only on the sample index, so any chunking gives the same samples.
"""

from __future__ import annotations

import math

import numpy as np

from .antialias import AntiAliasFilter, NoFilter
from .damped_polhode import TAYLOR_ORDER, DampedLines, block_samples, block_terms
from .readout import (
    full_harmonics,
    full_output,
    inertial_surface,
    mc_projection,
    polhode_band,
    rotate_about,
    simplified_harmonics,
    simplified_output,
)
from .scenario import Scenario
from .spin_motion import SpinMotion
from .synthesis import LineSeries, UniformSpinSynth
from .testmass import TestMassShape, degree_norm

__all__ = ["SensorReadout"]

_ATTITUDE_STEP = 1e-6  # rad: central-difference step of the attitude gradients


class SensorReadout:
    """Sensor outputs without noise for one scenario's test mass and sensors.

    Parameters
    ----------
    scenario : Scenario
        Its ``sensors`` (model, line tolerance) and ``spin`` (polhode) sections are used.
    shape : TestMassShape
        The test-mass shape A_lm [m].
    sensor_direction : ndarray, shape (K, 3)
        Sensor unit vectors ŝ^k in the housing frame [1].
    frame : ndarray, shape (3, 3)
        Housing-to-inertial rotation (inertial Z along the spin axis) [1].
    antialias : AntiAliasFilter or NoFilter
    motion : SpinMotion
    attitude_terms : bool
        Carry the attitude gradient terms, so that :meth:`output` takes housing rotations.

    Attributes
    ----------
    series : LineSeries or None
        The filtered lines (Q, K, N+1, 2B+1), n >= 1 weighted by 2 (see
        :class:`~models.synthesis.LineSeries`) [m, m/rad]; None for the direct model.
    n_harmonics, n_sidebands : int
        Highest spin harmonic N and polhode sideband B kept [1].
    synthesis : str
        How the shape term is made: ``"body"`` along the body's motion by blocks
        (:class:`~models.damped_polhode.DampedLines`), ``"uniform"`` at a constant spin rate
        (:class:`~models.synthesis.UniformSpinSynth`), ``"series"`` by the non-uniform FFT of
        :attr:`series` (a drifting spin rate), ``"direct"`` from the surface (Eq. 5).
    body_lines : DampedLines or None
        The ``"body"`` synthesis (its ``block``: samples per block of the line update).
    uniform_lines : UniformSpinSynth or None
        The ``"uniform"`` synthesis (line sums by blocks of samples).
    p_filter : FilterState or None
        The streaming filter of p (advanced by :meth:`output`); None without a filter.
    """

    def __init__(self, scenario: Scenario, shape: TestMassShape, sensor_direction: np.ndarray, frame: np.ndarray,
                 antialias: AntiAliasFilter | NoFilter, motion: SpinMotion, *, attitude_terms: bool) -> None:
        s = scenario.sensors
        self.sample_rate = s.sample_rate
        self.shape = shape
        self.sensor_direction = sensor_direction
        self.frame = frame
        self.antialias = antialias
        self.motion = motion
        self.attitude_terms = bool(attitude_terms)
        self._model = s.model
        self._tolerance = s.line_tolerance
        self._theta = scenario.spin.polhode_angle
        self._dirs_inertial = sensor_direction @ frame.T
        self.series: LineSeries | None = None
        self.body_lines: DampedLines | None = None
        self.uniform_lines: UniformSpinSynth | None = None
        if s.model == "direct":
            self.n_harmonics = shape.l_max
            self.n_sidebands = 0
        else:
            self.series = self._build_series()
            theta_rate = scenario.spin.polhode_damping_rate * self._theta  # |θ_p'| at t = 0
            self._choose_synthesis(theta_rate, scenario.spin.initial_phase / (2 * math.pi))
        self.synthesis = ("direct" if self.series is None else "body" if self.body_lines is not None
                          else "uniform" if self.uniform_lines is not None else "series")
        # p is slow: it goes through the filter matched to the analog one at low frequency,
        # so it lags by the analog filter's DC group delay.
        self.p_filter = antialias.new_state(3, match="dc") if antialias.enabled else None
        # The direct model samples the unfiltered surface; its filter is the digital equivalent.
        self._direct_filter = (antialias.new_state(sensor_direction.shape[0])
                               if antialias.enabled and s.model == "direct" else None)

    def _choose_synthesis(self, theta_rate: float, spin_offset: float) -> None:
        """Lines along the body's motion by blocks (θ_p' [rad/s] at t = 0), or at a constant
        spin rate by blocks (φ_s at t = 0 [cycles])."""
        fs = self.sample_rate
        body = self.motion.symmetric_motion
        if body is not None:  # Eq. 11 along the polhode, by sub-blocks
            order = TAYLOR_ORDER if theta_rate > 0 else 0
            block = block_samples(self.shape, theta_rate, fs, self._tolerance, order=order)
            terms = self._taylor_terms if theta_rate > 0 else self._steady_terms
            self.body_lines = DampedLines(body, fs, terms, block=block, tolerance=self._tolerance, order=order)
        elif self.series.coefficients.shape[3] == 1 and self.motion.spin_drift == 0:
            self.uniform_lines = UniformSpinSynth(self.series, self.motion.spin_cycles, spin_offset)

    # ------------------------------------------------------------------ line tables
    def _harmonic_limit(self) -> int:
        """Highest n whose filtered line can exceed the tolerance, from the amplitude bound
        Σ_l √(Σ_m |A_lm|²) √((2l+1)/4π) of any |H_n^k| [m]."""
        l_max = self.shape.l_max
        if not self.antialias.enabled:
            return l_max
        l = np.arange(l_max + 1)
        bound = float(np.sum(degree_norm(self.shape) * np.sqrt((2 * l + 1) / (4 * np.pi))))
        n = np.arange(l_max + 1)
        gain = np.abs(self.antialias.response(n * self.motion.spin_cycles * self.sample_rate))
        above = np.flatnonzero(gain * bound > self._tolerance)
        return int(above.max()) if above.size else 0

    def _coefficients(self, directions: np.ndarray, n_max: int, band: int) -> np.ndarray:
        """Unfiltered line coefficients (K, N+1, 2B+1) for inertial sensor directions."""
        if self._model == "simplified" or self._theta == 0.0:
            h = simplified_harmonics(self.shape, directions, n_max)
            out = np.zeros(h.shape + (2 * band + 1,), complex)
            out[..., band] = h
            return out
        return full_harmonics(self.shape, directions, n_max, self._theta, band=band)

    def _build_series(self) -> LineSeries:
        """The filtered line table, cut to the harmonics and sidebands above the tolerance."""
        tol = self._tolerance
        theta = self._theta
        n_limit = self._harmonic_limit()
        band = polhode_band(self.shape, n_limit, theta, tolerance=tol / 10) if theta > 0 else 0
        coeff = self._stacked(lambda dirs: self._coefficients(dirs, n_limit, band))  # (Q, K, N+1, J)
        n = np.arange(n_limit + 1)[:, None]
        j = np.arange(-band, band + 1)[None, :]
        if self.antialias.enabled:
            coeff = coeff * self.antialias.response(self.motion.line_frequencies(n, j))[None, None]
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
        if self.attitude_terms:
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
        response = self.antialias.response if self.antialias.enabled else None
        return block_terms(self.shape, self._stacked, self.motion.symmetric_motion, t, delta, self.n_harmonics,
                           self.n_sidebands, response)

    def _steady_terms(self, t: float, delta: float) -> np.ndarray:
        """The kept lines of the undamped motion, filtered (the ``terms`` of
        :class:`~models.damped_polhode.DampedLines` with no θ_p-derivative): (1, Q, S, N+1, 2B+1)."""
        return self._line_coefficients[None]

    def line_amplitudes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Peak amplitudes of the real lines of the static shape term (filtered), (K, N+1, 2B+1)
        [m], with the harmonic n (N+1, 1) and sideband j (1, 2B+1) of each.

        Line (n, j) is at −n f_s + j f_p and pairs with (−n, −j), so a line's peak is
        2|C^k_{n,j}| (n >= 1 in :attr:`series` holds 2C); for n = 0 only j > 0 is a line
        (j = 0 is the constant).

        Raises
        ------
        ValueError
            For the direct model, which has no line table.
        """
        if self.series is None:
            raise ValueError("line_amplitudes: expected a line model ('full' or 'simplified'), got 'direct'")
        coeff = self.series.coefficients[0]
        band = (coeff.shape[2] - 1) // 2
        n = np.arange(coeff.shape[1])[:, None]
        j = np.arange(-band, band + 1)[None, :]
        weight = np.where(n == 0, np.where(j > 0, 2.0, 0.0), 1.0)
        return np.abs(coeff) * weight[None], n, j

    # ------------------------------------------------------------------ outputs
    def phases(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spin phase φ_s and polhode phase φ_p of the lines at sample indices, wrapped [rad]."""
        if self.body_lines is not None:
            return self.body_lines.phases(index)
        return self.motion.phases(index)

    def output(self, p: np.ndarray, start: int, attitude: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                np.ndarray | None]:
        """Sensor outputs without noise at samples start … start+n−1.

        Parameters
        ----------
        p : ndarray, shape (n, 3)
            MC motion before the filter [m] (the p filter's state advances).
        start : int
            Index of the first sample [1].
        attitude : ndarray, shape (n, 3)
            Housing rotation vector [rad]; zeros unless ``attitude_terms`` (or the direct model).

        Returns
        -------
        z : ndarray, shape (n, K)
            z^k [m].
        spin_phase : ndarray, shape (n,)
            φ_s of the samples, wrapped [rad].
        polhode_phase : ndarray, shape (n,), or None
            φ_p where the output model follows it (the full model's lines with a polhode,
            a symmetric body's direct model); None otherwise.
        """
        n = p.shape[0]
        index = np.arange(start, start + n, dtype=np.int64)
        dirs = self.sensor_direction
        seen = self.p_filter.apply(p) if self.p_filter is not None else p
        gradients = attitude if self.attitude_terms else None
        polhode = None
        if self.body_lines is not None:  # Eq. 11 along the polhode, damped or not (models.damped_polhode)
            spin, polhode = self.body_lines.phases(index)
            z = mc_projection(seen, dirs)
            z -= self.body_lines.values(start, n, gradients)
        elif self.series is None:  # Eq. 8 with the surface evaluated directly (Eq. 5 and 10)
            shape_part, spin, polhode = self._direct(index / self.sample_rate, attitude)
            z = mc_projection(seen, dirs)
            z += shape_part
        else:
            series = self.series
            spin = self.motion.spin_phase(index)
            if self.uniform_lines is not None:  # Eq. 20 at a constant spin rate
                z = simplified_output(seen, dirs, self.uniform_lines.values(start, n), gradients)
            elif series.coefficients.shape[3] > 1:  # Eq. 11 with polhode sidebands
                polhode = self.motion.polhode_phase(index)
                z = full_output(seen, dirs, series, spin, polhode, gradients)
            else:  # Eq. 20 (or Eq. 11 at θ_p = 0) with a drifting spin rate
                weights = None if gradients is None else np.concatenate([np.ones((n, 1)), gradients], axis=1)
                z = simplified_output(seen, dirs, series.evaluate(spin, None, weights).T[None])
        return z, spin, polhode

    def _direct(self, t: np.ndarray, att: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Shape part of z by direct evaluation of Eq. 5 in the body frame (slow), with the
        body's spin and polhode phases (:meth:`SpinMotion.rotations`)."""
        rot, spin, polhode = self.motion.rotations(t)
        dirs = np.broadcast_to(self.sensor_direction, (t.size,) + self.sensor_direction.shape)
        if np.any(att != 0):
            dirs = dirs + np.cross(att[:, None, :], dirs)
        out = -inertial_surface(self.shape, rot, dirs @ self.frame.T)
        if self._direct_filter is not None:
            out = self._direct_filter.apply(out)
        return out, spin, polhode
