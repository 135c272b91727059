"""Kalman-filter estimator of the spin phase, spin frequency and MC position (a variant of
Sec. VII).

The batch estimator (Sec. VII) differences the first-harmonic phase of consecutive batches
(Eq. 26–27), which stops near 1e-6 relative; the information about the spin frequency is
in the phase of *every* harmonic, weighted n² (the bound of
:func:`estimators.metrics.spin_frequency_crlb`). This estimator tracks one spin phase
with all harmonics of all sensors, and learns the harmonic signature of each sensor
(Eq. 20–21: z^k = Σ_n H_n^k e^{−inφ_s} + c.c.) as it goes.

Model
-----
Sensor k (simplified model, Eq. 20–21, with the MC term of Eq. 24)::

    z^k(t) = ŝ^k·p(t) + z_c^k + T^k(φ(t)) + noise,   T^k(φ) = Σ_{n=1}^{N} α_n^k cos nφ + β_n^k sin nφ

with φ(t) = Φ_ref(t) + θ(t): Φ_ref = 2π f_0 (t − t_ref) an exact reference
(:func:`models.phase.wrapped_phase`, cycles counted in integers, no precision loss at
1e5 s) and θ a small correction. The template (α, β) is the Eq. 22 fit generalised to the
tracked phase.

States and filters (filterpy's ``predict``/``update`` arithmetic, :mod:`estimators._spin_models`)
-------------------------------------------------------------------------------------------------
- Constant-spin model: x = [θ, δω] (rad, rad/s) about the reference, F = [[1, Δt], [0, 1]],
  process noise from ``frequency_noise`` (a random walk of the frequency, default none).
- Spin-down model: x = [θ, δω, ω̇], F the constant-acceleration matrix, prior
  σ(ω̇) = 2π·``drift_prior``.
- ``spin_model="auto"`` (default) runs both on the same measurements and weights them by
  their likelihoods (multiple-model adaptive estimation, static models): for a constant
  spin the Occam factor of the drift prior keeps the constant model's end-point error,
  at the Cramér–Rao bound; a real spin-down takes over as soon as the data show it. The
  reported state and covariance are those of the more probable model alone (the spread
  between the models is not added).

Measurement (one per block, default 1 s)
----------------------------------------
With the phase predicted by the filter over the block, the residual r = z − T(φ̂) is linear
in the phase error: r ≈ D δθ + (low-frequency MC motion) + noise, D = ∂T/∂φ. A low-frequency
subspace (discrete prolate spheroidal sequences of bandwidth W ≈ 2× the MC band, which
contains the constant and the slope of Eq. 22's z_0) is projected out of every sensor, so
the drag-free motion and science signals do not leak into the phase. A block shorter than
1/(2W) (Shannon number 2WT < 1, e.g. the drag-free loop's 0.1 s) keeps the constant only:
over a few spin periods a slope is nearly a sum of harmonics (a sawtooth), and projecting
it out would leave the template singular in that direction. In the harmonic
coordinates of the block (phasors ρ = Xᵀr̃, Gram G̃ = X̃ᵀX̃, computed in closed form)::

    δθ = Σ_k c_Dᵀ W_k ρ_k / Σ_k c_Dᵀ W_k G̃ c_D,   R = 1 / Σ_k c_Dᵀ W_k G̃ c_D

W_k = diag(1/σ²_{n,k}): the noise of each harmonic of each sensor is estimated from the
scatter of the residual phasors (exponential memory ``noise_memory``), so coloured noise,
the anti-alias roll-off and drag-free motion at the spin harmonics are weighted as they
are. For white noise this is the least-squares phase of all harmonics, whose information
is the Cramér–Rao information. The filter update takes θ̂⁻ + δθ as the measurement of θ at
the block centre (H = [1, 0(, 0)]).

Phase wrapping and cycle counts: none are needed beyond the reference's integer cycles:
θ stays a small real number (the filter's frequency error times the elapsed time), and
the measurement is a linearisation about the predicted phase, valid while n_max·|δθ| ≪ 1,
as it is once the filter has acquired.

Template learning
-----------------
The normal equations Σ_b G̃_b c = Σ_b X_bᵀ z̃_b are accumulated over all blocks with the
tracked phase and re-solved every ``template_interval``. Learning and tracking are
decoupled by freezing the one direction of the template that is a common phase rotation
(the coefficients' derivative c_D): a re-solved template keeps the rotation of the one
before it, so the filter's own phase errors cannot be absorbed into the template and fed
back as "measurements". Everything else (amplitudes and the relative phases of all
harmonics and sensors) keeps learning as 1/√T.

Acquisition
-----------
The first ``acquisition_duration`` of data give f_0 (:func:`estimators.spin_acquisition.initial_spin_frequency`,
harmonic-aware 3-bin interpolation), a first template at f_0 and white noise levels; then
the buffered data are run through the filter, so estimates start at the first sample.

MC position (Eq. 24–25)
-----------------------
The template-free residual u = z − T(φ̂⁺) of each sensor goes through a linear-phase FIR
low-pass (Kaiser window: flat to ``band_edge`` within ``10^(−attenuation/20)``, stop band
from min(f_spin, output_rate) − band_edge) and is decimated to ``output_rate``; the
outputs are z_0^k and p̂ = S† z_0 (S† the pseudo-inverse of Eq. 25). The output time is
the FIR centre minus the readout's anti-alias delay. The covariance is S† Σ S†ᵀ with Σ the
in-band noise of z_0, estimated from the cross-sensor residual z_0 − S p̂ (K − 3 degrees of
freedom per output; relative sensor levels from the block residuals; with K = 3 the
white-noise value σ_k²·Σh² is used).

Output rows (every 1/``output_rate``), as :class:`~estimators.base.Estimates`: time, p,
Cov p, the spin frequency and its standard deviation at that time (from the latest filter
state), and the extras ``z0`` (K,) [m], ``spin_drift`` and ``spin_drift_std`` [Hz/s] (the
spin-down rate), ``drift_probability`` [1] (the drift model's), ``spin_phase`` [rad]
(wrapped to [−π, π)) and, for paired layouts, ``science`` and ``calibration`` (K/2,) [m].
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from models.phase import wrapped_phase
from models.validation import fail

from ._inputs import check_block, check_samples
from .attitude_stage import AttitudePath, attitude_stage
from ._kalman_config import KalmanConfig, output_filter_taps
from ._kalman_steps import (
    BlockRow,
    HarmonicNoise,
    TemplateNormals,
    initial_covariance,
    keep_rotation,
    learn_harmonic_noise,
    noise_weight,
    phase_innovation,
    row_arrays,
    white_levels,
)
from ._mc_noise import McNoise
from ._robust import screen_blocks
from ._spin_models import ModelBank
from ._template import (
    SLOPE_TOLERANCE,
    BlockDesign,
    acquisition_frequency,
    derivative,
    harmonic_exponentials,
    low_frequency_basis,
    phase_gram,
    refine_frequency,
)
from ._threads import one_blas_thread
from .base import Estimates, SensorLayout
from .fir import Decimator

__all__ = ["KalmanConfig", "KalmanEstimator", "output_filter_taps"]

_TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------- estimator
class KalmanEstimator(SensorLayout):
    """Streaming Kalman-filter estimator (see the module notes), an
    :class:`~estimators.base.Estimator`.

    Parameters
    ----------
    sample_rate : float
        fs [Hz].
    sensor_direction : ndarray, shape (K, 3)
        Unit vectors ŝ^k in the frame of p [1].
    config : KalmanConfig, optional
    delay : float
        Readout delay of the data (anti-alias group delay) [s], subtracted from the times.
    start_time : float
        Time of the first sample that will be passed [s].

    Raises
    ------
    ValueError
        ``sample_rate`` not a finite number > 0; ``sensor_direction`` not a finite
        (K >= 3, 3) array spanning 3-D; ``delay`` or ``start_time`` not finite; a block
        shorter than 16 samples, an output_rate not dividing the sample rate.

    :meth:`step` takes consecutive samples (any chunking) and returns the output rows
    completed by them.
    """

    def __init__(self, sample_rate: float, sensor_direction: np.ndarray, *, config: KalmanConfig | None = None,
                 delay: float = 0.0, start_time: float = 0.0) -> None:
        super().__init__(sample_rate, sensor_direction, delay, start_time)
        self.config = config or KalmanConfig()
        fs = self.sample_rate
        self.block_samples = check_block(self.config.block_duration, fs)
        self.decimation = round(fs / self.config.output_rate)
        if self.decimation < 1 or abs(fs / self.decimation - self.config.output_rate) > 1e-9 * fs:
            fail("output_rate", f"a rate dividing the sample rate {fs:g} Hz", self.config.output_rate)
        if self.config.band_edge >= 0.5 * self.config.output_rate:
            fail("band_edge", f"a frequency below half the output rate ({0.5 * self.config.output_rate:g} Hz)",
                 self.config.band_edge)
        self.acquisition_samples = self.block_samples * math.ceil(
            self.config.acquisition_duration * fs / self.block_samples - 1e-9)
        m, k = self.block_samples, self.n_sensors
        self._buffer = np.zeros((0, k))
        self._collected: list[BlockRow] = []
        self._started = False
        self._next_index = 0  # global index of the next block's first sample
        self._last_row: np.ndarray | None = None  # last sample of the previous block (glitch test)
        self.template_solves = 0
        self.base_builds = 0
        self._base: tuple[np.ndarray, np.ndarray] | None = None  # cached block design and Gram
        self._base_delta = 0.0
        self._unit_index = np.arange(m, dtype=float)
        self._tau = (self._unit_index - 0.5 * (m - 1)) / fs  # sample times about the block centre [s]
        # Set by the acquisition (_start), from the data:
        self.frequency0: float | None = None  # reference spin frequency f_0 [Hz]
        self.n_harmonics = 0  # N of the template
        self.fir_delay = 0.0  # half-length of the output FIR [s]
        self._harmonic = np.zeros(0)  # n = 1 … N
        self._rate = 0.0  # f_0 in cycles per sample
        self._ref_offset = 0.0  # reference phase at sample 0 [cycles]
        self._basis = np.zeros((m, 0))  # (M, b) orthonormal low-frequency subspace projected out
        self._taps = np.ones(1)  # output FIR
        self._decimator: Decimator | None = None
        self._normals = TemplateNormals(0, k)  # the template's normal equations
        self._coef = np.zeros((0, k))  # template (α, β) (2N, K)
        self._coef_d = np.zeros((0, k))  # its derivative ∂T/∂φ (2N, K), with the template
        self._coef_both = np.zeros((0, 2 * k))  # [α β | ∂T/∂φ] (2N, 2K), with the template
        self._weight = np.zeros((0, k))  # 1/σ² per harmonic, cos and sin rows (2N, K), with the noise
        self._sigma2 = np.zeros(k)  # broadband per-sample noise variance [m²]
        self._noise = HarmonicNoise(np.zeros((0, k)), np.zeros((0, k)), np.zeros((0, k)))  # per harmonic and sensor
        self._mc: McNoise | None = None  # in-band noise of z_0
        self._bank: ModelBank | None = None  # the spin filters
        self._blocks_since_solve = 0
        self._solve_every = 1  # blocks between template solves
        self._noise_blocks = 1.0  # memory of the harmonic noise [blocks]
        self._attitude: AttitudePath | None = None  # the attitude stage, unless off

    # ------------------------------------------------------------------ contract
    @property
    def output_filter(self) -> np.ndarray:
        """Taps of the MC output FIR [1] (odd length, unit sum); ``[1.0]`` before acquisition."""
        return self._taps.copy() if self.frequency0 else np.ones(1)

    @property
    def latency(self) -> float:
        """Half-length of the output FIR, plus the attitude stage's smoothing when on [s]; 0
        before acquisition."""
        return self.fir_delay + (0.0 if self._attitude is None else self._attitude.delay_samples / self.sample_rate)

    @property
    def samples_needed(self) -> int:
        """Samples of the acquisition, plus the FIR half-length once known [1]."""
        return self.acquisition_samples + (self._taps.size - 1) // 2 + (
            0 if self._attitude is None else self._attitude.delay_samples)

    @property
    def low_frequency_columns(self) -> int:
        """Columns of the low-frequency subspace projected out of every block [1]; 0 before
        acquisition."""
        return int(self._basis.shape[1])

    @property
    def template_interval_blocks(self) -> int:
        """Blocks between template re-solves [1]."""
        return self._solve_every

    @property
    def attributes(self) -> dict[str, Any]:
        """Settings of the run as an estimate file's root attributes."""
        return {
            "block_duration": self.block_samples / self.sample_rate,
            "output_rate": self.sample_rate / self.decimation,
            "n_harmonics": self.n_harmonics,
            "reference_frequency": self.frequency0 or 0.0,
            "output_filter": self.output_filter,
            "output_filter_delay": self.fir_delay,
            "config": str(asdict(self.config)),
        }

    def _empty(self) -> Estimates:
        shapes = {"z0": (self.n_sensors,), "spin_drift": (), "spin_drift_std": (), "drift_probability": (),
                  "spin_phase": (), **self.mode_shapes()}
        if self._attitude is not None:
            shapes.update(attitude=(3,), attitude_covariance=(3, 3), attitude_std=(3,))
        return Estimates.empty(shapes, self.attributes)

    def finish(self) -> Estimates:
        """End of the record: the rows still held (none: :meth:`step` returns every row it
        completes), with the final attributes."""
        return self._emit()

    # ------------------------------------------------------------------ set-up
    def _start(self, acquisition: np.ndarray) -> None:
        """Acquisition (module notes): f_0, the reference phase, the low-frequency subspace,
        the output FIR, the first template and noise levels, and the filters' prior."""
        cfg = self.config
        fs = self.sample_rate
        f0, f0_std = self._acquire_frequency(acquisition)
        self.frequency0 = f0
        self._harmonic = np.arange(1, self.n_harmonics + 1, dtype=float)
        # Reference phase: zero at the acquisition centre, in cycles per sample.
        self._rate = f0 / fs
        i_ref = 0.5 * (acquisition.shape[0] - 1)
        self._ref_offset = -math.fmod(self._rate * i_ref, 1.0)
        # Low-frequency subspace projected out of every block.
        self._basis = low_frequency_basis(self.block_samples, min(2.0 * cfg.band_edge, 0.4 * f0) * cfg.block_duration,
                                          self._tau)
        # MC low-pass and decimation.
        self._taps = output_filter_taps(fs, cfg, f0)
        blocks = acquisition.reshape(-1, self.block_samples, self.n_sensors)
        good = np.all(np.isfinite(blocks), axis=1)
        self._set_template(self._first_template(blocks, good))
        sigma2 = self._white_levels(blocks, good)
        self._sigma2 = sigma2  # broadband per-sample variance (relative levels for the MC noise)
        self._attitude = self._attitude_path()
        self._decimator = Decimator(self._taps, self.decimation, self.n_sensors)
        self.fir_delay = 0.5 * (self._taps.size - 1) / fs
        n, k = self.n_harmonics, self.n_sensors
        self._set_noise(HarmonicNoise(np.zeros((2 * n, k), dtype=float), np.broadcast_to(sigma2, (n, k)).copy(),
                                      np.full((n, k), 2.0)))  # prior weight in blocks
        # MC noise scale (cross-sensor residual) with a white-noise prior.
        self._mc = McNoise(sigma2, self._taps, self.sensor_direction, self.s_pinv,
                           max(1.0, cfg.noise_memory * cfg.output_rate))
        p0 = initial_covariance(f0_std, acquisition.shape[0] / fs, cfg.drift_prior)
        self._bank = ModelBank(cfg.spin_model, p0, (_TWO_PI * cfg.frequency_noise) ** 2, cfg.drift_model_probability)
        self._blocks_since_solve = 0
        self._solve_every = max(1, round(cfg.template_interval / cfg.block_duration))
        self._noise_blocks = max(1.0, cfg.noise_memory / cfg.block_duration)
        self._started = True

    def _acquire_frequency(self, acquisition: np.ndarray) -> tuple[float, float]:
        """f_0 and its σ [Hz] from the acquisition, and the harmonics N of the template."""
        cfg = self.config
        fs = self.sample_rate
        f0, f0_std = acquisition_frequency(acquisition, fs, cfg.initial_frequency, cfg.block_duration)
        nyquist = math.floor((0.5 * fs - 1.0 / cfg.block_duration) / f0)
        n = nyquist if cfg.n_harmonics is None else min(int(cfg.n_harmonics), nyquist)
        if n < 1:
            raise ValueError(f"spin frequency {f0:g} Hz leaves no harmonic below Nyquist at {fs:g} Hz")
        self.n_harmonics = n
        return refine_frequency(acquisition, fs, f0, f0_std, n)

    def _first_template(self, blocks: np.ndarray, good: np.ndarray) -> np.ndarray:
        """The template (2N, K) from the acquisition blocks (b, M, K) at the reference phase;
        the normal equations are emptied after it (the filter runs over the same blocks again,
        learning restarts with its phase)."""
        n, m, k = self.n_harmonics, self.block_samples, self.n_sensors
        self._normals = TemplateNormals(n, k)
        for b, zb in enumerate(blocks):
            design = self._design(self._centre_phase(b * m), _TWO_PI * self._rate)
            self._accumulate(design, np.where(good[b], zb, 0.0), good[b])
        coef = self._solve_template()
        if coef is None:
            raise ValueError("acquisition data have no sensor without missing samples")
        self._normals.clear()
        return coef

    def _attitude_path(self) -> AttitudePath | None:
        """The attitude stage for ``config.attitude``, or None when off."""
        cfg = self.config
        if cfg.attitude == "off":
            return None
        stage = attitude_stage(coef=self._coef, n_harmonics=self.n_harmonics, s_pinv=self.s_pinv,
                               sensor_direction=self.sensor_direction, sample_rate=self.sample_rate,
                               bandwidth=cfg.attitude_bandwidth or self.frequency0 + cfg.band_edge,
                               block_duration=self.block_samples / self.sample_rate)
        return AttitudePath(stage, self._taps, self.decimation, acting=cfg.attitude == "on")

    def _white_levels(self, blocks: np.ndarray, good: np.ndarray) -> np.ndarray:
        """White noise level (K,) [m²] per sensor from the acquisition residuals (block-projected)."""
        m, k = self.block_samples, self.n_sensors
        resid = np.zeros(k)
        count_b = np.zeros(k)
        for b, zb in enumerate(blocks):
            design = self._design(self._centre_phase(b * m), _TWO_PI * self._rate)
            r = self._project(np.where(good[b], zb, 0.0) - design.values(self._coef))
            resid += np.where(good[b], np.einsum("ij,ij->j", r, r), 0.0)
            count_b += good[b]
        return white_levels(resid, count_b, m - self._basis.shape[1] - 2 * self.n_harmonics)

    # ------------------------------------------------------------------ block algebra
    def _set_template(self, coef: np.ndarray) -> None:
        """The template (2N, K) and what is derived from it alone, kept until it changes."""
        self._coef = coef
        self._coef_d = derivative(coef, self._harmonic)
        self._coef_both = np.hstack([coef, self._coef_d])

    def _set_noise(self, noise: HarmonicNoise) -> None:
        """The noise per harmonic and sensor and its weights, kept until it changes."""
        self._noise = noise
        self._weight = noise_weight(noise.var)

    def _project(self, x: np.ndarray) -> np.ndarray:
        q = self._basis
        return x - q @ (q.T @ x)

    def _centre_phase(self, i0: int) -> float:
        """Reference phase at the centre of the block starting at sample ``i0`` [rad]."""
        return self._centre_phases(i0, 1)[0]

    def _centre_phases(self, i0: int, count: int) -> list[float]:
        """:meth:`_centre_phase` of ``count`` consecutive blocks from sample ``i0`` [rad]
        (the wrapped phase is elementwise: the same numbers one at a time or together)."""
        starts = wrapped_phase(i0 + self.block_samples * np.arange(count), self._rate, offset=self._ref_offset)
        half = _TWO_PI * self._rate * 0.5 * (self.block_samples - 1)
        return [float(v) + half for v in starts]

    def _design(self, phi_c: float, delta: float) -> BlockDesign:
        """The block design for the phase φ_c + Δ·(j − (M−1)/2), j < M.

        X and its projected Gram G̃ = X̃ᵀX̃ are those of a cached base (centre phase 0,
        slope Δ_c) rotated per harmonic by nφ_c: X = X_b·R, G̃ = Rᵀ G̃_b R. The base is rebuilt
        when n_max·|Δ − Δ_c|·M/2 exceeds ``SLOPE_TOLERANCE`` rad: the slope error is odd about
        the block centre, which the centred phase measurement does not see at first order.
        """
        m = self.block_samples
        n = self.n_harmonics
        if self._base is None or n * abs(delta - self._base_delta) * 0.5 * m > SLOPE_TOLERANCE:
            start = -delta * 0.5 * (m - 1)
            x = harmonic_exponentials(start, delta, m, n, self._unit_index)
            xq = x.T @ self._basis
            gram = phase_gram(start, delta, m, n) - xq @ xq.T
            self._base = (x, gram)
            self._base_delta = delta
            self.base_builds += 1
        arg = phi_c * self._harmonic
        return BlockDesign(self._base[0], self._base[1], np.cos(arg), np.sin(arg))

    def _accumulate(self, design: BlockDesign, z: np.ndarray, good: np.ndarray) -> np.ndarray:
        """Add a block to the template's normal equations; return Xᵀz̃ (2N, K)."""
        rhs = design.rhs(self._project(z))
        self._normals.add(design.gram, rhs, good)
        return rhs

    def _solve_template(self) -> np.ndarray | None:
        coef = self._normals.solve()
        if coef is not None:
            self.template_solves += 1
        return coef

    def _update_template(self) -> None:
        self._mc.refresh_levels(self._noise.var, self._taps)
        if self._attitude is not None:
            self._attitude.update(self._coef_d, self._weight, self.block_samples, self._next_index - self.block_samples)
        new = self._solve_template()
        if new is None:
            return
        self._set_template(keep_rotation(self._coef, new, self._coef_d, self._weight))

    # ------------------------------------------------------------------ streaming
    @one_blas_thread
    def step(self, z: np.ndarray) -> Estimates:
        """Feed the next samples (n, K) [m], NaN for a missing sample; return the output
        rows they complete.

        Raises
        ------
        ValueError
            ``z`` is not an (n, K) array of real numbers, or holds ±inf.
        """
        z = check_samples(z, self.n_sensors)
        # The blocks are read from the caller's array where they lie in it (C order, as a
        # copy would be: the products' rounding depends on the layout); only the samples
        # left over are kept, as a copy.
        data = np.concatenate([self._buffer, z]) if self._buffer.size else np.ascontiguousarray(z)
        m = self.block_samples
        if not self._started:
            if data.shape[0] < self.acquisition_samples:
                self._buffer = data.copy() if data is z else data
                return self._empty()
            self._start(data[: self.acquisition_samples])
        blocks = data.shape[0] // m
        # Single-sample glitches become missing samples: that sensor sits out the block's
        # phase measurement, and its z0 rows around the glitch (offset-corrected S†).
        screened = screen_blocks(data, m, self._last_row)
        for phase, (zb, good) in zip(self._centre_phases(self._next_index, blocks), screened, strict=True):
            self._block(zb, good, phase)
        if blocks:
            self._last_row = data[blocks * m - 1].copy()
        self._buffer = data[blocks * m :].copy()
        return self._emit()

    def _block(self, zb: np.ndarray, good: np.ndarray, centre_phase: float) -> None:
        """One block ``zb`` (M, K) [m], screened (``good``: the sensors with every sample)."""
        complete = bool(good.all())
        fs = self.sample_rate
        m = self.block_samples
        i0 = self._next_index
        self._next_index += m
        t_centre = (i0 + 0.5 * (m - 1)) / fs
        bank = self._bank
        bank.predict(t_centre)
        x, _, _ = bank.combined()
        theta, domega = float(x[0]), float(x[1])
        delta = _TWO_PI * self._rate + domega / fs
        zg = zb if complete else np.where(good[None, :], zb, 0.0)
        design = self._design(centre_phase + theta, delta)
        gram = design.gram
        rhs = self._accumulate(design, zg, good)
        # Residual phasors and the phase measurement (harmonic domain).
        rho, g_cd, num, den = phase_innovation(rhs, gram, self._coef, self._coef_d, self._weight, good, complete)
        rho_c = rho
        if den > 0:
            y = num / den
            rho_c = rho - g_cd * y
            bank.update(theta + y, 1.0 / den)
            # Noise of each harmonic from the scatter of the phase-corrected phasors.
            self._set_noise(learn_harmonic_noise(self._noise, rho - g_cd * y, good, complete, self._noise_blocks,
                                                 self.block_samples))
        x_post, _, _ = bank.combined()
        # Template-free residual with the updated phase (first order) for the MC path.
        both = design.values(self._coef_both)
        template, deriv = both[:, : self.n_sensors], both[:, self.n_sensors :]
        correction = (x_post[0] - theta) + (x_post[1] - domega) * self._tau
        u = zb - template
        u -= deriv * correction[:, None]
        self._blocks_since_solve += 1
        if self._blocks_since_solve >= self._solve_every:
            self._update_template()
            self._blocks_since_solve = 0
        if self._attitude is not None:
            v = self._project(np.where(good[None, :], u, 0.0)) if self._attitude.acting else None
            u = self._attitude.block(u, design, v, rho_c, self._coef_d, np.where(good, 1.0 / self._sigma2, 0.0),
                                     np.where(good[None, :], self._weight, 0.0), deriv)
        centres, z0 = self._decimator.push(u)
        self._collect(centres, z0, t_centre)

    def _collect(self, centres: np.ndarray, z0: np.ndarray, t_block: float) -> None:
        """Keep the FIR outputs of a block with the filter state they are reported with."""
        if centres.size == 0:
            return
        attitude = None
        if self._attitude is not None:
            z0, *attitude = self._attitude.rows(z0, centres)
        full = np.all(np.isfinite(z0), axis=1)
        if full.all():  # the usual block: every row complete (z0[full] would be a copy of z0)
            self._mc.learn(z0 - (z0 @ self.s_pinv.T) @ self.sensor_direction.T, None)
        else:
            partial = self._mc.partial_energies(z0[~full])
            if full.any() or partial.size:
                self._mc.learn(z0[full] - (z0[full] @ self.s_pinv.T) @ self.sensor_direction.T, partial)
        x, p, drift_prob = self._bank.combined()
        # The sensor offsets (for rows without some sensor) and noise levels as learnt up to
        # this block: taken at the block, not at the emit, so no row depends on the chunking.
        offsets = np.zeros(self.n_sensors) if self._mc.first else self._mc.mean.copy()
        self._collected.append(BlockRow(centres, z0, t_block, x, p, drift_prob, self._mc.scale, offsets,
                                        self._mc.band_var.copy(), attitude))

    def _emit(self) -> Estimates:
        """Output rows of everything collected since the last call (vectorised)."""
        if not self._collected:
            return self._empty()
        parts, self._collected = self._collected, []
        t_data, p_hat, p_cov, f, f_std, extras = row_arrays(
            parts, frequency0=self.frequency0, rate=self._rate, ref_offset=self._ref_offset,
            sample_rate=self.sample_rate, s_pinv=self.s_pinv, sensor_direction=self.sensor_direction)
        extras.update(self.mode_extras(extras["z0"]))
        return Estimates(self.start_time + t_data - self.delay, p_hat, p_cov, f, f_std, extras, self.attributes)
