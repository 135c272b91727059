"""Spherical harmonics and Wigner d-matrices (models.harmonics)."""

import numpy as np
import pytest
from scipy.special import sph_harm_y

from models.harmonics import (
    evaluate_surface,
    legendre_columns,
    sph_harm_columns,
    wigner_d_columns,
)
from models.validation import InputShapeError, InputTypeError, InputValueError


def _unit(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


def test_harmonics_match_scipy_orthonormal_condon_shortley():
    # Same convention as scipy's sph_harm_y (orthonormal, Condon-Shortley phase); the
    # recursions and scipy agree to rounding: 1e-13 leaves room for l = 40 growth of errors.
    rng = np.random.default_rng(1)
    v = _unit(rng, 7)
    y = sph_harm_columns(40, 8, v)
    theta, phi = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    for l in range(41):
        for n in range(min(l, 8) + 1):
            np.testing.assert_allclose(y[l, n], sph_harm_y(l, n, theta, phi), rtol=0, atol=1e-13)


def test_legendre_stable_at_l_1000_addition_theorem():
    # Σ_m |Y_lm|² = (2l+1)/4π at any point: a check of every order at l = 1000, where a
    # factorial-based evaluation would overflow. Tolerance: accumulated rounding of 1000
    # recursion steps, measured 4e-13 relative near the pole (x = 0.999).
    x = np.array([-0.97, -0.3, 0.0, 0.5, 0.999])
    p = legendre_columns(1000, np.arange(1001), x)
    s = p[1000, 0] ** 2 + 2 * np.sum(p[1000, 1:] ** 2, axis=0)
    np.testing.assert_allclose(s, 2001 / (4 * np.pi), rtol=1e-12)


def test_wigner_d_small_degree_closed_forms():
    # d^1 in closed form (standard convention, d^1_{10} = -sin β/√2).
    b = 0.83
    ref = {
        (1, 1): (1 + np.cos(b)) / 2, (1, 0): -np.sin(b) / np.sqrt(2), (1, -1): (1 - np.cos(b)) / 2,
        (0, 1): np.sin(b) / np.sqrt(2), (0, 0): np.cos(b), (0, -1): -np.sin(b) / np.sqrt(2),
        (-1, 1): (1 - np.cos(b)) / 2, (-1, 0): np.sin(b) / np.sqrt(2), (-1, -1): (1 + np.cos(b)) / 2,
    }
    for l, d in wigner_d_columns(1, np.array([-1, 0, 1]), b):
        if l == 1:
            for (mp, m), value in ref.items():
                assert d[mp + 1, m + 1] == pytest.approx(value, abs=1e-15)


@pytest.mark.parametrize("beta", [1e-3, 0.3, 2.9])
def test_wigner_d_columns_orthonormal_at_l_1000(beta):
    # Columns of the orthogonal matrix d^l(β) have unit norm and are mutually orthogonal;
    # at l = 1000 this checks the recursion's stability (tolerance 1e-12: 1000 steps of
    # rounding).
    cols = np.array([0, 1, 7, 60, 200])
    for l, d in wigner_d_columns(1000, cols, beta):
        pass
    gram = d.T @ d
    np.testing.assert_allclose(gram, np.eye(cols.size), atol=1e-12)


def test_evaluate_surface_of_single_harmonics():
    # A real combination A_32 Y_32 + conj: 2 Re(A Y_32) at each point.
    rng = np.random.default_rng(2)
    v = _unit(rng, 5)
    alm = np.zeros((4, 4), complex)
    alm[3, 2] = 1e-9 * (0.3 - 0.7j)
    theta, phi = np.arccos(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])
    expected = 2 * (alm[3, 2] * sph_harm_y(3, 2, theta, phi)).real
    np.testing.assert_allclose(evaluate_surface(alm, v), expected, rtol=0, atol=1e-24)


def test_bad_degrees_and_directions_are_named():
    with pytest.raises(InputValueError, match=r"^l_max: expected an integer >= 0, got -1$"):
        legendre_columns(-1, np.array([0]), np.array([0.5]))
    with pytest.raises(InputTypeError, match=r"^n_max: expected an integer, got 2\.5$"):
        sph_harm_columns(4, 2.5, np.array([[0.0, 0.0, 1.0]]))
    with pytest.raises(InputShapeError, match=r"^directions: expected shape \(P, 3\), got shape \(1, 2\)$"):
        sph_harm_columns(4, 2, np.array([[0.0, 1.0]]))
    with pytest.raises(InputValueError, match=r"^orders: expected orders >= 0, got -1$"):
        legendre_columns(4, np.array([0, -1]), np.array([0.5]))
