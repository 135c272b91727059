"""An undamped polhode taken out of the sensor data before either estimator (Eq. 11–14).

With the polhode not damped, Eq. 11–12 put lines at n f_s + j f_p into every sensor: the
spin harmonics n (j = 0), their polhode sidebands j ≠ 0, and at n = 0 the lines j f_p of
Eq. 13, the nearest to the MC band. Sec. V says what to do: estimate the polhode frequency
as the spin frequency is estimated, and subtract every harmonic of both but the (0, 0) one
(Eq. 14). The estimators of Sec. VII (:mod:`estimators.batch_ls`) and their Kalman variant
(:mod:`estimators.kalman`) then remove the spin harmonics as they always have; this module
removes the sidebands j ≠ 0 in front of them.

:class:`PolhodeEstimator` wraps either estimator (the same :class:`~estimators.base.Estimator`
contract):

1. **Decision** (``mode = "auto"``): the first ``acquisition_duration`` of data go to
   :func:`estimators._polhode_search.search_polhode`, which looks for sidebands around the
   spin harmonics against the local noise. Without them, the wrapped estimator gets the
   data as they are: its results are those without the wrapper, bit for bit (they come
   out once the decision is made). ``mode = "on"`` takes the polhode as present.
2. **Tracking**, :class:`PolhodeCanceller`, in blocks of ``block_duration``: both phases
   φ_s(t) = 2π f_s0 t + ε_s and φ_p(t) = 2π f_p0 t + ε_p (exact references of integer
   cycles, :func:`models.phase.wrapped_phase`), a Kalman filter (filterpy) on
   [ε, δω, ω̇] of each (no process noise: the weighted least-squares fit of the phase
   measurements, ``phase_measurements``, with the acquisition's prior ``prior_covariance``
   at its centre, where the phases are zero: t = 0, not the first block's time),
   measured every block from the template's residual phasors:
   for a phase error (δ_s, δ_p) the residual of line (n, j) is i(nδ_s + jδ_p) c_nj, and the
   least-squares (δ_s, δ_p) over all lines and sensors is the measurement, with its 2 × 2
   covariance. That covariance takes the lines for independent, which they are not (lines
   nearer than 1/T_block share their noise within a block, the template's error persists
   over blocks): on a development record (k1 = 0.127, θ_p = 1e-3) the polhode phase
   measurements scatter 1.9× their stated σ about the truth, their 32-block means 2.4×.
   So the stated σ of f_p is the filter's times √λ, λ the long-run variance of the
   polhode phase's normalised innovations by batch means (:class:`InnovationScale`); the
   filter itself is left as it is.
3. **Template**, c_nj^k for the spin harmonics up to fs (those above Nyquist alias and are
   fitted where they land) and the sidebands |j| ≤ J of the harmonics below Nyquist: each
   block's residual, demodulated at every line (after the block's constant and slope are
   taken off, the MC motion; a line's loss to that projection is divided out), is added
   with gain 1/min(blocks, ``memory``/T): a running mean at first, then an exponential
   memory that follows a decaying polhode's fading lines. The common rotation of the
   template (n α + j β, which a phase offset also gives) is kept fixed, so the phases
   carry it and learning cannot feed on tracking errors. J starts at the acquisition's 2
   and grows by 2 (to ``max_sidebands``) while the outermost sidebands are significant.
   The lines (0, j) at j f_p, next to the band, are learnt apart in the span of S (their
   part S S†c, which p̂ would take for MC motion): the block projection leaves a share of
   the MC motion at f − 1 Hz, f − 2 Hz … in every 1 s block's phasor at f, so the mean
   over blocks learns that motion as a line at f. That part comes instead from S†r (the
   residual before the projection) through a Butterworth high-pass at f_p/2, continuous
   across blocks, demodulated over the block with its gain divided out, in a running mean
   of its own from the first filtered block (the acquisition's, a 4 s fit with a cubic for
   the MC motion, is left behind). What is left is the MC motion at f itself, which one
   record cannot tell from a line: S(f)/(2 n) over n blocks.
4. **Output**: the block minus its sidebands j ≠ 0 (n = 0 included) at the updated phases,
   to the wrapped estimator; the rows it returns get the extras ``polhode_frequency``,
   ``polhode_frequency_std`` [Hz] and ``polhode_phase`` [rad] of the latest block at or
   before each row's data instant, and the attributes ``polhode_detected`` and the
   acquisition's figures. Their ``p_covariance`` carries, beside the estimator's own, what
   the template's learning error adds to p̂ (:meth:`PolhodeCanceller.template_covariance`):
   a line subtracted with the error δc puts 2 Re(δc e^{iΦ}) into the sensors, which p̂ sees
   as 2 Re(H(f) S†δc e^{iΦ}) (H the output filter at the line's frequency f). The variance
   of each line's S†δc is learnt from its block phasors projected by S† (the MC motion at
   f, which one record cannot tell from a line, among it): from the scatter of their means
   over groups of ``_GROUP`` blocks, since the 1 s blocks alias the MC motion at f ± 1 Hz,
   2 Hz … onto f and their phasors are correlated from block to block; scaled by the
   weight that the running mean / exponential memory gives its blocks, and by the shrunk
   coefficient's error over that variance (:func:`shrinkage_risk`, Stein's unbiased risk
   estimate: a weak line's subtracted k·ĉ errs by up to 2.2x more than k × var ĉ says), and
   by ν/(ν − 2) (:func:`predictive_factor`): the learnt variance is itself a draw of ν = 2/Σw²
   real degrees of freedom (w the weights of the group moments in it, two a complex group
   mean), and an error whose variance is so estimated has the predictive variance ν/(ν − 2)
   times the estimate (Student's t): 1.5 after 3 groups (24 s), 1.04 after 25 (200 s, the
   memory) and 1.02 in the memory's steady state. The
   lines (0, j) at j f_p, just above the band, are what counts.

Limits, in numbers in the README: a line closer to DC than about 1/T_block (T_block =
``block_duration``) is not learnt (the block's projection takes it with the MC motion: the
loss exceeds ``max_loss``), and lines closer than 1/(2 T_acq) are one line (a nearly
commensurate f_s/f_p): both are left to the estimator as they were.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import scipy.signal
from filterpy.kalman import predict, update

from models.phase import wrapped_phase
from models.sensors import pseudo_inverse
from models.validation import choice, fail, integer, positive

from ._inputs import check_block, check_samples
from ._polhode_search import (
    PolhodeSearch,
    aliased_harmonics,
    distinct_lines,
    search_polhode,
    spin_harmonics,
)
from ._threads import one_blas_thread
from .base import Estimates, Estimator

__all__ = ["POLHODE_MODES", "InnovationScale", "PolhodeCanceller", "PolhodeConfig", "PolhodeEstimator",
           "predictive_factor", "shrinkage_risk"]

POLHODE_MODES = ("auto", "on", "off")
_TWO_PI = 2.0 * math.pi
_GROUP = 8  # blocks per group mean of the template-covariance estimate (module notes, step 4)
_HIGHPASS_ORDER = 4  # Butterworth high-pass of S†r for the lines (0, j) (module notes, step 3)
_HIGHPASS_FRACTION = 0.5  # its corner over f_p
_HIGHPASS_SETTLE = 3  # blocks after a (re)start before it is used


@dataclass(frozen=True)
class PolhodeConfig:
    """Settings of the polhode stage (module notes).

    Attributes
    ----------
    mode : str
        ``"auto"`` (decide from the data), ``"on"`` (a polhode is there) or ``"off"`` (no stage).
    acquisition_duration : float
        Data of the decision and of the first template [s].
    block_duration : float
        Tracking block [s].
    max_sidebands : int
        Largest |j| of the template [1].
    memory : float
        Memory of the template once that much data is learnt [s].
    false_alarm : float
        Chance of detecting a polhode in noise alone [1].
    drift_prior : float
        1σ prior of the drift of either frequency [Hz/s].
    max_loss : float
        Largest share of a line the block projection may take for the line to be learnt [1].
    """

    mode: str = "auto"
    acquisition_duration: float = 4.0
    block_duration: float = 1.0
    max_sidebands: int = 24
    memory: float = 200.0
    false_alarm: float = 1e-6
    drift_prior: float = 1e-6
    max_loss: float = 0.5

    def __post_init__(self) -> None:
        choice("mode", self.mode, POLHODE_MODES)
        positive("acquisition_duration", self.acquisition_duration, "s")
        positive("block_duration", self.block_duration, "s")
        if self.acquisition_duration < self.block_duration:
            fail("acquisition_duration", f"a duration >= block_duration ({self.block_duration:g} s)",
                 self.acquisition_duration)
        integer("max_sidebands", self.max_sidebands, minimum=1)
        positive("memory", self.memory, "s")
        positive("false_alarm", self.false_alarm)
        positive("drift_prior", self.drift_prior, "Hz/s")
        positive("max_loss", self.max_loss)


def _powers(phase: float, step: float, tau: np.ndarray, count: int) -> np.ndarray:
    """e^{ik(phase + step·τ)} for k = 0 … count, shape (count + 1, len(τ)), by doubling."""
    e = np.empty((count + 1, tau.size), complex)
    e[0] = 1.0
    if count:
        e[1] = np.exp(1j * (phase + step * tau))
    k = 2
    while k <= count:
        take = min(k - 1, count - k + 1)
        np.multiply(e[1 : 1 + take], e[k - 1], out=e[k : k + take])
        k += take
    return e


def _signed_powers(phase: float, step: float, tau: np.ndarray, count: int) -> np.ndarray:
    """e^{ij(phase + step·τ)} for j = −count … count, shape (2 count + 1, len(τ))."""
    e = _powers(phase, step, tau, count)
    return np.concatenate([np.conj(e[:0:-1]), e])


def _weighted(response: np.ndarray, per_line: np.ndarray) -> np.ndarray:
    """Σ over lines of |H|² times each line's (3, 3) covariance, symmetric to the bit [m²]."""
    c = np.einsum("nj,njcd->cd", response, per_line)
    return 0.5 * (c + c.T)


