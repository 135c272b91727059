"""Speed work keeps the outputs: the plant, both estimators and the drag-free loop for fixed
seeds against the record in ``tests/data/bit_reference.*`` (made by ``tests/_bit_reference.py``).

On the machine of the record every array must be the same bit for bit. "The machine" is the
key of ``_bit_reference.machine_key``: the CPU's vendor, family, model, stepping and feature
flags, the C library, Python, NumPy, SciPy, the BLAS build with its kernel, the OpenBLAS
settings of the environment and FINUFFT. The CPU's name alone does not tell: an "AMD EPYC" of
family 25 (AVX2) and one of family 26 (AVX-512) give other bits with the same kernel choice.
Elsewhere the bits are not promised: the recorded rows must agree to round-off, which the
test bounds by what a change of BLAS kernel on one machine does: ``OPENBLAS_CORETYPE=Haswell``
and ``=Sandybridge`` against the native SkylakeX kernel moved the recorded values by at most,
relative to the array's largest magnitude, 1.2e-15 (plant), 1.5e-14 (estimates), 2.5e-12
(loop) and 2.8e-10 (batch-LS covariance, from a near-singular normal matrix). Each bound below
is about a thousandfold of that, room for other CPUs, and still fails on any change of model.
The record now comes from an AMD EPYC of family 26 (OpenBLAS's Haswell kernel); its rows and
those of the family-25 record before it differ by at most 6.6e-16 (plant), 1.2e-15
(estimates), 4e-13 (Kalman covariance), 5.9e-10 (batch-LS covariance) and 1.6e-12 (loop).
"""

import json

import _bit_reference as ref
import numpy as np
import pytest

RECORD = json.loads(ref.JSON.read_text())
ROWS = np.load(ref.NPZ)
SAME_MACHINE = RECORD["machine"] == ref.machine_key()
ROUND_OFF = 1e-9  # relative to the array's largest magnitude; see the module notes
ROUND_OFF_COVARIANCE = 1e-6


@pytest.mark.parametrize("case", sorted(ref.CASES))
def test_outputs_are_those_recorded(case):
    out = ref.CASES[case]()
    assert sorted(out) == sorted(RECORD["cases"][case])
    for name, values in out.items():
        recorded = ROWS[f"{case}.{name}"]
        if SAME_MACHINE:
            assert ref.digest(values) == RECORD["cases"][case][name], f"{case}.{name}: the bits changed"
        rows = values[:: ref.ROW_STRIDE]
        assert rows.shape == recorded.shape
        scale = np.max(np.abs(recorded))
        np.testing.assert_allclose(rows, recorded, rtol=0, atol=(ROUND_OFF_COVARIANCE if name.endswith("covariance") else ROUND_OFF) * scale, err_msg=f"{case}.{name}")
