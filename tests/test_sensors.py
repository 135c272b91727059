"""Tests of models.layouts and models.sensors: layouts, geometry matrix, noise floor, pair modes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from models.layouts import custom_layout, even_layout, icosahedral_layout, layout, octahedral_layout
from models.sensors import (
    calibration_mode,
    geometry_matrix,
    layout_anisotropy,
    mc_noise_floor,
    opposing_pairs,
    pseudo_inverse,
    science_geometry_matrix,
    science_mode,
)
from models.validation import InputShapeError, InputTypeError, InputValueError

ASD = 3e-12  # [m/sqrt(Hz)], paper Sec. IV
EVEN_COUNTS = (6, 8, 10, 12, 14, 16, 18)
ALL_LAYOUTS = {
    "octahedral": octahedral_layout,
    "icosahedral": icosahedral_layout,
    **{f"even{k}": (lambda k=k: even_layout(k)) for k in EVEN_COUNTS},
}


def _sorted_abs_gram(d: np.ndarray) -> np.ndarray:
    """Rotation-invariant fingerprint of a layout: sorted |ŝ_i·ŝ_j|."""
    return np.sort(np.abs(d @ d.T).ravel())


# ------------------------------------------------------------------------- layouts
@pytest.mark.parametrize("name", sorted(ALL_LAYOUTS))
def test_layout_unit_vectors_in_opposing_pairs(name: str) -> None:
    d = ALL_LAYOUTS[name]()
    k = d.shape[0]
    assert d.shape == (k, 3) and d.dtype == np.float64 and k % 2 == 0
    # Built by normalisation: norms equal 1 to a few ulp. Dividing by the norm rounds each
    # component (up to ~1.5 ulp with the norm's own rounding) and the norm computed again here
    # rounds its sum and square root (~1.5 ulp more, its order depending on the BLAS kernel:
    # 2 ulp above 1 with OpenBLAS's Haswell kernel): 4 eps bounds the sum.
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0, rtol=0.0, atol=4 * np.finfo(float).eps)
    assert np.array_equal(d[1::2], -d[0::2])
    assert np.array_equal(opposing_pairs(d), np.arange(k).reshape(-1, 2))
    custom_layout(d, require_pairs=True)  # the validator accepts every built-in layout


@pytest.mark.parametrize(("build", "k"), [(octahedral_layout, 6), (icosahedral_layout, 12)])
def test_polyhedra_are_isotropic_with_floor_3_over_k(build, k: int) -> None:
    s = geometry_matrix(build())
    assert s.shape == (k, 3)
    # S^T S = K/3 I exactly up to rounding of the normalised icosahedron vertices.
    assert np.allclose(s.T @ s, k / 3.0 * np.eye(3), rtol=0.0, atol=1e-14)
    floor = mc_noise_floor(s, ASD)
    assert np.allclose(floor, ASD * math.sqrt(3.0 / k), rtol=1e-13)
    # numbers.md: K=6 -> 2.1 pm/sqrt(Hz), K=12 -> 1.5 pm/sqrt(Hz).
    assert floor[0] == pytest.approx({6: 2.12e-12, 12: 1.50e-12}[k], rel=5e-3)


@pytest.mark.parametrize(("k", "build"), [(6, octahedral_layout), (12, icosahedral_layout)])
def test_even_layout_reproduces_polyhedra_up_to_rotation(k: int, build) -> None:
    # The gradient polish leaves tangential gradients < 1e-14, so the axes sit at the
    # minimum to ~1e-15; 1e-12 allows for the conditioning of the energy's Hessian.
    assert np.allclose(_sorted_abs_gram(even_layout(k)), _sorted_abs_gram(build()),
                       rtol=0.0, atol=1e-12)


def test_even_layout_other_counts_spread(record_property) -> None:
    table = {}
    for k in (8, 10, 14, 16, 18):
        d = even_layout(k)
        assert np.linalg.matrix_rank(d) == 3
        floor = mc_noise_floor(d, ASD)
        iso = ASD * math.sqrt(3.0 / k)
        aniso = layout_anisotropy(d)
        table[k] = (aniso, float(floor.max() / iso))
        # Requirement: each axis within 20% of the isotropic floor.
        assert np.all(np.abs(floor / iso - 1.0) < 0.2), (k, floor / iso)
        # The pair axes are well separated: no two closer than 30 degrees.
        axes = d[0::2]
        c = np.abs(axes @ axes.T)[np.triu_indices(k // 2, 1)]
        assert c.max() < math.cos(math.radians(30.0))
    record_property("even_layout_anisotropy", table)
    print("\nK: (eig_max/eig_min of S^T S, worst floor / isotropic floor)")
    for k, (a, r) in table.items():
        print(f"  {k:2d}: ({a:.4f}, {r:.4f})")
    # K = 8 is the cube diagonals and K = 14 is isotropic too (found by the construction).
    assert table[8][0] == pytest.approx(1.0, abs=1e-12)
    assert table[14][0] == pytest.approx(1.0, abs=1e-12)


def test_even_layout_deterministic_and_unshared() -> None:
    a = even_layout(10)
    a[0, 0] = 99.0  # a caller mutating its copy must not change the cached construction
    b = even_layout(10)
    c = even_layout(10)
    assert np.array_equal(b, c)
    assert b[0, 0] != 99.0
    # Canonical frame: the first axis is +z.
    assert np.allclose(b[0], [0.0, 0.0, 1.0], atol=1e-15)


def test_layout_dispatcher() -> None:
    assert np.array_equal(layout("octahedral"), octahedral_layout())
    assert np.array_equal(layout("icosahedral", 12), icosahedral_layout())
    assert np.array_equal(layout("even", 16), even_layout(16))


# ---------------------------------------------------------------- geometry, floors
@settings(max_examples=25, deadline=None)
@given(quat=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1),
    p=st.lists(st.floats(-1e-6, 1e-6), min_size=3, max_size=3))
def test_pseudo_inverse_recovers_p_in_any_rotated_layout(quat, p) -> None:
    rot = Rotation.from_quat(quat).as_matrix()
    d = even_layout(10) @ rot.T
    s = geometry_matrix(d)
    pinv = pseudo_inverse(s)
    assert pinv.shape == (3, 10)
    # S† S = I to the SVD's rounding, a few K·eps ~ 1e-14 (np.linalg.pinv does the same);
    # p̂ = S† (S p) = p to that relative error of |p| <= 1e-6 m.
    assert np.allclose(pinv @ s, np.eye(3), rtol=0.0, atol=1e-13)
    assert np.allclose(pinv @ (s @ np.array(p)), p, rtol=0.0, atol=1e-19)
    # The floor is rotation-invariant only in norm: trace of (S^T S)^-1 is invariant.
    assert np.sum(mc_noise_floor(s, ASD) ** 2) == pytest.approx(
        np.sum(mc_noise_floor(even_layout(10), ASD) ** 2), rel=1e-12)


def test_mc_noise_floor_independent_formula_and_monte_carlo() -> None:
    d = custom_layout([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0],
                       [0.6, 0.8, 0.0], [0.0, -0.6, 0.8]])
    s = geometry_matrix(d)
    # Independent computation through the normal equations (inv is fine in a test).
    expected = ASD * np.sqrt(np.diag(np.linalg.inv(s.T @ s)))
    assert np.allclose(mc_noise_floor(s, ASD), expected, rtol=1e-13)
    # Monte Carlo: white noise of sigma per sensor through S†; the std of p̂ is
    # floor * sqrt(fs/2). 40000 samples give 0.35% standard error; 2% is ~6 of them.
    rng = np.random.default_rng(2024)
    fs = 1000.0
    z = rng.standard_normal((40_000, 6)) * ASD * math.sqrt(fs / 2.0)
    p_hat = z @ pseudo_inverse(s).T
    assert np.allclose(p_hat.std(axis=0), expected * math.sqrt(fs / 2.0), rtol=0.02)


def test_mc_noise_floor_per_sensor_asd() -> None:
    s = octahedral_layout()
    asd = np.array([1.0, 1.0, 2.0, 2.0, 3.0, 3.0]) * 1e-12
    # Octahedron: S† = S^T/2, so axis x sees sensors 0, 1 with weight 1/2 each.
    assert np.allclose(mc_noise_floor(s, asd), [1e-12 / math.sqrt(2), 2e-12 / math.sqrt(2),
                                               3e-12 / math.sqrt(2)], rtol=1e-13)


# ---------------------------------------------------------------------- pair modes
def _shape_terms(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Even and odd functions of the direction: r(-n) = r(n) and r(-n) = -r(n) [m]."""
    q = np.array([[3.0, 1.0, 0.0], [1.0, -2.0, 0.5], [0.0, 0.5, -1.0]]) * 1e-8
    even = 20e-3 + np.einsum("ki,ij,kj->k", d, q, d)  # l = 0 gap plus l = 2 shape
    odd = d @ np.array([3e-7, -1e-7, 2e-7]) + 5e-9 * d[:, 0] ** 3  # l = 1 and l = 3
    return even, odd


