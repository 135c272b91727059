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
2. **Tracking**, :class:`PolhodeCanceller` (:mod:`estimators._polhode_track`), in blocks of
   ``block_duration``: both phases φ_s(t) = 2π f_s0 t + ε_s and φ_p(t) = 2π f_p0 t + ε_p
   (exact references of integer cycles, :func:`models.phase.wrapped_phase`), a Kalman
   filter (filterpy) on [ε, δω, ω̇] of each, without process noise, so that its state is
   the weighted least-squares fit of the phase measurements (``phase_measurements``) with
   the acquisition's prior (``prior_covariance``). The prior holds at the acquisition's
   centre, where the phases are zero (t = 0), not at the first block: the first block is
   predicted from there, so its phases carry the frequency prior's spread over the time
   between. Each block is measured from the template's residual phasors: for a phase
   error (δ_s, δ_p) the residual of line (n, j) is i(nδ_s + jδ_p) c_nj, and the
   least-squares (δ_s, δ_p) over all lines and sensors is the measurement, with its 2 × 2
   covariance. That covariance takes the lines for independent, which they are not (lines
   nearer than 1/T_block share their noise within a block, the template's error persists
   over blocks), so the stated σ of f_p is the filter's times √λ, λ the long-run variance
   of the polhode phase's normalised innovations by batch means (:class:`InnovationScale`);
   the filter itself is left as it is.
