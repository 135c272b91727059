"""Stochastic inputs of the MGRS plant: sensor noise, drag-free residual, attitude jitter.

Every generator takes an explicit :class:`numpy.random.Generator` and streams: ``draw(n)``
returns the next ``n`` samples as an ``(n, channels)`` array, time along axis 0.  The
output is *chunk-invariant*: draws of sizes ``n1, n2, ...`` concatenated are
bit-identical to one draw of ``n1 + n2 + ...``.  To guarantee it, each
draw consumes exactly one ``standard_normal((n, m))`` block (C order, ``m`` fixed per
generator, so sample ``j`` always uses the same ``m`` numbers of the stream) and filter
states are carried between draws.  The numbers consumed per sample do not depend on the
amplitudes, so changing an ASD rescales a realisation without changing it; give each
generator its own Generator (e.g. ``numpy.random.default_rng(seed).spawn(3)``).

Spectral densities are one-sided [unit²/Hz], ASDs their square roots.  A white sequence
of per-sample standard deviation σ sampled at ``fs`` has one-sided PSD ``2σ²/fs``, hence
``σ = asd·√(fs/2)`` (3 pm/√Hz at 1 kHz → 67 pm).

The model spectra the generators draw from (their ``psd`` methods) are
:mod:`models.noise_spectra`.

References: paper Sec. IV (3 pm/√Hz sensor noise), Sec. VII (1 kHz sampling), Eq. 17-18
(attitude sensitivity, ≤ 30 µrad/√Hz).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
from scipy import signal

from .noise_spectra import _TWO_PI, _below_nyquist, drag_free_residual_psd, sensor_noise_psd
from .validation import fail, generator, integer, per_channel, positive, real_array

__all__ = [
    "SensorNoise",
    "DragFreeResidual",
    "AttitudeJitter",
    "ScienceSignal",
]


# ----------------------------------------------------------------------- generators
class _Stream:
    """Shared streaming bookkeeping: ``draw`` and the sample counter."""

    _channels: int
    _samples: int

    @property
    def n_channels(self) -> int:
        """Number of output columns [1]."""
        return self._channels

    @property
    def samples_drawn(self) -> int:
        """Samples returned so far [1]; the next sample's time is this over the rate."""
        return self._samples

    def draw(self, n: int) -> np.ndarray:
        """Return the next ``n`` samples, ``(n, n_channels)``.

        Raises
        ------
        ValueError
            if ``n`` is not an integer ≥ 0.
        """
        count = integer("n", n, minimum=0)
        out = self._generate(count)
        self._samples += count
        return out

    def _generate(self, n: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class SensorNoise(_Stream):
    """Independent Gaussian readout noise of ``n_sensors`` displacement sensors [m].

    White noise of one-sided ASD ``asd`` plus, when ``knee_frequency > 0``, a random walk
    with per-sample increment σ_r = ``2π (f_k/fs)·σ_w`` whose PSD equals the white level at
    ``f_k`` and rises as ``1/f²`` below it (see :func:`sensor_noise_psd`).  The walk
    starts at 0.  Each sample consumes ``n_sensors`` standard normals (white) or
    ``2·n_sensors`` (white, then walk increments) when a knee is set.

    Parameters
    ----------
    n_sensors : int
        number of sensors K [1], ≥ 1.
    sample_rate : float
        samples per second ``fs`` [Hz].
    asd : float or array_like
        white one-sided ASD [m/√Hz], scalar or ``(K,)``, ≥ 0 (3e-12 in the paper, Sec. IV).
    knee_frequency : float, optional
        ``f_k`` [Hz], ``0 ≤ f_k < fs/2``; 0 (default) for white noise.
    rng : numpy.random.Generator
        source of randomness (keyword-only, required).

    Raises
    ------
    ValueError
        on a non-positive count or rate, a negative ASD, or a knee outside [0, fs/2).
    TypeError
        if ``rng`` is not a Generator.
    """

    def __init__(
        self,
        n_sensors: int,
        sample_rate: float,
        asd: float | npt.ArrayLike,
        *,
        knee_frequency: float = 0.0,
        rng: np.random.Generator,
    ) -> None:
        self._channels = integer("n_sensors", n_sensors, minimum=1)
        self._fs = positive("sample_rate", sample_rate, "Hz")
        self._asd = per_channel("asd", asd, self._channels, "m/√Hz")
        self._knee = _below_nyquist(
            "knee_frequency", knee_frequency, self._fs, allow_zero=True
        )
        self._rng = generator("rng", rng)
        self._sigma = self._asd * math.sqrt(0.5 * self._fs)
        self._walk_sigma = _TWO_PI * self._knee / self._fs * self._sigma
        self._walk = np.zeros(self._channels)
        self._samples = 0

    @property
    def sample_rate(self) -> float:
        """Samples per second [Hz]."""
        return self._fs

    @property
    def asd(self) -> np.ndarray:
        """White one-sided ASD per sensor, ``(K,)`` [m/√Hz]."""
        return self._asd

    @property
    def knee_frequency(self) -> float:
        """Knee frequency of the random walk [Hz]."""
        return self._knee

    @property
    def sigma(self) -> np.ndarray:
        """Per-sample standard deviation of the white part, ``(K,)`` [m]."""
        return self._sigma.copy()

    @property
    def walk_sigma(self) -> np.ndarray:
        """Per-sample standard deviation of the random-walk increments, ``(K,)`` [m]."""
        return self._walk_sigma.copy()

    def psd(self, f: npt.ArrayLike) -> np.ndarray:
        """Model one-sided PSD per sensor, shape ``f.shape + (K,)`` [m²/Hz]."""
        unit = sensor_noise_psd(f, 1.0, self._knee, self._fs)
        return unit[..., None] * self._asd**2

    def _generate(self, n: int) -> np.ndarray:
        k = self._channels
        if self._knee == 0.0:
            out = self._rng.standard_normal((n, k))
            out *= self._sigma
            return out
        e = self._rng.standard_normal((n, 2 * k))
        if n == 0:
            return e[:, :k].copy()
        out = e[:, :k] * self._sigma
        walk = e[:, k:] * self._walk_sigma
        # Sequential sum from the carried state: walk_j = walk_{j-1} + inc_j exactly as in
        # one long draw, so chunking does not change a single bit.
        walk[0] += self._walk
        np.cumsum(walk, axis=0, out=walk)
        self._walk = walk[-1].copy()
        out += walk
        return out


class DragFreeResidual(_Stream):
    """Residual mass-centre motion ``p(t)`` of the housing relative to the TM, 3 axes [m].

    Each axis is an Ornstein-Uhlenbeck process (white noise through a first-order
    low-pass of corner ``f_c``) of one-sided ASD ``asd`` below the corner and ``∝ 1/f``
    above, sampled by its exact discretisation ``x_j = a x_{j-1} + √(1-a²)·σ·ε_j``,
    ``a = exp(-2π f_c/fs)``, ``σ`` = :func:`~models.noise_spectra.drag_free_residual_rms`.  The initial state is
    drawn from the stationary distribution at construction (3 normals), so the output is
    stationary from the first sample; each sample then consumes 3 normals.

    Parameters
    ----------
    sample_rate : float
        ``fs`` [Hz].
    asd : float or array_like
        low-frequency one-sided ASD [m/√Hz], scalar or ``(3,)``, ≥ 0.
    corner_frequency : float
        ``f_c`` [Hz], ``0 < f_c < fs/2``.
    rng : numpy.random.Generator
        source of randomness (keyword-only, required).

    Raises
    ------
    ValueError
        on a non-positive rate, a negative ASD or a corner outside (0, fs/2).
    TypeError
        if ``rng`` is not a Generator.
    """

    def __init__(
        self,
        sample_rate: float,
        asd: float | npt.ArrayLike,
        corner_frequency: float,
        *,
        rng: np.random.Generator,
    ) -> None:
        self._channels = 3
        self._fs = positive("sample_rate", sample_rate, "Hz")
        self._asd = per_channel("asd", asd, 3, "m/√Hz")
        self._fc = _below_nyquist(
            "corner_frequency", corner_frequency, self._fs, allow_zero=False
        )
        self._rng = generator("rng", rng)
        self._a = math.exp(-_TWO_PI * self._fc / self._fs)
        self._rms = self._asd * math.sqrt(0.5 * math.pi * self._fc)
        self._innovation = self._rms * math.sqrt(-math.expm1(-2.0 * _TWO_PI * self._fc / self._fs))
        self._b = np.array([1.0])
        self._den = np.array([1.0, -self._a])
        x0 = self._rng.standard_normal(3) * self._rms
        self._zi = (self._a * x0)[None, :]
        self._samples = 0

    @property
    def sample_rate(self) -> float:
        """Samples per second [Hz]."""
        return self._fs

    @property
    def asd(self) -> np.ndarray:
        """Low-frequency one-sided ASD per axis, ``(3,)`` [m/√Hz]."""
        return self._asd

    @property
    def corner_frequency(self) -> float:
        """Low-pass corner ``f_c`` [Hz]."""
        return self._fc

    @property
    def rms(self) -> np.ndarray:
        """Stationary RMS per axis, ``(3,)`` [m]."""
        return self._rms.copy()

    def psd(self, f: npt.ArrayLike) -> np.ndarray:
        """Exact one-sided PSD per axis, shape ``f.shape + (3,)`` [m²/Hz]."""
        unit = drag_free_residual_psd(f, 1.0, self._fc, self._fs)
        return unit[..., None] * self._asd**2

    def _generate(self, n: int) -> np.ndarray:
        e = self._rng.standard_normal((n, 3))
        if n == 0:
            return e
        e *= self._innovation
        out, self._zi = signal.lfilter(self._b, self._den, e, axis=0, zi=self._zi)
        return out


class AttitudeJitter(_Stream):
    """Small spacecraft attitude angles: the housing's rotation vector, 3 axes [rad].

    Gaussian, one-sided ASD ``asd`` per axis: white, σ = ``asd·√(fs/2)``, or, with
    ``corner_frequency`` f_c > 0, white below f_c and falling as (f_c/f)² above it (a
    second-order Butterworth low-pass, bilinear at ``fs``, unit gain at DC): the shape of
    an attitude-control loop that holds the jitter in its bandwidth. Each sample consumes 3
    normals either way.  The paper bounds the science-band jitter at 30 µrad/√Hz
    (Eq. 17-18); LISA's instrument default is 5 nrad/√Hz.

    Parameters
    ----------
    sample_rate : float
        ``fs`` [Hz].
    asd : float or array_like
        one-sided ASD [rad/√Hz], scalar or ``(3,)``, ≥ 0.
    corner_frequency : float
        roll-off frequency f_c [Hz], 0 (white) or in (0, fs/2).
    rng : numpy.random.Generator
        source of randomness (keyword-only, required).

    Raises
    ------
    ValueError
        on a non-positive rate, a negative ASD or a corner outside [0, fs/2).
    TypeError
        if ``rng`` is not a Generator.
    """

    def __init__(self, sample_rate: float, asd: float | npt.ArrayLike, *, corner_frequency: float = 0.0,
                 rng: np.random.Generator) -> None:
        self._channels = 3
        self._fs = positive("sample_rate", sample_rate, "Hz")
        self._asd = per_channel("asd", asd, 3, "rad/√Hz")
        self._fc = _below_nyquist("corner_frequency", corner_frequency, self._fs, allow_zero=True)
        self._rng = generator("rng", rng)
        self._sigma = self._asd * math.sqrt(0.5 * self._fs)
        if self._fc > 0:
            self._b, self._a = signal.butter(2, self._fc, fs=self._fs)
            self._zi = np.zeros((2, 3))
        self._samples = 0

    @property
    def sample_rate(self) -> float:
        """Samples per second [Hz]."""
        return self._fs

    @property
    def asd(self) -> np.ndarray:
        """One-sided ASD per axis below the corner, ``(3,)`` [rad/√Hz]."""
        return self._asd

    @property
    def corner_frequency(self) -> float:
        """Roll-off frequency f_c [Hz] (0: white)."""
        return self._fc

    @property
    def sigma(self) -> np.ndarray:
        """Per-sample standard deviation per axis of the white input, ``(3,)`` [rad]."""
        return self._sigma.copy()

    def psd(self, f: npt.ArrayLike) -> np.ndarray:
        """One-sided PSD per axis, shape ``f.shape + (3,)`` [rad²/Hz]."""
        freq = np.asarray(f, dtype=float)
        gain = np.ones(freq.shape)
        if self._fc > 0:
            _, h = signal.freqz(self._b, self._a, worN=freq.ravel(), fs=self._fs)
            gain = (np.abs(h) ** 2).reshape(freq.shape)
        return gain[..., None] * self._asd**2

    def _generate(self, n: int) -> np.ndarray:
        out = self._rng.standard_normal((n, 3))
        out *= self._sigma
        if self._fc > 0 and n:
            out, self._zi = signal.lfilter(self._b, self._a, out, axis=0, zi=self._zi)
        return out


# --------------------------------------------------------------------- science signal
def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


@dataclasses.dataclass(frozen=True)
class ScienceSignal:
    """Deterministic mass-centre signal: a sum of sinusoids with vector amplitudes.

    ``p(t) = Σ_j A_j sin(2π f_j t + φ_j)``.

    Parameters
    ----------
    amplitudes : array_like
        ``(J, 3)`` amplitude vectors ``A_j`` [m].
    frequencies : array_like
        ``(J,)`` frequencies ``f_j`` [Hz], ≥ 0.
    phases : array_like, optional
        ``(J,)`` phases ``φ_j`` at ``t = 0`` [rad]; zeros by default.

    Raises
    ------
    ValueError
        on shapes that do not agree, values that are not finite or negative frequencies.
    """

    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray | None = None

    def __post_init__(self) -> None:
        amp = real_array("amplitudes", self.amplitudes, unit="m").copy()
        if amp.shape == (3,):
            amp = amp[None, :]
        amp = real_array("amplitudes", amp, (None, 3), "m")
        j = amp.shape[0]
        freq = real_array("frequencies", np.reshape(self.frequencies, -1), (j,), "Hz").copy()
        ph = np.zeros(j) if self.phases is None else real_array("phases", np.reshape(self.phases, -1), (j,), "rad").copy()
        if np.any(freq < 0.0):
            fail("frequencies", "frequencies >= 0 [Hz]", freq)
        object.__setattr__(self, "amplitudes", _readonly(amp))
        object.__setattr__(self, "frequencies", _readonly(freq))
        object.__setattr__(self, "phases", _readonly(ph))

    @property
    def n_components(self) -> int:
        """Number of sinusoids J [1]."""
        return int(self.amplitudes.shape[0])

    def evaluate(self, t: npt.ArrayLike) -> np.ndarray:
        """Signal at times ``t``.

        The phase is reduced to whole cycles before the ``2π`` multiply (``f·t`` minus its
        nearest integer), so long times keep the sine argument small.

        Parameters
        ----------
        t : array_like
            times [s], any shape (converted to float64).

        Returns
        -------
        numpy.ndarray
            ``t.shape + (3,)`` signal [m].
        """
        time = np.asarray(t, dtype=np.float64)
        cycles = np.multiply.outer(time, self.frequencies)
        cycles -= np.rint(cycles)
        arg = _TWO_PI * cycles
        arg += self.phases
        return np.sin(arg) @ self.amplitudes