@pytest.mark.parametrize("k", [6, 12, 18])
def test_science_and_calibration_modes_separate_parities(k: int) -> None:
    d = even_layout(k)
    pairs = opposing_pairs(d)
    rng = np.random.default_rng(k)
    p = rng.normal(scale=1e-9, size=(50, 3))
    even, odd = _shape_terms(d)
    z = p @ d.T - even - odd  # Eq. 20 with a static shape: z = p·ŝ - r(ŝ)
    sci = science_mode(z, pairs)
    cal = calibration_mode(z, pairs)
    a = pairs[:, 0]
    assert sci.shape == cal.shape == (50, k // 2)
    # Half-difference keeps p·ŝ_a and the odd terms; rounding of 20 mm terms ~ 4e-18 m.
    assert np.allclose(sci, p @ d[a].T - odd[a], rtol=0.0, atol=1e-17)
    # Half-sum cancels p and the odd terms.
    assert np.allclose(cal, np.broadcast_to(-even[a], cal.shape), rtol=0.0, atol=1e-17)
    # Science-mode geometry recovers p after the odd shape is removed.
    s_sci = science_geometry_matrix(d, pairs)
    p_hat = (sci + odd[a]) @ pseudo_inverse(s_sci).T
    assert np.allclose(p_hat, p, rtol=0.0, atol=1e-17)


def test_science_mode_floor_equals_full_floor() -> None:
    d = even_layout(16)
    s_sci = science_geometry_matrix(d, opposing_pairs(d))
    # Science outputs average two sensors: ASD/sqrt(2) each, half as many rows.
    assert np.allclose(mc_noise_floor(s_sci, ASD / math.sqrt(2.0)), mc_noise_floor(d, ASD),
                       rtol=1e-13)


def test_opposing_pairs_in_any_order() -> None:
    d = icosahedral_layout()
    perm = np.random.default_rng(0).permutation(12)
    pairs = opposing_pairs(d[perm])
    assert pairs.shape == (6, 2)
    assert np.all(pairs[:, 0] < pairs[:, 1])
    assert np.allclose(d[perm][pairs[:, 0]], -d[perm][pairs[:, 1]], atol=0.0)
    assert sorted(pairs.ravel().tolist()) == list(range(12))


# ------------------------------------------------------------------------ bad input
def test_custom_layout_rejects_non_unit_row() -> None:
    d = octahedral_layout()
    d[2] *= 1.0 + 1e-6
    with pytest.raises(InputValueError,
                       match=r"^sensor_direction: expected unit vectors \(\|norm - 1\| <= 1e-09\), got norm 1\.000001\d* in row 2$"):
        custom_layout(d)
    d = octahedral_layout()
    d[3] *= 1.0 + 1e-10  # within the 1e-9 tolerance
    custom_layout(d)


@pytest.mark.parametrize(
    ("directions", "kind", "match"),
    [
        ([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]], InputValueError,
         r"^sensor_direction: expected directions spanning 3-D \(rank 3\), got rank 2$"),
        ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, math.sqrt(1 - 1e-16), 1e-8]], InputValueError,
         r"^sensor_direction: expected directions spanning 3-D \(condition number of S <= 1e\+06\), got condition number"),
        ([[1.0, 0.0]], InputShapeError, r"^sensor_direction: expected shape \(K, 3\) with K >= 1, got shape \(1, 2\)$"),
        ([[1.0, 0.0, np.nan]], InputValueError,
         r"^sensor_direction: expected finite values, got sensor_direction\[0, 2\] = nan$"),
        ([["1", "0", "0"]], InputTypeError, r"^sensor_direction: expected an array of real numbers, got dtype <U1$"),
    ],
)
def test_custom_layout_rejects_degenerate(directions, kind, match: str) -> None:
    with pytest.raises(kind, match=match):
        custom_layout(directions)


