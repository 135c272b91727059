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

__all__ = [
    "TestMassShape",
    "rough_shape",
    "shape_from_table",
    "mc_offset",
    "degree_rms",
    "degree_norm",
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
        if not np.isfinite(self.radius) or self.radius <= 0:
            raise ValueError(f"radius must be > 0 m, got {self.radius!r}")
        a = np.asarray(self.alm, dtype=complex)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
            raise ValueError(f"alm must have shape (l_max+1, l_max+1) with l_max >= 1, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("alm must be finite")
        if np.any(np.triu(a, 1) != 0):
            raise ValueError("alm[l, m] must be zero for m > l")
        if np.any(a[:, 0].imag != 0):
            l = int(np.flatnonzero(a[:, 0].imag)[0])
            raise ValueError(f"A_{l}0 must be real for a real surface, got {a[l, 0]}")
        if np.any(a[0] != 0):
            raise ValueError("alm[0] must be zero: the l = 0 term is the radius")
        a = a.copy()
        a.setflags(write=False)
        object.__setattr__(self, "alm", a)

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

    def truncated(self, l_max: int) -> "TestMassShape":
        """The same shape cut at degree l_max."""
        if not 1 <= l_max <= self.l_max:
            raise ValueError(f"l_max must be in 1..{self.l_max}, got {l_max}")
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
    if int(l_max) != l_max or l_max < 1:
        raise ValueError(f"l_max must be an integer >= 1, got {l_max!r}")
    for name, value in (("mc_offset_rms", mc_offset_rms), ("shape_amplitude", shape_amplitude)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be >= 0 m, got {value!r}")
    l_max = int(l_max)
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
            raise ValueError(f"shape table row {i} must be (l, m, re, im), got {r!r}")
    if not rows:
        raise ValueError("shape table is empty")
    top = max(int(r[0]) for r in rows)
    l_max = top if l_max is None else int(l_max)
    alm = np.zeros((l_max + 1, l_max + 1), dtype=complex)
    given = np.zeros(alm.shape, dtype=bool)
    for i, (l, m, re, im) in enumerate(rows):
        if int(l) != l or int(m) != m:
            raise ValueError(f"shape table row {i}: l and m must be integers, got l={l!r}, m={m!r}")
        l, m = int(l), int(m)
        if l < 1 or l > l_max:
            raise ValueError(f"shape table row {i}: l must be in 1..{l_max}, got {l}")
        if abs(m) > l:
            raise ValueError(f"shape table row {i}: |m| must be <= l = {l}, got m = {m}")
        if not (np.isfinite(re) and np.isfinite(im)):
            raise ValueError(f"shape table row {i}: coefficient must be finite, got ({re}, {im})")
        value = complex(re, im)
        if m == 0 and im != 0:
            raise ValueError(f"shape table row {i}: A_{l}0 must be real, got imaginary part {im}")
        positive = value if m >= 0 else (-1) ** m * np.conj(value)
        if given[l, abs(m)] and not np.isclose(alm[l, abs(m)], positive, rtol=1e-12, atol=0):
            raise ValueError(
                f"shape table row {i}: A_{l},{m} = {value} contradicts the reality condition "
                f"with A_{l},{-m}"
            )
        alm[l, abs(m)] = positive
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
