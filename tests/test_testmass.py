"""Test-mass shape model (models.testmass)."""

import numpy as np
import pytest

from models.harmonics import evaluate_surface
from models.testmass import (
    TestMassShape,
    degree_rms,
    mc_offset,
    rough_shape,
    shape_from_table,
)
from models.validation import InputValueError


def test_rough_model_degree_amplitudes_follow_the_paper():
    # Paper Sec. III: A_1m ~ 300 nm, A_lm ~ 30/l nm. The degree RMS of a draw scatters with
    # 2l+1 degrees of freedom: averaged over l in [100, 1000] the ratio to 30/l is within 2%.
    shape = rough_shape(radius=0.0375, l_max=1000, rng=np.random.default_rng(5))
    rms = degree_rms(shape)
    l = np.arange(1001)
    ratio = rms[100:] / (30e-9 / l[100:])
    assert np.mean(ratio**2) == pytest.approx(1.0, rel=0.02)
    assert shape.alm[1].real.any()
    assert 50e-9 < rms[1] < 900e-9  # 3 degrees of freedom: wide but bounded


def test_rough_shape_is_seeded_and_real():
    a = rough_shape(radius=0.03, l_max=20, rng=np.random.default_rng(3))
    b = rough_shape(radius=0.03, l_max=20, rng=np.random.default_rng(3))
    c = rough_shape(radius=0.03, l_max=20, rng=np.random.default_rng(4))
    assert np.array_equal(a.alm, b.alm) and not np.array_equal(a.alm, c.alm)
    assert np.all(a.alm[:, 0].imag == 0)
    # The reality condition makes the surface real: evaluate_surface sums 2 Re; check
    # against an explicit sum over ±m.
    from scipy.special import sph_harm_y
    v = np.array([[0.3, -0.4, np.sqrt(1 - 0.25)]])
    th, ph = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    total = sum(a.coefficient(l, m) * sph_harm_y(l, m, th, ph) for l in range(1, 21) for m in range(-l, l + 1))
    assert abs(total.imag[0]) < 1e-20
    assert evaluate_surface(a.alm, v)[0] == pytest.approx(total.real[0], abs=1e-20)


def test_mc_offset_is_the_l1_surface():
    # r - r0 from A_1m equals d·n̂ for every direction.
    shape = rough_shape(radius=0.03, l_max=1, rng=np.random.default_rng(8))
    d = mc_offset(shape)
    rng = np.random.default_rng(0)
    v = rng.standard_normal((6, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    np.testing.assert_allclose(evaluate_surface(shape.alm, v), v @ d, atol=1e-22)


def test_shape_from_table_and_its_errors():
    s = shape_from_table([(1, 0, 1e-7, 0.0), (2, -1, 2e-9, 1e-9)], radius=0.03)
    assert s.coefficient(2, 1) == pytest.approx(-(2e-9 - 1e-9j))  # (-1)^1 conj
    with pytest.raises(InputValueError, match=r"^shape table row 0: expected a real A_30, got imaginary part 1e-09$"):
        shape_from_table([(3, 0, 1e-9, 1e-9)], radius=0.03)
    with pytest.raises(InputValueError, match=r"^shape table row 0: expected \|m\| <= l = 2, got m = 3$"):
        shape_from_table([(2, 3, 1e-9, 0.0)], radius=0.03)
    with pytest.raises(InputValueError, match=r"^shape table row 1: expected A_2,-1 agreeing with A_2,1 by the reality condition, got "):
        shape_from_table([(2, 1, 1e-9, 0.0), (2, -1, 1e-9, 0.0)], radius=0.03)
    with pytest.raises(InputValueError, match=r"^radius: expected a number > 0 \[m\], got -1\.0$"):
        TestMassShape(-1.0, np.zeros((2, 2)))
    with pytest.raises(InputValueError, match=r"^l_max: expected an integer >= 1, got 0$"):
        rough_shape(radius=0.03, l_max=0, rng=np.random.default_rng(0))