def test_custom_layout_require_pairs() -> None:
    d = np.vstack([np.eye(3), [[-1.0, 0.0, 0.0]]])
    custom_layout(d)  # fine without the pair requirement
    with pytest.raises(InputValueError, match=r"^sensor_direction: expected an even number of rows for pairs, got 3 rows$"):
        custom_layout(np.eye(3), require_pairs=True)
    with pytest.raises(InputValueError, match=r"^sensor_direction: expected opposing pairs within tol=1e-09 "
                       r"\(one opposite per row\), got 0 opposites of row 1"):
        custom_layout(d, require_pairs=True)


@pytest.mark.parametrize("count", [4, 7, 20, 6.0, True, "12"])
def test_even_layout_rejects_bad_count(count) -> None:
    # An integer out of the list is a bad value; a float, a bool or a string a bad kind.
    kind = InputValueError if type(count) is int else InputTypeError
    expected = "an even integer in \\[6, 18\\]" if kind is InputValueError else "an integer"
    with pytest.raises(kind, match=rf"^count: expected {expected}, got "):
        even_layout(count)


@pytest.mark.parametrize(
    ("args", "kind", "match"),
    [
        (("cubic",), InputValueError, r"^name: expected 'octahedral', 'icosahedral' or 'even', got 'cubic'$"),
        (("octahedral", 8), InputValueError, r"^count: expected 6 or None for the octahedral layout, got 8$"),
        (("even",), InputTypeError, r"^count: expected an even integer in \[6, 18\] for the 'even' layout, got None$"),
    ],
)
def test_layout_rejects_bad_arguments(args, kind, match: str) -> None:
    with pytest.raises(kind, match=match):
        layout(*args)


