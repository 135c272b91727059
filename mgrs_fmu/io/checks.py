"""The sample checks that the reader and the writers share, so that every file a writer
commits passes the reader: unit sensor directions, ``time`` on the uniform grid, ``z``
finite or NaN, at least one sample and no sensor column without data."""

from __future__ import annotations

import numpy as np

from .format import DIRECTION_NORM_TOLERANCE, TIME_TOLERANCE, _Fail

__all__: list[str] = []  # helpers of the reader and writers only


def _direction_problem(direction: np.ndarray) -> tuple[str, str] | None:
    """``(expected, got)`` if ``direction`` ``(K, 3)`` has a row that is not a unit vector."""
    with np.errstate(over="ignore"):  # a huge component: norm inf, rejected below
        norm = np.linalg.norm(direction, axis=1)
    bad = ~(np.abs(norm - 1.0) <= DIRECTION_NORM_TOLERANCE)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    return (
        f"unit vectors (|norm - 1| <= {DIRECTION_NORM_TOLERANCE:g})",
        f"norm {float(norm[k])!r} in row {k}",
    )


class _SampleCheck:
    """Checks samples block by block, in file order, as they are read or written.

    ``time`` must lie on the uniform grid ``time[0] + i / sample_rate`` (within
    :data:`TIME_TOLERANCE`), ``z`` must be finite or NaN, and, checked by :meth:`finish`,
    there must be at least one sample and every sensor column must hold a finite value.
    """

    def __init__(self, sample_rate: float, n_sensors: int, fail: _Fail) -> None:
        self.sample_rate = sample_rate
        self.fail = fail
        self.n_seen = 0
        self.t0 = 0.0
        self.has_data = np.zeros(n_sensors, dtype=bool)

    def feed(self, time: np.ndarray, z: np.ndarray) -> None:
        """Check the next ``time`` ``(n,)`` [s] and ``z`` ``(n, K)`` [m]."""
        n = time.shape[0]
        if n == 0:
            return
        if self.n_seen == 0:
            self.t0 = float(time[0])
            if not np.isfinite(self.t0):
                raise self.fail("time", "finite values [s]", f"time[0] = {self.t0!r}")
        # A sample_rate so small that the grid overflows has no finite instants to match.
        with np.errstate(over="ignore", invalid="ignore"):
            grid = self.t0 + (self.n_seen + np.arange(n)) / self.sample_rate
            scale = max(abs(self.t0), abs(float(grid[-1])))
            tolerance = TIME_TOLERANCE / self.sample_rate + 16 * np.finfo(float).eps * scale
            off = ~(np.abs(time - grid) <= tolerance) | ~np.isfinite(grid)
        if off.any():
            i = int(np.argmax(off))
            raise self.fail(
                "time",
                f"uniform samples at 1/sample_rate = {1 / self.sample_rate:g} s from "
                f"time[0] = {self.t0!r} s, i.e. time[{self.n_seen + i}] = {float(grid[i])!r} s",
                f"{float(time[i])!r} s",
            )
        finite = np.isfinite(z)
        if not finite.all():
            infinite = np.argwhere(np.isinf(z))
            if infinite.size:
                i, k = (int(v) for v in infinite[0])
                raise self.fail(
                    "z",
                    "finite values or NaN for a missing sample [m]",
                    f"z[{self.n_seen + i}, {k}] = {float(z[i, k])!r}",
                )
        self.has_data |= finite.any(axis=0)
        self.n_seen += n

    def finish(self) -> None:
        """Check what needs all samples: at least one, and no sensor left without data."""
        if self.n_seen == 0:
            raise self.fail("time", "at least 1 sample", "0 samples")
        empty = np.flatnonzero(~self.has_data)
        if empty.size:
            raise self.fail(
                "z",
                "at least one finite sample in every sensor column",
                f"only NaN in column(s) {empty.tolist()}",
            )