3. **Template** (:mod:`estimators._polhode_template`), c_nj^k for the spin harmonics up to
   fs (those above Nyquist alias and are fitted where they land) and the sidebands
   |j| ≤ J of the harmonics below Nyquist: each block's residual, demodulated at every line
   (after the block's constant and slope are taken off, the MC motion; a line's loss to
   that projection is divided out), is added with gain 1/min(blocks, ``memory``/T): a
   running mean at first, then an exponential memory that follows a decaying polhode's
   fading lines. The common rotation of the template (n α + j β, which a phase offset also
   gives) is kept fixed, so the phases carry it and learning cannot feed on tracking
   errors. J starts at the acquisition's 2 and grows by 2 (to ``max_sidebands``) while the
   outermost sidebands are significant. The lines (0, j) at j f_p, next to the band, are
   learnt apart in the span of S (their part S S†c, which p̂ would take for MC motion): the
   block projection leaves a share of the MC motion at f − 1 Hz, f − 2 Hz … in every 1 s
   block's phasor at f, so the mean over blocks would learn that motion as a line at f.
   That part comes instead from S†r (the residual before the projection) through a
   Butterworth high-pass at f_p/2, continuous across blocks, demodulated over the block
   with its gain divided out, in a running mean of its own from the first filtered block
   (the acquisition's, a fit with a cubic for the MC motion, is left behind). What is left
   is the MC motion at f itself, which one record cannot tell from a line: S(f)/(2 n) over
   n blocks. Each coefficient is subtracted shrunk by max(0, 1 − var ĉ/|ĉ|²), so a line
   that does not stand above its noise adds no learning noise to the data.
4. **Output**: the block minus its sidebands j ≠ 0 (n = 0 included) at the updated phases,
   to the wrapped estimator; the rows it returns get the extras ``polhode_frequency``,
   ``polhode_frequency_std`` [Hz] and ``polhode_phase`` [rad] of the latest block at or
   before each row's data instant, and the attributes ``polhode_detected`` and the
   acquisition's figures. Their ``p_covariance`` carries, beside the estimator's own, what
   the template's learning error adds to p̂ (:meth:`PolhodeCanceller.template_covariance`,
   :mod:`estimators._polhode_error`): a line subtracted with the error δc puts
   2 Re(δc e^{iΦ}) into the sensors, which p̂ sees as 2 Re(H(f) S†δc e^{iΦ}) (H the output
   filter at the line's frequency f). The variance of each line's S†δc is learnt from its
   block phasors projected by S† (the MC motion at f among it), from the scatter of their
   means over groups of blocks, since the 1 s blocks alias the MC motion at f ± 1 Hz,
   2 Hz … onto f and their phasors are correlated from block to block; it is scaled by the
   weight that the running mean or memory gives its blocks, by the shrunk coefficient's
   error over that variance (:func:`shrinkage_risk`, Stein's unbiased risk estimate, which
   a weak line's error exceeds k × var ĉ by), and by ν/(ν − 2) (:func:`predictive_factor`):
   the learnt variance is itself a draw of ν = 2/Σw² real degrees of freedom (w the weights
   of the group moments in it, two a complex group mean), and an error whose variance is so
   estimated has the predictive variance ν/(ν − 2) times the estimate (Student's t). The
   lines (0, j) at j f_p, just above the band, are what counts.

Limits: a line closer to DC than about 1/T_block (T_block = ``block_duration``) is not
learnt (the block's projection takes it with the MC motion: the loss exceeds
``max_loss``), and lines closer than 1/(2 T_acq) are one line (a nearly commensurate
f_s/f_p): both are left to the estimator as they were.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from models.sensors import pseudo_inverse
from models.validation import choice, fail, integer, positive

from ._inputs import check_block, check_samples
from ._polhode_error import (
    ErrorMoments,
    initial_moments,
    learn_moments,
    line_covariances,
    line_response,
    predictive_factor,
    weighted,
)
from ._polhode_search import PolhodeSearch, search_polhode
from ._polhode_template import (
    LineGrid,
    SpanFilter,
    Template,
    demodulate,
    exponentials,
    grow,
    initial_template,
    learn_template,
    line_grid,
    rotated_phasors,
    shrinkage_factors,
    shrinkage_risk,
    span_filter,
    span_phasors,
    template_risk,
    template_values,
)
from ._polhode_track import (
    InnovationScale,
    PhaseMeasurement,
    PhaseReference,
    PhaseTrack,
    RotationBasis,
    block_phases,
    block_time,
    initial_track,
    measure_phases,
    phase_reference,
    predict_track,
    rotation_basis,
    transition,
    update_track,
)
from ._threads import one_blas_thread
from .base import Estimates, Estimator
from .choices import POLHODE_MODES

__all__ = ["InnovationScale", "PolhodeCanceller", "PolhodeConfig", "PolhodeEstimator", "predictive_factor",
           "shrinkage_risk"]

_TWO_PI = 2.0 * math.pi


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


class PolhodeCanceller:
    """Tracks the spin and polhode phases and the template of lines n f_s + j f_p (module
    notes, steps 2–4) from the acquisition's :class:`~estimators._polhode_search.PolhodeSearch`.

    The steps are pure functions over the state records held here: the phases' references
    and Kalman filter (:mod:`estimators._polhode_track`), the lines and their template
    (:mod:`estimators._polhode_template`) and what its error adds to p̂
    (:mod:`estimators._polhode_error`); the class keeps the records and runs the steps.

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

    Attributes
    ----------
    reference : PhaseReference
        The phases' exact references (f_s0, f_p0, zero at the acquisition's centre).
    grid : LineGrid
        The lines and which of them are learnt.
    track : PhaseTrack
        The Kalman filter on both phases; ``prior_covariance`` its prior (6, 6).
    template : Template
        The learnt lines (``template.sidebands``: the |j| subtracted).
    history : list of tuple
        (t [s], f_p [Hz], σ f_p [Hz], φ_p [rad]) per block.
    phase_measurements : list of tuple
        (t [s] from the acquisition's centre, ε_s, ε_p [rad], R_ss, R_sp, R_pp [rad²]) per
        block measured.
    """

    def __init__(self, search: PolhodeSearch, sample_rate: float, acquisition_samples: int,
                 config: PolhodeConfig, sensor_direction: np.ndarray) -> None:
        self.config = config
        fs = self.sample_rate = float(sample_rate)
        self.block_samples = check_block(config.block_duration, fs)
        self.reference: PhaseReference = phase_reference(search.spin_frequency, search.polhode_frequency, fs,
                                                         acquisition_samples, self.block_samples)
        self.grid: LineGrid = line_grid(self.reference, acquisition_samples, block_duration=config.block_duration,
                                        max_sidebands=config.max_sidebands, max_loss=config.max_loss,
                                        memory=config.memory)
        self.template: Template = initial_template(search, self.grid, acquisition_samples, self.block_samples)
        self._direction = np.asarray(sensor_direction, float)
        self._pinv = pseudo_inverse(self._direction)
        self._span = self._direction @ self._pinv  # S S† (K, K)
        self.moments: ErrorMoments = initial_moments(self.template, self._pinv)
        self.span_filter: SpanFilter = span_filter(self.reference.polhode_frequency, fs, self.grid.j_max)
        self.track: PhaseTrack = initial_track(search.spin_frequency_std, search.polhode_frequency_std,
                                               self.reference, config.drift_prior, acquisition_samples)
        self.prior_covariance = self.track.P.copy()
        # The phase measurements' errors exceed their stated covariance and are correlated
        # over blocks (module notes, step 2): the stated σ of f_p is the filter's times √λ
        # of its polhode-phase innovations.
        self.innovation_scale = InnovationScale()
        self._index = 0  # global index of the next block's first sample
        self.history: list[tuple[float, float, float, float]] = []
        self.phase_measurements: list[tuple[float, float, float, float, float, float]] = []
        self.covariance_history: list[np.ndarray | None] = []  # (3, 3) [m²] per block
        self._response: np.ndarray | None = None  # |H|² per line, once the output filter is known
        self._pending: list[np.ndarray] = []  # per-line covariances of blocks before that
        self._covariance_array = np.zeros((0, 3, 3))
        self._history_array = np.zeros((0, 4))

    @property
    def sidebands(self) -> int:
        """J, the largest |j| subtracted [1]."""
        return self.template.sidebands

    # ------------------------------------------------------------------ streaming
    def process(self, zb: np.ndarray) -> np.ndarray:
        """Track and learn on one block (M, K) [m] (NaN: missing); return it without its
        sidebands j ≠ 0."""
        ref, grid = self.reference, self.grid
        j = self.template.sidebands
        cols = grid.columns(j)
        i0 = self._index
        self._index += self.block_samples
        self.track = predict_track(self.track, block_time(ref, i0))
        x_prior = self.track.x[:, 0].copy()
        e_s, e_p = exponentials(grid, block_phases(ref, i0, x_prior), grid.tau, j)
        good = np.all(np.isfinite(zb), axis=0)
        resid = np.where(good[None, :], zb, 0.0) - template_values(grid, self.template.coef, e_s, e_p, j,
                                                                   sidebands_only=False)
        span_part, self.span_filter = span_phasors(self.span_filter, resid, self._pinv, self._direction, e_p, j,
                                                   good)
        resid -= grid.basis @ (grid.basis.T @ resid)
        phasors, mask = demodulate(grid, resid, e_s, e_p, j, good)
        coef = self.template.coef[:, cols]
        basis = rotation_basis(coef, grid.n[:, cols], grid.j[:, cols], mask[..., None] & good[None, None, :],
                               grid.gain[:, cols], self.template.sigma2, self.block_samples)
        measurement = self._measure(basis, phasors, x_prior) if good.any() else None
        x_post = self.track.x[:, 0]
        phasors = rotated_phasors(phasors, mask, coef, grid.n[:, cols] * (x_post[0] - x_prior[0])
                                  + grid.j[:, cols] * (x_post[3] - x_prior[3]), span_part, self._span)
        self.template = learn_template(self.template, grid, phasors, resid, mask, good,
                                       None if measurement is None else (basis, measurement), self._span,
                                       span_part is not None)
        keep = shrinkage_factors(self.template, grid)
        self.moments = learn_moments(self.moments, self.template, grid, phasors, good, j, self._pinv)
        self._log_covariance(line_covariances(self.moments, grid, template_risk(self.template, grid), j))
        clean_coef = self.template.coef * keep
        self.template = grow(self.template, grid, len(self.history))
        # The block without its sidebands, at the updated phases.
        phases = block_phases(ref, i0, x_post)
        e_s, e_p = exponentials(grid, phases, grid.tau, j)
        clean = zb - template_values(grid, clean_coef, e_s, e_p, j, sidebands_only=True)
        f_p = ref.polhode_frequency + x_post[4] / _TWO_PI
        f_std = math.sqrt(self.innovation_scale.factor() * max(self.track.P[4, 4], 0.0)) / _TWO_PI
        self.history.append((self.track.time + ref.t_ref, f_p, f_std,
                             float(np.mod(phases[2] + math.pi, _TWO_PI) - math.pi)))
        return clean

    def _measure(self, basis: RotationBasis, phasors: np.ndarray, x_prior: np.ndarray) -> PhaseMeasurement | None:
        """The block's phase measurement (None without one), the filter updated with it."""
        measurement = measure_phases(basis, phasors)
        if measurement is None:
            return None
        delta, r = measurement.delta, measurement.r
        z = np.array([[x_prior[0] + delta[0]], [x_prior[3] + delta[1]]])
        s_pp = float(self.track.P[3, 3] + r[1, 1])  # the polhode phase's innovation variance (H P Hᵀ + R)
        self.innovation_scale.add(float(delta[1]) / math.sqrt(s_pp))
        self.track = update_track(self.track, z, r)
        self.phase_measurements.append((self.track.time, float(z[0, 0]), float(z[1, 0]), float(r[0, 0]),
                                        float(r[0, 1]), float(r[1, 1])))
        return measurement

    def _log_covariance(self, per_line: np.ndarray) -> None:
        """The block's covariance of the template error in p̂, through the output filter once
        it is known (held per line until then)."""
        if self._response is None:
            self._pending.append(per_line)
            self.covariance_history.append(None)
        else:
            self.covariance_history.append(weighted(self._response, per_line))

    @property
    def response(self) -> np.ndarray | None:
        """|H(f)|² [1] of the output filter at every line, once :meth:`set_output_filter` is called."""
        return self._response

    def set_output_filter(self, taps: np.ndarray) -> None:
        """The taps [1] at fs through which the estimator sees p: |H(f)|² at every line
        (aliased where fs folds it) weights the lines' covariances, of the blocks so far too."""
        response = self._response = line_response(self.grid.cycles, taps)
        hist = self.covariance_history
        first = len(hist) - len(self._pending)
        for i, per_line in enumerate(self._pending):
            hist[first + i] = weighted(response, per_line)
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

    def tail(self, zb: np.ndarray) -> np.ndarray:
        """The last, partial block (m < M samples) without its sidebands, at the predicted
        phases (nothing learnt)."""
        m = zb.shape[0]
        t = block_time(self.reference, self._index)
        x = transition(t - self.track.time) @ self.track.x[:, 0]
        j = self.template.sidebands
        e_s, e_p = exponentials(self.grid, block_phases(self.reference, self._index, x), self.grid.tau[:m], j)
        self._index += m
        shrunk = self.template.coef * shrinkage_factors(self.template, self.grid)
        return zb - template_values(self.grid, shrunk, e_s, e_p, j, sidebands_only=True)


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