def shrinkage_risk(ratio: np.ndarray) -> np.ndarray:
    """Stein's unbiased estimate of E|k·ĉ − c|² / v [1] for the positive-part shrinkage
    k = max(0, 1 − v/|ĉ|²) of a complex normal ĉ about c of variance v = E|ĉ − c|², from
    ``ratio`` = |ĉ|²/v: 1 + 1/ratio where ĉ is kept (ratio > 1), ratio − 1 where it is
    dropped. Two real dimensions, so the shrinkage's divergence term vanishes where it
    keeps ĉ. Unbiased, so negative for some draws: average before clipping."""
    ratio = np.asarray(ratio, dtype=float)
    return np.where(ratio > 1.0, 1.0 + 1.0 / np.maximum(ratio, 1.0), ratio - 1.0)


def predictive_factor(weight2: float) -> float:
    """ν/(ν − 2) for a variance learnt as a weighted mean of complex-normal second moments of
    Σw² = ``weight2`` (ν = 2/Σw² real degrees of freedom): the predictive variance of an error
    over that estimate (its Student-t variance) [1]. Infinite for ν <= 2 (one group): held
    at 3 (ν = 3) there, which only the blocks between the first and the second group (8–16 s)
    see."""
    return 1.0 / max(1.0 - float(weight2), 1.0 / 3.0)


def _kinematics(dt: float) -> np.ndarray:
    """F over ``dt`` of one phase's [ε, δω, ω̇] (constant acceleration)."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def _transition(dt: float) -> np.ndarray:
    """F over ``dt`` of both phases' [ε_s, δω_s, ω̇_s, ε_p, δω_p, ω̇_p] (block diagonal)."""
    f = np.zeros((6, 6))
    f[:3, :3] = f[3:, 3:] = _kinematics(dt)
    return f


