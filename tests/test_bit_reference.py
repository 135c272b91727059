"""Speed work keeps the outputs: the plant, both estimators and the drag-free loop for fixed
seeds against the record in ``tests/data/bit_reference.*`` (made by ``tests/_bit_reference.py``).

On the machine of the record (same CPU model, NumPy, BLAS kernel, FINUFFT and Python) every
array must be the same bit for bit. Elsewhere the bits are not promised: the recorded rows
must agree to round-off, which the test bounds by what a change of BLAS kernel on one machine
does: ``OPENBLAS_CORETYPE=Haswell`` and ``=Sandybridge`` against the native SkylakeX kernel
moved the recorded values by at most, relative to the array's largest magnitude, 1.2e-15
(plant), 1.5e-14 (estimates), 2.5e-12 (loop) and 2.8e-10 (batch-LS covariance, from a
near-singular normal matrix). Each bound below is about a thousandfold of that, room for
other CPUs, and still fails on any change of model. The record was then made anew on an AMD
EPYC (OpenBLAS's Haswell kernel; commit 6d4dfc9, the batch-LS covariance's in-band scale):
its rows and the Intel record's differ by at most 1.2e-15 (plant), 1.3e-15 (estimates),
3.1e-13 (Kalman covariance) and 1.2e-12 (loop), within the same bounds.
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
