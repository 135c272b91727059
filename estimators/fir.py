"""Linear-phase FIR low-pass and a streaming decimator, shared by the Kalman estimator's
MC output and the truth it is compared with."""

from __future__ import annotations

import numpy as np
import scipy.signal

__all__ = ["Decimator", "DelayedDecimator", "kaiser_lowpass"]


class Decimator:
    """Streaming FIR filter of K channels, evaluated only at every ``step``-th sample.

    Output j is centred on global sample ``j·step`` (odd length L, symmetric taps); it is
    available once sample ``j·step + (L − 1)/2`` has arrived.
    """

    def __init__(self, taps: np.ndarray, step: int, channels: int) -> None:
        self.taps = np.asarray(taps, dtype=float)
        self.half = (self.taps.size - 1) // 2
        self.step = int(step)
        self._buffer = np.zeros((0, channels))
        self._start = 0  # global index of the buffer's first sample
        self._next = -(-self.half // self.step)  # first output whose window starts at sample >= 0

    def push(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Append samples; return (centre indices (m,), outputs (m, K))."""
        buf = np.concatenate([self._buffer, u]) if self._buffer.size else u
        end = self._start + buf.shape[0]  # one past the last sample held
        last = (end - 1 - self.half) // self.step  # last output whose window is complete
        if last < self._next:
            self._buffer = buf
            return np.zeros(0, dtype=np.int64), np.zeros((0, u.shape[1]))
        centres = np.arange(self._next, last + 1, dtype=np.int64) * self.step
        first = int(centres[0]) - self.half - self._start
        if buf.flags.c_contiguous:
            # The windows of the outputs as a strided view (outputs, K, L) of the samples:
            # those of sliding_window_view(buf, L, axis=0)[first::step], made directly.
            rows, cols = buf.strides
            windows = np.ndarray((centres.size, buf.shape[1], self.taps.size), dtype=buf.dtype, buffer=buf,
                                 offset=first * rows, strides=(self.step * rows, cols, rows))
        else:
            windows = np.lib.stride_tricks.sliding_window_view(buf, self.taps.size, axis=0)  # (n, K, L)
            windows = windows[first : first + self.step * (centres.size - 1) + 1 : self.step]
        out = windows @ self.taps
        self._next = last + 1
        keep = self._next * self.step - self.half - self._start
        self._buffer = buf[keep:]
        self._start += keep
        return centres, out


def kaiser_lowpass(sample_rate: float, band_edge: float, stop: float, attenuation: float) -> np.ndarray:
    """Odd-length Kaiser-window low-pass: |H| within 10^(−A/20) of 1 below band_edge,
    below 10^(−A/20) above ``stop`` [Hz]."""
    width = (stop - band_edge) / (0.5 * sample_rate)
    n, beta = scipy.signal.kaiserord(attenuation, width)
    n += 1 - n % 2
    return scipy.signal.firwin(n, 0.5 * (band_edge + stop), window=("kaiser", beta), fs=sample_rate)


class DelayedDecimator:
    """:class:`Decimator` applied to x(t − d): the input is shifted by ``delay_samples``
    (linear interpolation, the first sample held before the record) and then filtered;
    streamed chunk by chunk. Output j is centred on sample ``j·step`` of the shifted input."""

    def __init__(self, taps: np.ndarray, step: int, channels: int, delay_samples: float) -> None:
        self._fir = Decimator(taps, step, channels)
        self.shift = float(delay_samples)
        self._tail = np.zeros((0, channels))
        self._start = 0

    def push(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        keep = int(np.ceil(self.shift)) + 1
        data = np.concatenate([self._tail, x]) if self._tail.size else x
        pos = np.arange(self._start + self._tail.shape[0], self._start + data.shape[0]) - self.shift - self._start
        lo = np.floor(pos).astype(int)
        frac = pos - lo
        valid = lo >= 0
        hi = np.minimum(lo + 1, data.shape[0] - 1)
        shifted = np.where(valid[:, None], data[np.maximum(lo, 0)] * (1 - frac)[:, None] + data[hi] * frac[:, None],
                           x[0])
        self._tail = data[-keep:]
        self._start += data.shape[0] - self._tail.shape[0]
        return self._fir.push(shifted)