class InnovationScale:
    """By how much a filter's normalised innovations u_k (unit variance, uncorrelated if its
    measurement model holds) exceed that model: their long-run variance by batch means,
    λ = max(1, mean over batches of (Σ_batch u)² / b), batches of b = ⌊√n⌋ of the n so far
    (the batch-means rule: b grows without bound and n/b too, so correlations shorter than
    a batch are counted, and a persistent bias as well, since the mean square is taken
    about zero). A state that is a weighted sum of the measurements, with weights smooth
    over a batch, has its variance scaled by about λ when the excess is uniform in time."""

    def __init__(self) -> None:
        self._cumulative = np.zeros(64)  # Σ_{i<k} u_i at index k
        self.count = 0

    def add(self, u: float) -> None:
        if self.count + 1 >= self._cumulative.size:
            self._cumulative = np.concatenate([self._cumulative, np.zeros(self._cumulative.size)])
        self._cumulative[self.count + 1] = self._cumulative[self.count] + u
        self.count += 1

    def factor(self) -> float:
        """λ [1]; 1 before the first innovation."""
        n = self.count
        if n == 0:
            return 1.0
        b = math.isqrt(n)
        groups = n // b
        sums = np.diff(self._cumulative[: groups * b + 1 : b])
        return max(1.0, float(sums @ sums) / (groups * b))


