"""Anti-alias filter in front of the sensor sampler (paper Sec. VII.A).

The paper notes that "an analog filter would likely be used before digitization", which
is why a few spin harmonics suffice in the fit of Eq. 22.  The filter is modelled as an
analog Butterworth low-pass of order ``n`` and cutoff ``f_c``,

    |H(i2πf)|² = 1 / (1 + (f/f_c)^(2n)),

with poles ``p_k = 2π f_c · exp(iπ(2k + n - 1)/(2n))``, ``k = 1..n``.  Two uses:

* **Spin-harmonic lines** (the fast path of the plant): the sensor signal is a sum of
  spin harmonics, so the caller multiplies each harmonic's complex amplitude by
  :meth:`AntiAliasFilter.response` at its frequency; this is exact for the analog filter.
* **Broadband inputs** (noise, residual motion): a digital equivalent, the bilinear
  transform prewarped at the cutoff (:meth:`AntiAliasFilter.digital_sos`), streamed by
  :class:`FilterState`, which carries the second-order-section state between chunks so
  that chunked filtering equals one-shot :func:`scipy.signal.sosfilt`.

:class:`NoFilter` has the same interface with unit response.  Histories are ``(N, C)``
arrays, time along axis 0.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import numpy.typing as npt
from scipy import signal

from .validation import (
    InputShapeError,
    choice,
    fail,
    in_range,
    integer,
    positive,
    real_array,
)

__all__ = [
    "AntiAliasFilter",
    "FilterState",
    "NoFilter",
    "anti_alias_filter",
    "butterworth_response",
]




def _butterworth_poles(order: int, cutoff: float) -> np.ndarray:
    k = np.arange(1, order + 1)
    return 2.0 * math.pi * cutoff * np.exp(1j * math.pi * (2 * k + order - 1) / (2 * order))


def butterworth_response(f: npt.ArrayLike, order: int, cutoff: float) -> np.ndarray:
    """Complex response ``H(i2πf) = Π_k (-p_k)/(i2πf - p_k)`` of an analog Butterworth.

    Parameters
    ----------
    f : array_like
        frequencies [Hz], any shape, negative allowed (``H(-f) = conj H(f)``).
    order : int
        filter order n [1], ≥ 1.
    cutoff : float
        -3 dB frequency ``f_c`` [Hz], > 0.

    Returns
    -------
    numpy.ndarray
        complex response [1], shape of ``f``; ``H(0) = 1``, ``|H(f_c)| = 1/√2``.
    """
    n = integer("order", order, minimum=1)
    fc = positive("cutoff", cutoff, "Hz")
    poles = _butterworth_poles(n, fc)
    s = 2j * math.pi * np.asarray(f, dtype=float)[..., None]
    return np.prod(-poles / (s - poles), axis=-1)


class FilterState:
    """Streaming multi-channel second-order-section filter.

    ``apply(x)`` filters the next chunk ``x`` of shape ``(n, C)`` along axis 0 and keeps
    the section states, so any chunking gives the same output as one
    ``scipy.signal.sosfilt(sos, x, axis=0, zi=zi0)`` over the whole record.

    Parameters
    ----------
    sos : array_like
        ``(n_sections, 6)`` second-order sections, as from
        :meth:`AntiAliasFilter.digital_sos`.
    n_channels : int
        number of channels C [1], ≥ 1.
    initial : array_like, optional
        ``(C,)`` input level [input unit] at which the filter starts in steady state (the
        output then starts at this level, without a transient); default: at rest (zero
        state).

    Raises
    ------
    ValueError
        on a malformed ``sos``, a non-positive ``n_channels`` or a wrongly shaped
        ``initial``.
    """

    def __init__(self, sos: npt.ArrayLike, n_channels: int, *,
                 initial: npt.ArrayLike | None = None) -> None:
        arr = real_array("sos", sos, (None, 6)).copy()
        if arr.shape[0] < 1:
            fail("sos", "shape (n_sections, 6) with n_sections >= 1", f"shape {arr.shape}", InputShapeError,
                 shown=True)
        if np.any(arr[:, 3] == 0.0):
            fail("sos", "a0 != 0 in every section", arr)
        self._channels = integer("n_channels", n_channels, minimum=1)
        self._sos = arr  # kept writeable: scipy's sosfilt kernel needs a writeable buffer
        self._sections: list[tuple[float, ...]] | None = None  # the sections as Python floats
        self._unit_zi = signal.sosfilt_zi(arr) if initial is not None else None
        self.reset(initial)

    @property
    def sos(self) -> np.ndarray:
        """The sections, ``(n_sections, 6)`` (a read-only view)."""
        view = self._sos.view()
        view.flags.writeable = False
        return view

    @property
    def n_channels(self) -> int:
        """Number of channels C [1]."""
        return self._channels

    @property
    def zi(self) -> np.ndarray:
        """Copy of the current state, ``(n_sections, 2, C)``."""
        return self._zi.copy()

    def reset(self, initial: npt.ArrayLike | None = None) -> None:
        """Restart at rest, or in steady state for a constant input ``initial`` ``(C,)``.

        Raises
        ------
        ValueError
            if ``initial`` is not ``(C,)`` finite.
        """
        c = self._channels
        if initial is None:
            self._zi = np.zeros((self._sos.shape[0], 2, c))
            return
        level = real_array("initial", initial, (c,))
        if self._unit_zi is None:
            self._unit_zi = signal.sosfilt_zi(self._sos)
        self._zi = self._unit_zi[:, :, None] * level[None, None, :]

    def apply(self, x: npt.ArrayLike) -> np.ndarray:
        """Filter the next chunk.

        Parameters
        ----------
        x : array_like
            ``(n, C)`` input samples, time along axis 0.

        Returns
        -------
        numpy.ndarray
            ``(n, C)`` filtered samples.

        Raises
        ------
        ValueError
            if ``x`` is not of shape ``(n, C)``.
        """
        arr = real_array("x", x, (None, self._channels), finite=False)
        if arr.shape[0] == 0:
            return arr.copy()
        y, self._zi = signal.sosfilt(self._sos, arr, axis=0, zi=self._zi)
        return y

    def apply_sample(self, x: tuple[float, ...]) -> list[float]:
        """Filter one sample of every channel, given and returned as Python floats.

        The transposed direct form II recursion of ``scipy.signal.sosfilt``, in its order of
        operations, so the output and the state are bit for bit those of :meth:`apply` on a
        chunk of one sample, at a fraction of its cost (the state goes to Python floats and
        back in one call each: the same IEEE operations as on NumPy's scalars).

        Parameters
        ----------
        x : tuple of float
            One input sample per channel, ``(C,)``.
        """
        if self._sections is None:
            self._sections = [tuple(float(c) for c in row) for row in self._sos]
        c_count = self._channels
        flat = self._zi.ravel().tolist()  # (section, delay, channel), C order
        out = [0.0] * c_count
        for c in range(c_count):
            cur = x[c]
            for s, (b0, b1, b2, _, a1, a2) in enumerate(self._sections):
                at = 2 * c_count * s + c
                new = b0 * cur + flat[at]
                flat[at] = b1 * cur - a1 * new + flat[at + c_count]
                flat[at + c_count] = b2 * cur - a2 * new
                cur = new
            out[c] = cur
        self._zi[...] = np.reshape(flat, self._zi.shape)
        return out


@dataclasses.dataclass(frozen=True)
class AntiAliasFilter:
    """Analog Butterworth low-pass before sampling, with its digital equivalent.

    Parameters
    ----------
    order : int
        filter order n [1], ≥ 1; the magnitude rolls off as ``f^-n`` (−20n dB/decade).
    cutoff : float
        -3 dB frequency ``f_c`` [Hz], ``0 < f_c < sample_rate/2``.
    sample_rate : float
        rate of the sampler behind the filter [Hz].

    Raises
    ------
    ValueError
        if ``order`` < 1 or the cutoff is not in (0, sample_rate/2).
    """

    order: int
    cutoff: float
    sample_rate: float

    def __post_init__(self) -> None:
        order = integer("order", self.order, minimum=1)
        fs = positive("sample_rate", self.sample_rate, "Hz")
        fc = in_range("cutoff", self.cutoff, 0.0, 0.5 * fs, "Hz", low_open=True, high_open=True)
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "cutoff", fc)
        object.__setattr__(self, "sample_rate", fs)

    @property
    def enabled(self) -> bool:
        """True: this filter changes the signal."""
        return True

    @functools.cached_property
    def poles(self) -> np.ndarray:
        """Analog poles ``p_k`` [rad/s], ``(n,)`` complex (left half-plane)."""
        poles = _butterworth_poles(self.order, self.cutoff)
        poles.flags.writeable = False
        return poles

    def response(self, f: npt.ArrayLike) -> np.ndarray:
        """Analog complex response ``H(i2πf)`` [1], shape of ``f`` (frequencies [Hz]).

        Multiply a spin harmonic's complex amplitude at frequency ``f`` by this value to
        get the filtered line exactly.
        """
        s = 2j * math.pi * np.asarray(f, dtype=float)[..., None]
        poles = self.poles
        return np.prod(-poles / (s - poles), axis=-1)

    def group_delay_at_dc(self) -> float:
        """Analog group delay at zero frequency [s].

        ``τ(0) = Σ_k -Re(1/p_k) = 1 / (2π f_c · sin(π/(2n)))``.
        """
        return 1.0 / (2.0 * math.pi * self.cutoff * math.sin(math.pi / (2 * self.order)))

    def digital_sos(self) -> np.ndarray:
        """Bilinear-transform equivalent, prewarped at the cutoff, as sections.

        ``scipy.signal.butter(order, cutoff, fs=sample_rate, output="sos")`` prewarps the
        cutoff, so the digital response equals the analog one at
        ``Ω = ω_c·tan(πf/fs)/tan(πf_c/fs)``: exactly 1/√2 at ``f_c``, closer to the
        analog response the lower ``f/fs``.

        Returns
        -------
        numpy.ndarray
            ``(ceil(n/2), 6)`` second-order sections (a copy).
        """
        return self._sos.copy()

    @functools.cached_property
    def _sos(self) -> np.ndarray:
        return signal.butter(self.order, self.cutoff, btype="low", output="sos",
                             fs=self.sample_rate)

    def digital_response(self, f: npt.ArrayLike) -> np.ndarray:
        """Complex response of :meth:`digital_sos` at frequencies ``f`` [Hz], [1]."""
        freq = np.asarray(f, dtype=float)
        _, h = signal.sosfreqz(self._sos, worN=freq.ravel(), fs=self.sample_rate)
        return h.reshape(freq.shape)

    def low_frequency_sos(self) -> np.ndarray:
        """Bilinear-transform equivalent *without* prewarping, as sections.

        Its response tends to the analog one at low frequency (the bilinear map is
        s = 2fs(z−1)/(z+1) ≈ iω there), so its group delay at DC is
        :meth:`group_delay_at_dc`; the prewarped :meth:`digital_sos` matches the analog
        filter at the cutoff instead, and its DC group delay is shorter by the factor
        2π f_c / (2 fs tan(π f_c/fs)) (0.69 at 300 Hz, 1 kHz). Slow signals — the MC
        motion p — go through this one, so they are delayed as by the analog readout.
        """
        z, p, k = signal.butter(self.order, 2.0 * math.pi * self.cutoff, btype="low", analog=True, output="zpk")
        zd, pd, kd = signal.bilinear_zpk(z, p, k, self.sample_rate)
        return signal.zpk2sos(zd, pd, kd)

    def new_state(self, n_channels: int, *, initial: npt.ArrayLike | None = None,
                  match: str = "cutoff") -> FilterState:
        """Streaming state for ``n_channels`` channels (see :class:`FilterState`) of
        :meth:`digital_sos` (``match="cutoff"``) or :meth:`low_frequency_sos` (``"dc"``)."""
        choice("match", match, ("cutoff", "dc"))
        return FilterState(self._sos if match == "cutoff" else self.low_frequency_sos(), n_channels, initial=initial)


class _IdentityState:
    """Streaming state of :class:`NoFilter`: returns a copy of its input."""

    def __init__(self, n_channels: int) -> None:
        self._channels = integer("n_channels", n_channels, minimum=1)

    @property
    def n_channels(self) -> int:
        """Number of channels C [1]."""
        return self._channels

    def reset(self, initial: npt.ArrayLike | None = None) -> None:
        """Nothing to reset."""

    def apply(self, x: npt.ArrayLike) -> np.ndarray:
        """Return ``x`` ``(n, C)`` unchanged (as a float copy)."""
        return real_array("x", x, (None, self._channels), finite=False).copy()

    def apply_sample(self, x: tuple[float, ...]) -> list[float]:
        """Return one sample of every channel ``(C,)`` unchanged, as Python floats."""
        return [float(v) for v in x]


@dataclasses.dataclass(frozen=True)
class NoFilter:
    """A disabled anti-alias filter: unit response, zero delay, identity streaming."""

    @property
    def enabled(self) -> bool:
        """False: this filter leaves the signal unchanged."""
        return False

    @property
    def order(self) -> int:
        """0 [1]."""
        return 0

    def response(self, f: npt.ArrayLike) -> np.ndarray:
        """Ones of the shape of ``f``, complex [1]."""
        return np.ones(np.shape(f), dtype=complex)

    def group_delay_at_dc(self) -> float:
        """0 [s]."""
        return 0.0

    def digital_sos(self) -> np.ndarray:
        """One pass-through section ``[[1, 0, 0, 1, 0, 0]]``."""
        return np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])

    def digital_response(self, f: npt.ArrayLike) -> np.ndarray:
        """Ones of the shape of ``f``, complex [1]."""
        return np.ones(np.shape(f), dtype=complex)

    def new_state(self, n_channels: int, *,
                  initial: npt.ArrayLike | None = None, match: str = "cutoff") -> _IdentityState:
        """Identity streaming state for ``n_channels`` channels."""
        return _IdentityState(n_channels)


def anti_alias_filter(order: int | None, cutoff: float | None,
                      sample_rate: float) -> AntiAliasFilter | NoFilter:
    """Build the filter a configuration asks for; ``order`` 0 or None disables it.

    Parameters
    ----------
    order : int or None
        Butterworth order [1]; 0 or None for :class:`NoFilter`.
    cutoff : float or None
        -3 dB frequency [Hz] (ignored when disabled).
    sample_rate : float
        sampler rate [Hz].

    Raises
    ------
    ValueError
        as :class:`AntiAliasFilter` for an enabled filter.
    """
    if order is None or (not isinstance(order, bool) and isinstance(order, (int, np.integer))
                         and order == 0):
        return NoFilter()
    return AntiAliasFilter(order, cutoff, sample_rate)  # type: ignore[arg-type]