def test_geometry_functions_reject_bad_input() -> None:
    with pytest.raises(InputValueError, match=r"^S: expected rank 3, got rank 2$"):
        pseudo_inverse([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    with pytest.raises(InputValueError, match=r"^asd: expected values >= 0 \[m/√Hz\], got -1\.0$"):
        mc_noise_floor(octahedral_layout(), -1.0)
    with pytest.raises(InputShapeError, match=r"^asd: expected a scalar or shape \(6,\), got shape \(5,\)$"):
        mc_noise_floor(octahedral_layout(), np.ones(5))
    with pytest.raises(InputValueError, match=r"^tol: expected a number > 0, got 0$"):
        opposing_pairs(octahedral_layout(), tol=0)


@pytest.mark.parametrize(
    ("pairs", "kind", "match"),
    [
        (np.array([[0, 1, 2]]), InputShapeError, r"^pairs: expected shape \(P, 2\), got shape \(1, 3\)$"),
        (np.array([[0.0, 1.0]]), InputTypeError, r"^pairs: expected an integer array of shape \(P, 2\), got dtype float64$"),
        (np.array([[0, 6]]), InputValueError, r"^pairs: expected sensor indices 0\.\.5, got values 0\.\.6$"),
        (np.array([[0, 1], [1, 2]]), InputValueError, r"^pairs: expected each sensor at most once, got repeated indices$"),
    ],
)
def test_modes_reject_bad_pairs(pairs, kind, match: str) -> None:
    z = np.zeros((4, 6))
    with pytest.raises(kind, match=match):
        science_mode(z, pairs)
    with pytest.raises(kind, match=match):
        calibration_mode(z, pairs)