class PolhodeCanceller:
    """Tracks the spin and polhode phases and the template of lines n f_s + j f_p (module
    notes, steps 2–4) from the acquisition's :class:`~estimators._polhode_search.PolhodeSearch`.

    Parameters
    ----------
    search : PolhodeSearch
        The acquisition (its frequencies, lines and coefficients; phases zero at its centre).
    sample_rate : float
        fs [Hz].
    acquisition_samples : int
        Samples of the acquisition [1] (its centre is the phases' origin).
    config : PolhodeConfig
    sensor_direction : numpy.ndarray
        ``(K, 3)`` unit vectors ŝ^k [1]: the span of S for the lines (0, j) and the
        covariance the template's learning error adds to p̂ (:meth:`template_covariance`).
    """

    def __init__(self, search: PolhodeSearch, sample_rate: float, acquisition_samples: int,
                 config: PolhodeConfig, sensor_direction: np.ndarray) -> None:
        self.config = config
        fs = self.sample_rate = float(sample_rate)
        self.block_samples = m = check_block(config.block_duration, fs)
        k = search.coefficients.shape[1]
        self.f_s0, self.f_p0 = search.spin_frequency, search.polhode_frequency
        self._rate_s, self._rate_p = self.f_s0 / fs, self.f_p0 / fs
        i_ref = 0.5 * (acquisition_samples - 1)
        self._offset_s = -math.fmod(self._rate_s * i_ref, 1.0)
        self._offset_p = -math.fmod(self._rate_p * i_ref, 1.0)
        self._t_ref = i_ref / fs
        block = config.block_duration
        self.n_main = aliased_harmonics(self.f_s0, fs, block)
        self.n_side = spin_harmonics(self.f_s0, fs, block)
        jm = self.j_max = int(config.max_sidebands)
        self._tau = np.arange(m) - 0.5 * (m - 1)  # samples about the block centre
        q = np.column_stack([np.ones(m), self._tau])
        self._basis, _ = np.linalg.qr(q)
        # Lines: (n, j) on a grid n = 0 … n_main, j = −J_max … J_max; the learnable ones.
        n_grid, j_grid = np.meshgrid(np.arange(self.n_main + 1), np.arange(-jm, jm + 1), indexing="ij")
        grid = np.column_stack([n_grid.ravel(), j_grid.ravel()])
        side_ok = (grid[:, 1] == 0) | (grid[:, 0] <= self.n_side)
        half = (grid[:, 0] > 0) | (grid[:, 1] > 0)
        kept = distinct_lines(grid[side_ok & half], self.f_s0, self.f_p0, fs,
                              max(acquisition_samples / fs, block))
        mask = np.zeros(n_grid.shape, bool)
        mask[kept[:, 0], kept[:, 1] + jm] = True
        self._gain = self._projection_gain(n_grid * self._rate_s + j_grid * self._rate_p)
        mask &= self._gain >= 1.0 - config.max_loss
        self.mask = mask
        self._coef = np.zeros((self.n_main + 1, 2 * jm + 1, k), complex)
        for (n, j), c in zip(search.lines, search.coefficients):
            if n <= self.n_main and abs(j) <= jm and mask[n, j + jm]:
                self._coef[n, j + jm] = c
        self.sidebands = int(min(jm, np.max(np.abs(search.lines[:, 1])))) if search.lines.size else 1
        self._nj = (n_grid.astype(float), j_grid.astype(float))
        self.sigma2 = np.where(np.isfinite(search.noise_variance), search.noise_variance,
                               np.nanmax(search.noise_variance))
        self.count = np.full(k, max(1.0, acquisition_samples / m))  # prior weight [blocks]
        # Noise of each line's block phasor (N+1, 2J_max+1, K) [m²], for the growth test and
        # the shrinkage: white at first, then learnt from the phasors' scatter (the MC motion
        # at 1–10 Hz, coloured noise, the anti-alias roll-off among it).
        self._dvar = (self.sigma2 / m)[None, None, :] / np.maximum(self._gain, 1e-3)[..., None]
        self._memory_blocks = max(1.0, config.memory / block)
        # What the template's error adds to p̂: each line's block phasors projected by S†,
        # G times the second moment Re E[q̄ q̄ᴴ] of their means q̄ over groups of G blocks
        # (N+1, 2J_max+1, 3, 3) [m²] (a block phasor's variance if they are uncorrelated;
        # white noise at first); the weight of the learnt mean, Σ g_b² over its blocks.
        self._direction = np.asarray(sensor_direction, float)
        self._pinv = pseudo_inverse(self._direction)
        self._span = self._direction @ self._pinv  # S S† (K, K)
        self._qvar = np.einsum("ck,njk,dk->njcd", self._pinv, self._dvar, self._pinv)
        self._qsum = np.zeros(self._qvar.shape[:3], complex)
        self._qcount = self._groups = 0
        self._qweight2 = 0.0  # Σw² of the group moments in _qvar, 0 for the white prior (module notes, step 4)
        self._weight2 = self._weight2_span = 1.0 / float(np.max(self.count))
        self._line_cycles = n_grid * self._rate_s + j_grid * self._rate_p  # per sample
        self._response: np.ndarray | None = None  # |H|² per line, once the output filter is known
        self._pending: list[np.ndarray] = []  # per-line covariances of blocks before that
        self.covariance_history: list[np.ndarray | None] = []  # (3, 3) [m²] per block
        self._covariance_array = np.zeros((0, 3, 3))
        # The span of S in the lines (0, j): S†r high-passed across blocks (module notes).
        self._sos = scipy.signal.butter(_HIGHPASS_ORDER, _HIGHPASS_FRACTION * self.f_p0, "highpass", fs=fs,
                                        output="sos")
        j_all = np.arange(-jm, jm + 1)
        _, h = scipy.signal.sosfreqz(self._sos, worN=np.abs(j_all) * self.f_p0, fs=fs)
        self._hp_gain = np.where(j_all > 0, h, np.where(j_all < 0, np.conj(h), 1.0))  # H(j f_p), H(−f) = H(f)*
        self._hp_state: np.ndarray | None = None
        self._hp_blocks = 0
        self._span_count = 0.0  # blocks in the span part's mean
        # Filter on [ε_s, δω_s, ω̇_s, ε_p, δω_p, ω̇_p] (rad, rad/s, rad/s²), zero at the reference.
        # f_p ∝ f_s (Eq. 3–4, θ_p fixed): a drift of the spin drifts the polhode by f_p/f_s of it.
        sd = _TWO_PI * config.drift_prior
        sd_p = sd * self.f_p0 / self.f_s0
        self._x = np.zeros((6, 1))
        self._p = np.diag([1e-8, (_TWO_PI * 3.0 * search.spin_frequency_std) ** 2, sd * sd,
                           1e-6, (_TWO_PI * 3.0 * search.polhode_frequency_std + 0.01 / acquisition_samples * fs) ** 2,
                           sd_p * sd_p])
        self.prior_covariance = self._p.copy()
        self._h = np.zeros((2, 6))
        self._h[0, 0] = self._h[1, 3] = 1.0
        # The prior holds where the phases are zero, at the acquisition's centre (t = 0), not at
        # the first block: the first block is predicted from there, so that its phases carry
        # the frequency prior's spread over the time between (a 3.6 mHz error of f_p from the
        # acquisition is 0.03 rad 1.5 s away, 30x a prior of 1 mrad held at the block).
        self._time = 0.0
        self._index = 0  # global index of the next block's first sample
        self.history: list[tuple[float, float, float, float]] = []  # (t, f_p, σ f_p, φ_p) per block
        # (t [s] from the acquisition's centre, ε_s, ε_p [rad], R_ss, R_sp, R_pp [rad²]) per block measured
        self.phase_measurements: list[tuple[float, float, float, float, float, float]] = []
        # The phase measurements' errors exceed their stated covariance and are correlated
        # over blocks (module notes, step 2): the stated σ of f_p is the filter's times √λ
        # of its polhode-phase innovations.
        self.innovation_scale = InnovationScale()
        self._history_array = np.zeros((0, 4))

    # ------------------------------------------------------------------ helpers
    def _projection_gain(self, cycles: np.ndarray) -> np.ndarray:
        """1 − ‖Qᵀu‖²/M for u = e^{2πiντ} at ν = ``cycles`` per sample: what of a line the
        block's constant-and-slope projection leaves [1]."""
        u = np.exp(1j * _TWO_PI * np.multiply.outer(cycles, self._tau))  # (..., M)
        proj = u @ self._basis  # (..., 2)
        return 1.0 - np.sum(np.abs(proj) ** 2, axis=-1) / self._tau.size

    def _phases(self, i0: int, x: np.ndarray) -> tuple[float, float, float, float]:
        """Centre phases and per-sample steps of the block starting at ``i0`` [rad]."""
        m = self.block_samples
        half = 0.5 * (m - 1)
        c_s = float(wrapped_phase(np.array([i0]), self._rate_s, offset=self._offset_s)[0]) \
            + _TWO_PI * self._rate_s * half + x[0]
        c_p = float(wrapped_phase(np.array([i0]), self._rate_p, offset=self._offset_p)[0]) \
            + _TWO_PI * self._rate_p * half + x[3]
        fs = self.sample_rate
        return c_s, _TWO_PI * self._rate_s + x[1] / fs, c_p, _TWO_PI * self._rate_p + x[4] / fs

    def _exponentials(self, phases: tuple[float, float, float, float], tau: np.ndarray, j: int
                      ) -> tuple[np.ndarray, np.ndarray]:
        c_s, d_s, c_p, d_p = phases
        return _powers(c_s, d_s, tau, self.n_main), _signed_powers(c_p, d_p, tau, j)

    def _evaluate(self, coef: np.ndarray, e_s: np.ndarray, e_p: np.ndarray, j: int, sidebands_only: bool
                  ) -> np.ndarray:
        """The template (M, K) [m] of ``coef`` (N+1, 2J_max+1, K) over |j'| <= j: 2 Re Σ c e^{iΦ}."""
        jm = self.j_max
        n_side = self.n_side + 1
        k = coef.shape[2]
        part = coef[:n_side, jm - j : jm + j + 1] * self.mask[:n_side, jm - j : jm + j + 1, None]
        if sidebands_only:
            part = part.copy()
            part[:, j] = 0.0
        f = (part.transpose(0, 2, 1).reshape(n_side * k, 2 * j + 1) @ e_p).reshape(n_side, k, -1)
        out = np.einsum("nt,nkt->tk", e_s[:n_side], f)
        if not sidebands_only and self.n_main >= n_side:  # the aliased harmonics (j = 0)
            main = coef[n_side:, jm] * self.mask[n_side:, jm, None]
            out += (e_s[n_side:].T @ main)
        return 2.0 * out.real

    # ------------------------------------------------------------------ streaming
    def process(self, zb: np.ndarray) -> np.ndarray:
        """Track and learn on one block (M, K) [m] (NaN: missing); return it without its
        sidebands j ≠ 0."""
        fs = self.sample_rate
        m = self.block_samples
        jm, j = self.j_max, self.sidebands
        i0 = self._index
        self._index += m
        t = (i0 + 0.5 * (m - 1)) / fs - self._t_ref
        self._x, self._p = predict(self._x, self._p, F=_transition(t - self._time), Q=np.zeros((6, 6)))
        self._time = t
        x_prior = self._x[:, 0].copy()
        phases = self._phases(i0, x_prior)
        e_s, e_p = self._exponentials(phases, self._tau, j)
        good = np.all(np.isfinite(zb), axis=0)
        zg = np.where(good[None, :], zb, 0.0)
        coef = self._coef
        resid = zg - self._evaluate(coef, e_s, e_p, j, sidebands_only=False)
        span_phasors = self._span_phasors(resid, e_p, j, good)
        resid -= self._basis @ (self._basis.T @ resid)
        # Residual phasors per line, the projection's loss divided out.
        sl = slice(jm - j, jm + j + 1)
        n_side = self.n_side + 1
        k = zb.shape[1]
        demod = np.zeros((self.n_main + 1, 2 * j + 1, k), complex)
        a = np.conj(e_s[:n_side])[:, None, :] * resid.T[None, :, :]  # (n, K, M)
        demod[:n_side] = (a.reshape(n_side * k, m) @ np.conj(e_p).T).reshape(n_side, k, 2 * j + 1) \
            .transpose(0, 2, 1)
        demod[n_side:, j] = np.conj(e_s[n_side:]) @ resid
        gain = self._gain[:, sl]
        mask = self.mask[:, sl] & (gain > 0)
        demod = np.where(mask[..., None], demod / (m * np.where(mask, gain, 1.0))[..., None], 0.0)
        demod[:, :, ~good] = 0.0
        # Phase measurement from the phasors: D ≈ i(n δ_s + j δ_p) c.
        n_w, j_w = self._nj[0][:, sl], self._nj[1][:, sl]
        c = coef[:, sl]
        va, vb = 1j * n_w[..., None] * c, 1j * j_w[..., None] * c
        w = np.where(mask[..., None] & good[None, None, :], m * gain[..., None] / self.sigma2[None, None, :], 0.0)
        normal = np.array([[np.sum(w * (np.conj(u) * v).real) for v in (va, vb)] for u in (va, vb)])
        rhs = np.array([np.sum(w * (np.conj(u) * demod).real) for u in (va, vb)])
        if np.all(np.isfinite(normal)) and np.linalg.det(normal) > 0 and good.any():
            cov = np.linalg.inv(normal)
            delta = cov @ rhs
            # The stated covariance scaled by the fit's χ²/dof when above 1 (Birge ratio): lines
            # not yet learnt, or leaking into a neighbour within the block, make the phasors
            # scatter more than their noise, and the measurement is then worth less.
            fit = demod - va * delta[0] - vb * delta[1]
            terms = 2 * int(np.count_nonzero(w))
            chi2 = float(np.sum(w * np.abs(fit) ** 2)) / max(terms - 2, 1)
            meas = np.array([[x_prior[0] + delta[0]], [x_prior[3] + delta[1]]])
            r = cov * max(1.0, chi2)
            s_pp = float(self._p[3, 3] + r[1, 1])  # the polhode phase's innovation variance (H P Hᵀ + R)
            self.innovation_scale.add(float(delta[1]) / math.sqrt(s_pp))
            self._x, self._p = update(self._x, self._p, meas, r, self._h)
            self.phase_measurements.append((t, float(meas[0, 0]), float(meas[1, 0]), float(r[0, 0]), float(r[0, 1]),
                                            float(r[1, 1])))
        else:
            cov = None
        x_post = self._x[:, 0]
        ds, dp = x_post[0] - x_prior[0], x_post[3] - x_prior[3]
        rotation = n_w * ds + j_w * dp
        if span_phasors is not None:  # the lines (0, j): their span of S from the high-passed S†r
            demod[0] = np.where(mask[0][:, None], demod[0] + span_phasors - demod[0] @ self._span.T, demod[0])
        demod = demod - np.where(mask[..., None], 1j * rotation[..., None] * c, 0.0)
        # Noise and template learning (running mean, then exponential memory).
        dof = m - self._basis.shape[1]
        gain_k = 1.0 / np.minimum(self.count + 1.0, self._memory_blocks)
        var = np.einsum("ij,ij->j", resid, resid) / dof
        self.sigma2 = np.where(good, (1.0 - gain_k) * self.sigma2 + gain_k * var, self.sigma2)
        dvar = self._dvar[:, sl]
        self._dvar[:, sl] = np.where(mask[..., None] & good[None, None, :],
                                     (1.0 - gain_k) * dvar + gain_k * np.abs(demod) ** 2, dvar)
        step = demod * gain_k[None, None, :]
        if cov is not None:  # the common rotation stays with the phases
            proj = np.array([np.sum(w * (np.conj(u) * step).real) for u in (va, vb)])
            alpha = cov @ proj
            step = step - (alpha[0] * va + alpha[1] * vb)
        step[:, :, ~good] = 0.0
        coef[:, sl] += np.where(mask[..., None], step, 0.0)
        if span_phasors is not None:
            # The span part of the lines (0, j) is a running mean of its own from the first
            # high-passed block on (the acquisition's, fitted over 4 s with a cubic for the
            # MC motion, is left behind), then the same exponential memory.
            self._span_count += 1.0
            extra = 1.0 / min(self._span_count, self._memory_blocks) - gain_k
            span_step = (demod[0] @ self._span.T) * extra[None, :]
            coef[0, sl] += np.where(mask[0][:, None], span_step, 0.0)
        self.count = np.where(good, self.count + 1.0, self.count)
        keep = self._keep()
        self._learn_covariance(demod, mask, good, j, self._risk())
        self._grow()
        # The block without its sidebands, at the updated phases.
        phases = self._phases(i0, x_post)
        e_s, e_p = self._exponentials(phases, self._tau, j)
        clean = zb - self._evaluate(self._coef * keep, e_s, e_p, j, sidebands_only=True)
        f_p = self.f_p0 + x_post[4] / _TWO_PI
        f_std = math.sqrt(self.innovation_scale.factor() * max(self._p[4, 4], 0.0)) / _TWO_PI
        self.history.append((t + self._t_ref, f_p, f_std, float(np.mod(phases[2] + math.pi, _TWO_PI) - math.pi)))
        return clean

    def _span_phasors(self, resid: np.ndarray, e_p: np.ndarray, j: int, good: np.ndarray) -> np.ndarray | None:
        """Phasors (2j+1, K) [m] of the lines (0, j') in the span of S: S†r (r the residual
        before the block's constant-and-slope projection) high-passed across blocks at
        ``_HIGHPASS_FRACTION`` f_p, demodulated over the block, its gain divided out, mapped
        back by S. None while the filter settles (after a block with missing samples).

        The block projection takes the MC motion below ~1 Hz out of every line's phasor,
        but not evenly: its share at f − 1 Hz, f − 2 Hz … is the same in every 1 s block,
        so the mean over blocks learns the MC motion there as a line at f (the aliasing of
        the module notes). The high-pass takes the motion below f_p out without it.
        """
        if not good.all():
            self._hp_state, self._hp_blocks = None, 0
            return None
        y = resid @ self._pinv.T  # (M, 3)
        if self._hp_state is None:
            self._hp_state = np.zeros((self._sos.shape[0], 2, 3))
        y, self._hp_state = scipy.signal.sosfilt(self._sos, y, axis=0, zi=self._hp_state)
        self._hp_blocks += 1
        if self._hp_blocks <= _HIGHPASS_SETTLE:
            return None
        jm = self.j_max
        q = (np.conj(e_p) @ y) / (y.shape[0] * self._hp_gain[jm - j : jm + j + 1, None])  # (2j+1, 3)
        return q @ self._direction.T  # S q of each line (2j+1, K)

    def _learn_covariance(self, demod: np.ndarray, mask: np.ndarray, good: np.ndarray, j: int,
                          risk: np.ndarray) -> None:
        """Add this block's projected phasors to the group mean (a group of ``_GROUP`` blocks
        without missing samples updates the lines' moments) and append the block's per-line
        covariance of the template error in p̂ (before the output filter); ``risk`` the
        shrunk coefficients' errors over their variances, :meth:`_risk`."""
        jm = self.j_max
        sl = slice(jm - j, jm + j + 1)
        g = 1.0 / min(float(np.max(self.count)), self._memory_blocks)
        self._weight2 = (1.0 - g) ** 2 * self._weight2 + g * g
        if self._span_count:  # the lines (0, j), with the span part's own mean (in ``process``)
            gs = 1.0 / min(self._span_count, self._memory_blocks)
            self._weight2_span = (1.0 - gs) ** 2 * self._weight2_span + gs * gs
        else:
            self._weight2_span = self._weight2
        if not good.all():
            self._qsum[:] = 0.0
            self._qcount = 0
        else:
            self._qsum[:, sl] += np.einsum("ck,njk->njc", self._pinv, demod)
            self._qcount += 1
            if self._qcount == _GROUP:
                mean = self._qsum / _GROUP
                moment = _GROUP * np.einsum("njc,njd->njcd", mean, np.conj(mean)).real
                self._groups += 1
                gg = 1.0 / min(self._groups, self._memory_blocks / _GROUP)
                live = self.mask & (np.abs(self._nj[1]) <= j)
                self._qvar = np.where(live[..., None, None], (1.0 - gg) * self._qvar + gg * moment, self._qvar)
                self._qweight2 = (1.0 - gg) ** 2 * self._qweight2 + gg * gg
                self._qsum[:] = 0.0
                self._qcount = 0
        # Subtracted lines only (j ≠ 0, |j| ≤ J, learnable), each weighted by its shrunk
        # coefficients' error over their variance (mean over the sensors, clipped at 0).
        risk = np.maximum(risk.mean(axis=2), 0.0)
        live = self.mask & (np.abs(self._nj[1]) <= self.sidebands) & (self._nj[1] != 0)
        weight2 = np.full(self._qvar.shape[0], self._weight2)
        weight2[0] = self._weight2_span
        per_line = 2.0 * predictive_factor(self._qweight2) * (weight2[:, None] * np.where(live, risk, 0.0))[..., None, None] * self._qvar
        if self._response is None:
            self._pending.append(per_line)
            self.covariance_history.append(None)
        else:
            self.covariance_history.append(_weighted(self._response, per_line))

    @property
    def response(self) -> np.ndarray | None:
        """|H(f)|² [1] of the output filter at every line, once :meth:`set_output_filter` is called."""
        return self._response

    def set_output_filter(self, taps: np.ndarray) -> None:
        """The taps [1] at fs through which the estimator sees p: |H(f)|² at every line
        (aliased where fs folds it) weights the lines' covariances, of the blocks so far too."""
        taps = np.asarray(taps, dtype=float)
        k = np.arange(taps.size)
        response = np.empty(self._line_cycles.shape)
        for row in range(response.shape[0]):
            h = np.exp(-1j * _TWO_PI * np.multiply.outer(self._line_cycles[row], k)) @ taps
            response[row] = np.abs(h) ** 2
        self._response = response
        hist = self.covariance_history
        first = len(hist) - len(self._pending)
        for i, per_line in enumerate(self._pending):
            hist[first + i] = _weighted(response, per_line)
        self._pending = []
        self._covariance_array = np.zeros((0, 3, 3))

    def template_covariance(self) -> np.ndarray:
        """The covariance (blocks, 3, 3) [m²] the template's error adds to p̂, per block
        (NaN for blocks before :meth:`set_output_filter`)."""
        done, hist = self._covariance_array.shape[0], self.covariance_history
        if done < len(hist):
            more = np.array([np.full((3, 3), np.nan) if c is None else c for c in hist[done:]]).reshape(-1, 3, 3)
            self._covariance_array = np.concatenate([self._covariance_array, more])
        return self._covariance_array

    def history_array(self) -> np.ndarray:
        """:attr:`history` as a (blocks, 4) array, extended by the blocks since the last call."""
        done = self._history_array.shape[0]
        if done < len(self.history):
            self._history_array = np.vstack([self._history_array, np.array(self.history[done:])])
        return self._history_array

    def _shrunk(self) -> np.ndarray:
        """The template as subtracted: each coefficient times max(0, 1 − var ĉ/|ĉ|²) (var ĉ a
        block phasor's variance over the blocks learnt), so a line that stands above its
        noise is taken out whole, one that does not (fading with a decaying polhode, or never
        there) is not, and its learning noise — the MC motion near DC among it — is not
        added to the data; in between the factor moves smoothly, without a jump."""
        return self._coef * self._keep()

    def _keep(self) -> np.ndarray:
        """The shrinkage factors max(0, 1 − var ĉ/|ĉ|²) (N+1, 2J_max+1, K) [1] of :meth:`_shrunk`."""
        var = self._dvar / np.minimum(self.count, self._memory_blocks)[None, None, :]
        power = np.abs(self._coef) ** 2
        return np.clip(1.0 - var / np.maximum(power, 1e-300), 0.0, 1.0)

    def _risk(self) -> np.ndarray:
        """The error of each shrunk coefficient keep·ĉ over var ĉ (N+1, 2J_max+1, K) [1]:
        Stein's unbiased risk estimate for ĉ complex normal about its line c, 1 + var/|ĉ|²
        where the coefficient is kept and |ĉ|²/var − 1 where it is dropped (unbiased, so it
        may be negative for one coefficient; its mean over the sensors is clipped at 0).
        keep × var ĉ, what it replaces, is its limit for a strong line only: for a line of
        power s·var ĉ the error is 1.5x that at s = 0, 2.2x at s = 0.5–2, 1.25x at s = 10."""
        var = self._dvar / np.minimum(self.count, self._memory_blocks)[None, None, :]
        return shrinkage_risk(np.abs(self._coef) ** 2 / np.maximum(var, 1e-300))

    def _grow(self) -> None:
        """Widen the template by two sidebands while its outermost ones stand above their noise."""
        j = self.sidebands
        if j >= self.j_max or len(self.history) % 8:
            return
        jm = self.j_max
        edge = self._coef[:, [jm - j, jm + j]]
        live = self.mask[:, [jm - j, jm + j]]
        if not live.any():
            return
        # Variance of a learnt coefficient: a block phasor's, averaged over its memory.
        var = self._dvar[:, [jm - j, jm + j]] / np.minimum(self.count, self._memory_blocks)[None, None, :]
        snr2 = np.where(live[..., None], np.abs(edge) ** 2 / var, 0.0)
        terms = live.sum() * edge.shape[2]
        if snr2.sum() > terms + 5.0 * math.sqrt(terms):
            self.sidebands = min(jm, j + 2)
    
    def tail(self, zb: np.ndarray) -> np.ndarray:
        """The last, partial block (m < M samples) without its sidebands, at the predicted
        phases (nothing learnt)."""
        m = zb.shape[0]
        fs = self.sample_rate
        t = (self._index + 0.5 * (self.block_samples - 1)) / fs - self._t_ref
        x = _transition(t - self._time) @ self._x[:, 0]
        phases = self._phases(self._index, x)
        tau = self._tau[:m]
        e_s, e_p = self._exponentials(phases, tau, self.sidebands)
        self._index += m
        return zb - self._evaluate(self._shrunk(), e_s, e_p, self.sidebands, sidebands_only=True)


