"""What the property-based test modules (``test_properties_*.py``) share: the paths, the
hypothesis settings and a context in which numpy warnings are errors."""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path

from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"

# Every file example writes one small HDF5 file (a few ms); the estimator examples run
# 6 s of data through an estimator (0.05-0.15 s with one BLAS thread).
FEW = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SOME = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@contextlib.contextmanager
def numpy_warnings_are_errors():
    """Within it, any warning (numpy's overflow and invalid-value ones included) is raised."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield
