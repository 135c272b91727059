"""What the tests of mgrs_fmu.io's sensor-data files share: six sensor directions, chunks of
made-up samples, a writer of them, and a bit-for-bit comparison."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mgrs_fmu.io import SensorDataWriter

__all__ = ["DIRS", "FS", "K", "same_bits", "samples", "write_chunks"]

FS = 1000.0
DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
K = DIRS.shape[0]


def samples(n: int, start: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """n samples from index ``start``: nm-scale z with a few NaN, and truth."""
    rng = np.random.default_rng(seed)
    z = rng.normal(scale=1e-9, size=(n, K))
    z[rng.random((n, K)) < 0.02] = np.nan
    return {
        "time": (start + np.arange(n)) / FS,
        "z": z,
        "p": rng.normal(scale=3e-7, size=(n, 3)),
        "spin_frequency": 10.0 + rng.normal(scale=1e-6, size=n),
        "spin_phase": rng.uniform(0, 2 * np.pi, size=n),
    }


def write_chunks(path: Path, sizes: list[int], **kwargs) -> dict[str, np.ndarray]:
    """Write chunks of ``sizes`` samples; return everything written, concatenated."""
    chunks = []
    with SensorDataWriter(path, sample_rate=FS, sensor_direction=DIRS, **kwargs) as out:
        start = 0
        for i, n in enumerate(sizes):
            chunks.append(samples(n, start, seed=i))
            out.append(**chunks[-1])
            start += n
    return {name: np.concatenate([c[name] for c in chunks]) for name in chunks[0]}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Same dtype, shape and bytes (NaNs included)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