class PolhodeEstimator:
    """Either estimator behind the polhode stage (module notes); an
    :class:`~estimators.base.Estimator`.

    Parameters
    ----------
    core : Estimator
        The estimator the data go to (``BatchLSEstimator`` or ``KalmanEstimator``).
    config : PolhodeConfig, optional
    """

    def __init__(self, core: Estimator, config: PolhodeConfig | None = None) -> None:
        self.core = core
        self.polhode_config = config or PolhodeConfig()
        if self.polhode_config.mode == "off":
            fail("mode", "'auto' or 'on' for the polhode stage ('off': use the estimator alone)", "off")
        self.sample_rate = core.sample_rate
        self.sensor_direction = core.sensor_direction
        self.config = core.config
        self.acquisition_samples = round(self.polhode_config.acquisition_duration * self.sample_rate)
        self._pending: list[np.ndarray] = []
        self._held = 0
        self.search: PolhodeSearch | None = None
        self.canceller: PolhodeCanceller | None = None
        self._decided = False
        self._buffer = np.zeros((0, self.sensor_direction.shape[0]))

    # ------------------------------------------------------------------ contract
    @property
    def output_filter(self) -> np.ndarray:
        return self.core.output_filter

    @property
    def latency(self) -> float:
        return self.core.latency

    @property
    def samples_needed(self) -> int:
        """Samples before :meth:`step` can give a row: the acquisition is held until decided."""
        return max(self.core.samples_needed, self.acquisition_samples)

    @property
    def record_samples_needed(self) -> int:
        """Samples of the shortest record that gives a row (:meth:`step`, then
        :meth:`finish`): a record shorter than the acquisition goes to the estimator
        undecided (:meth:`finish`), so the estimator's own need."""
        return self.core.samples_needed

    @property
    def detected(self) -> bool | None:
        """Whether a polhode was found; None before the decision."""
        return None if not self._decided else self.canceller is not None

    @property
    def attributes(self) -> dict[str, Any]:
        out: dict[str, Any] = {"polhode_config": str(asdict(self.polhode_config))}
        if self._decided:
            s = self.search
            out["polhode_detected"] = self.canceller is not None
            if s is not None:
                out.update(polhode_statistic=s.statistic, polhode_terms=s.count,
                           polhode_false_alarm_probability=s.false_alarm_probability,
                           polhode_acquisition_frequency=s.polhode_frequency)
            if self.canceller is not None:
                out["polhode_sidebands"] = self.canceller.sidebands
        return out

    # ------------------------------------------------------------------ streaming
    @one_blas_thread
    def step(self, z: np.ndarray) -> Estimates:
        """Feed the next samples (n, K) [m] (NaN: missing); return the rows completed."""
        z = check_samples(z, self.sensor_direction.shape[0])
        if not self._decided:
            self._pending.append(z)
            self._held += z.shape[0]
            if self._held < self.acquisition_samples:
                return self._decorate(self.core.step(z[:0]))
            data = np.concatenate(self._pending)
            self._pending = []
            self._decide(data[: self.acquisition_samples])
            z = data
        if self.canceller is None:
            return self._decorate(self.core.step(z))
        return self._cleaned(z)

    @one_blas_thread
    def finish(self) -> Estimates:
        """End of the record: undecided data go to the estimator as they are; a partial
        block is cleaned at the predicted phases."""
        parts = []
        if not self._decided:
            data = np.concatenate(self._pending) if self._pending else self._buffer[:0]
            self._pending = []
            self._decided = True
            parts.append(self._decorate(self.core.step(data)))
        elif self.canceller is not None and self._buffer.shape[0]:
            tail, self._buffer = self.canceller.tail(self._buffer), self._buffer[:0]
            parts.append(self._core_step(tail))
        parts.append(self._core_step(None))
        return Estimates.concatenate(parts, parts[-1])

    def _decide(self, acquisition: np.ndarray) -> None:
        mode = self.polhode_config.mode
        try:
            self.search = search_polhode(acquisition, self.sample_rate,
                                         false_alarm=self.polhode_config.false_alarm,
                                         block_duration=self.polhode_config.block_duration,
                                         refine=None if mode == "auto" else True)
        except ValueError:
            if mode == "on":
                raise
            self.search = None
        self._decided = True
        if self.search is not None and (self.search.detected or mode == "on"):
            self.canceller = PolhodeCanceller(self.search, self.sample_rate, self.acquisition_samples,
                                              self.polhode_config, self.sensor_direction)

    def _cleaned(self, z: np.ndarray) -> Estimates:
        """The estimator's rows from the blocks of ``z`` without their sidebands. Until the
        estimator gives its first rows (its output filter is then settled) it gets one block
        at a time, so the template covariance of every block is weighted by that filter."""
        canceller = self.canceller
        buf = np.concatenate([self._buffer, z]) if self._buffer.size else z
        m = canceller.block_samples
        blocks = buf.shape[0] // m
        self._buffer = buf[blocks * m :].copy()
        parts, b = [], 0
        while b < blocks and canceller.response is None:
            parts.append(self._core_step(canceller.process(buf[b * m : (b + 1) * m])))
            b += 1
        if b < blocks:
            out = [canceller.process(buf[i * m : (i + 1) * m]) for i in range(b, blocks)]
            parts.append(self._core_step(np.concatenate(out)))
        if not parts:
            parts.append(self._core_step(buf[:0]))
        return Estimates.concatenate(parts, parts[-1])

    def _core_step(self, z: np.ndarray | None) -> Estimates:
        """The estimator's rows from ``z`` (None: its ``finish``); its output filter goes to
        the canceller with its first rows."""
        est = self.core.finish() if z is None else self.core.step(z)
        if len(est) and self.canceller is not None and self.canceller.response is None:
            self.canceller.set_output_filter(self.core.output_filter)
        return self._decorate(est)

    def _decorate(self, est: Estimates) -> Estimates:
        """The rows with the polhode extras (when found) and the stage's attributes."""
        attrs = {**est.attributes, **self.attributes}
        extras = dict(est.extras)
        if self.canceller is not None:
            hist = self.canceller.history_array()
            t_data = est.time + self.core.delay - self.core.start_time if len(est) else est.time
            if hist.shape[0]:
                i = np.clip(np.searchsorted(hist[:, 0], t_data, side="right") - 1, 0, hist.shape[0] - 1)
                rows = hist[i]
            else:
                rows = np.full((len(est), 4), np.nan)
            extras.update(polhode_frequency=rows[:, 1], polhode_frequency_std=rows[:, 2],
                          polhode_phase=rows[:, 3])
            if hist.shape[0] and len(est):
                added = self.canceller.template_covariance()[i]
                cov = est.p_covariance + np.where(np.isfinite(added), added, 0.0)
                return Estimates(est.time, est.p, cov, est.spin_frequency, est.spin_frequency_std, extras, attrs)
        return Estimates(est.time, est.p, est.p_covariance, est.spin_frequency, est.spin_frequency_std, extras,
                         attrs)
