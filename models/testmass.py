"""The test-mass shape: spherical-harmonic coefficients A_lm of paper Eq. 5.

The radius in the body frame is r(θ, φ) = r_0 + Σ_{l≥1} Σ_m A_lm Y_lm(θ, φ) with the
orthonormal, Condon–Shortley harmonics of :mod:`models.harmonics` (see there why the
paper's Eq. 7 factorial ratio is read as (l−m)!/(l+m)!). A real surface needs
A_{l,−m} = (−1)^m conj(A_lm) (the reality condition), so only m >= 0 is stored: an array
``alm`` of shape (l_max + 1, l_max + 1), entry [l, m], with A_l0 real and zeros for
m > l and for l = 0 (r_0 is kept apart).

The A_1m describe the offset of the geometric centre from the mass centre (Sec. III):
r ≈ r_0 + d·n̂ with d = (−2 c_1 Re A_11, 2 c_1 Im A_11, c_0 A_10), c_0 = √(3/4π),
c_1 = √(3/8π); :func:`mc_offset` returns d.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from .validation import InputShapeError, fail, integer, non_negative, positive

__all__ = [
    "TestMassShape",
    "degree_norm",
    "degree_rms",
    "mc_offset",
    "rough_shape",
    "shape_from_table",
]

_C0 = np.sqrt(3.0 / (4.0 * np.pi))
_C1 = np.sqrt(3.0 / (8.0 * np.pi))


@dataclass(frozen=True, eq=False)
class TestMassShape:
    """Test-mass shape: nominal radius and coefficients A_lm (m >= 0).

    Parameters
    ----------
    radius : float
        Nominal radius r_0 [m].
    alm : ndarray of complex, shape (l_max + 1, l_max + 1)
        A_lm for m >= 0 [m]; A_l0 real, zero above the diagonal and for l = 0.
    """

    __test__ = False  # not a pytest class despite the name

    radius: float
    alm: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        positive("radius", self.radius, "m")
        a = np.asarray(self.alm, dtype=complex)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
            fail("alm", "shape (l_max+1, l_max+1) with l_max >= 1", f"shape {a.shape}", InputShapeError, shown=True)
        if not np.all(np.isfinite(a)):
            fail("alm", "finite values [m]", "a non-finite entry", shown=True)
        if np.any(np.triu(a, 1) != 0):
            fail("alm", "zeros for m > l", "a non-zero entry above the diagonal", shown=True)
        if np.any(a[:, 0].imag != 0):
            l = int(np.flatnonzero(a[:, 0].imag)[0])
            fail("alm", f"a real A_{l}0 (a real surface)", a[l, 0])
        if np.any(a[0] != 0):
            fail("alm", "zeros for l = 0 (the l = 0 term is the radius)", a[0])
        a = a.copy()
        a.setflags(write=False)
        object.__setattr__(self, "alm", a)

    def __deepcopy__(self, memo) -> TestMassShape:
        return self  # immutable (A_lm read-only): a copied plant, or an FMU state, shares it

    @property
    def l_max(self) -> int:
        """Highest degree of the expansion [1]."""
        return self.alm.shape[0] - 1

    def coefficient(self, l: int, m: int) -> complex:
        """A_lm for any sign of m, from the reality condition [m]."""
        if abs(m) > l or l > self.l_max:
            return 0j
        a = self.alm[l, abs(m)]
        return complex(a) if m >= 0 else complex((-1) ** m * np.conj(a))

    def truncated(self, l_max: int) -> TestMassShape:
        """The same shape cut at degree l_max."""
        l_max = integer("l_max", l_max, minimum=1, maximum=self.l_max)
        return TestMassShape(self.radius, self.alm[: l_max + 1, : l_max + 1])


def rough_shape(
    *,
    radius: float,
    l_max: int = 1000,
    mc_offset_rms: float = 300e-9,
    shape_amplitude: float = 30e-9,
    spectral_index: float = 1.0,
    rng: np.random.Generator,
) -> TestMassShape:
    """The paper's rough shape model (Sec. III): A_1m ~ 300 nm, A_lm ~ 30/l nm for l >= 2.

    Each A_lm is drawn as a zero-mean Gaussian whose root-mean-square over m, the paper's
    "amplitude of the lth harmonic", is ``mc_offset_rms`` for l = 1 and
    ``shape_amplitude · l^(−spectral_index)`` for l >= 2: A_l0 real with variance σ_l²,
    A_lm (m > 0) complex with E|A_lm|² = σ_l², negative m by the reality condition.

    Parameters
    ----------
    radius : float
        Nominal radius r_0 [m].
    l_max : int
        Highest degree [1] (the 0.1 mm optical spot averages l above about 1000).
    mc_offset_rms : float
        RMS of A_1m [m].
    shape_amplitude : float
        Amplitude of the l-th harmonic times l [m].
    spectral_index : float
        Exponent of the 1/l law [1].
    rng : numpy.random.Generator
        Source of the draws.

    Returns
    -------
    TestMassShape
    """
    l_max = integer("l_max", l_max, minimum=1)
    for name, value in (("mc_offset_rms", mc_offset_rms), ("shape_amplitude", shape_amplitude)):
        non_negative(name, value, "m")
    l = np.arange(l_max + 1, dtype=float)
    sigma = np.zeros(l_max + 1)
    sigma[1] = mc_offset_rms
    sigma[2:] = shape_amplitude * l[2:] ** (-spectral_index)
    # One draw of two normals per (l, m) in a fixed order, so a seed fixes the shape
    # independently of how it is used later.
    g = rng.standard_normal((l_max + 1, l_max + 1, 2))
    m = np.arange(l_max + 1)
    alm = sigma[:, None] * (g[..., 0] + 1j * g[..., 1]) / np.sqrt(2.0)
    alm[:, 0] = sigma * g[:, 0, 0]
    alm[m[None, :] > m[:, None]] = 0.0
    alm[0] = 0.0
    return TestMassShape(radius, alm)


def shape_from_table(
    rows: Iterable[tuple[int, int, float, float]], *, radius: float, l_max: int | None = None
) -> TestMassShape:
    """A shape from user rows (l, m, Re A_lm, Im A_lm) [1, 1, m, m].

    Rows with m < 0 are accepted only if they agree with the reality condition
    A_{l,−m} = (−1)^m conj(A_lm) of a row given for +m (or stand alone, in which case
    +m is derived from them). Unlisted coefficients are zero.
    """
    rows = [tuple(r) for r in rows]
    for i, r in enumerate(rows):
        if len(r) != 4:
            fail(f"shape table row {i}", "(l, m, re, im)", r, InputShapeError)
    if not rows:
        fail("shape table", "at least one row", "no rows", shown=True)
    top = max(int(r[0]) for r in rows)
    l_max = top if l_max is None else int(l_max)
    alm = np.zeros((l_max + 1, l_max + 1), dtype=complex)
    given = np.zeros(alm.shape, dtype=bool)
    for i, (l, m, re, im) in enumerate(rows):
        row = f"shape table row {i}"
        if int(l) != l or int(m) != m:
            fail(row, "integers l and m", f"l={l!r}, m={m!r}", shown=True)
        l, m = int(l), int(m)
        if l < 1 or l > l_max:
            fail(row, f"l in 1..{l_max}", f"l = {l}", shown=True)
        if abs(m) > l:
            fail(row, f"|m| <= l = {l}", f"m = {m}", shown=True)
        if not (np.isfinite(re) and np.isfinite(im)):
            fail(row, "a finite coefficient [m]", f"({re}, {im})", shown=True)
        value = complex(re, im)
        if m == 0 and im != 0:
            fail(row, f"a real A_{l}0", f"imaginary part {im}", shown=True)
        plus_m = value if m >= 0 else (-1) ** m * np.conj(value)
        if given[l, abs(m)] and not np.isclose(alm[l, abs(m)], plus_m, rtol=1e-12, atol=0):
            fail(row, f"A_{l},{m} agreeing with A_{l},{-m} by the reality condition", value)
        alm[l, abs(m)] = plus_m
        given[l, abs(m)] = True
    return TestMassShape(radius, alm)


def mc_offset(shape: TestMassShape) -> np.ndarray:
    """Offset d of the geometric centre from the mass centre in the body frame [m], shape (3,).

    From the l = 1 terms: Σ_m A_1m Y_1m(n̂) = d · n̂.
    """
    a10 = shape.alm[1, 0].real
    a11 = shape.alm[1, 1]
    return np.array([-2.0 * _C1 * a11.real, 2.0 * _C1 * a11.imag, _C0 * a10])


def degree_norm(shape: TestMassShape) -> np.ndarray:
    """√(Σ_{m=−l}^{l} |A_lm|²) for each degree [m], shape (l_max+1,)."""
    a2 = np.abs(shape.alm) ** 2
    return np.sqrt(a2[:, 0] + 2.0 * a2[:, 1:].sum(axis=1))


def degree_rms(shape: TestMassShape) -> np.ndarray:
    """RMS of A_lm over −l <= m <= l for each degree (the paper's Fig. 3 quantity) [m], shape (l_max+1,)."""
    l = np.arange(shape.l_max + 1)
    return degree_norm(shape) / np.sqrt(2 * l + 1)
