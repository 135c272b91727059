"""Long runs: the spin phase of models.phase.wrapped_phase keeps its precision."""

import math
from fractions import Fraction

import numpy as np

from models.phase import wrapped_phase


def _exact(i: int, rate: float, offset: float, drift: float) -> float:
    """2π·(offset + rate·i + ½·drift·i²) mod 1 in exact rational arithmetic, wrapped to [−π, π)."""
    cycles = Fraction(offset) + Fraction(rate) * i + Fraction(drift) * i * i / 2
    frac = float(cycles - math.floor(cycles))
    return (2 * math.pi * frac + math.pi) % (2 * math.pi) - math.pi


def test_phase_stays_exact_to_1e9_rad_over_1e5_s_and_beyond():
    # 10.0037 Hz at 1 kHz, with and without a spin-down of -1e-10 Hz/s, at indices up to
    # 1e8 (1e5 s) and near the 2^31 limit (24.9 days): a plain float product would lose
    # ~1e-8 cycles of the ~1e6 counted by 1e5 s.
    fs = 1000.0
    for drift_hz_s in (0.0, -1e-10):
        rate, drift = 10.0037 / fs, drift_hz_s / fs**2
        idx = np.array([0, 1, 12345, 10**6, 10**7, 10**8 - 1, 10**8, 2**31 - 2], dtype=np.int64)
        got = wrapped_phase(idx, rate, offset=0.123, drift=drift)
        ref = np.array([_exact(int(i), rate, 0.123, drift) for i in idx])
        err = np.abs(np.angle(np.exp(1j * (got - ref))))
        assert err.max() < 1e-9, (drift_hz_s, err.max())
        naive = 2 * math.pi * ((0.123 + rate * idx.astype(float) + 0.5 * drift * idx.astype(float) ** 2) % 1.0)
        naive_err = np.abs(np.angle(np.exp(1j * (naive - ref))))
        assert naive_err.max() > err.max()  # the exact split matters
