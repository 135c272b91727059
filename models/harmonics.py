"""Spherical harmonics and Wigner d-matrices, stable to degree l = 1000 and beyond.

Convention
----------
The project uses the *orthonormal* complex spherical harmonics with the Condon–Shortley
phase, the form used in quantum mechanics and by the rotation matrices of paper Eq. 9:

    Y_lm(θ, φ) = N_lm P_l^m(cos θ) e^{imφ},   N_lm = sqrt((2l+1)/(4π) · (l−m)!/(l+m)!),

with P_l^m carrying the factor (−1)^m, so that Y_{l,−m} = (−1)^m conj(Y_lm) and
∫ Y_lm conj(Y_l'm') dΩ = δ_ll' δ_mm'.

The paper's Eq. 7 prints the factorial ratio upside down, (l+m)!/(l−m)!. That form is not
orthonormal, grows like (2l)! for m = l (about 10^2500 at l = 1000) and is not the basis in
which the rotation law Eq. 9 holds with unitary d-matrices; Eq. 9 — which the paper uses to
derive Eq. 11–12 — is only true for the orthonormal form. We therefore adopt the standard
(l−m)!/(l+m)! and read the shape coefficients A_lm of Eq. 5 in that basis. A table given
in the paper's literal normalisation would convert by A_lm ← A_lm · (l+m)!/(l−m)!.

Wigner d-matrices use the standard convention d^l_{m'm}(β) = <l m'| exp(−iβJ_y) |l m>
(e.g. d^1_{10}(β) = −sin β/√2), and D^l_{m'm}(α, β, γ) = e^{−im'α} d^l_{m'm}(β) e^{−imγ}
for the rotation Rz(α)Ry(β)Rz(γ); then Y_lm(R⁻¹ r) = Σ_{m'} Y_{lm'}(r) D^l_{m'm}(R).

Numerics
--------
Both families are computed by three-term recursions in the degree l, which are stable for
all orders (no factorials are formed): the normalised associated Legendre functions by the
standard column recursion, the d-matrices by the Edmonds recursion in l for fixed (m', m),
seeded at l = max(|m'|, |m|) in logarithmic form so that nothing overflows; seeds that
underflow are below 1e-300 and stay negligible up to l = 1000.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.special import gammaln

from .validation import InputShapeError, fail, integer, real_array

__all__ = [
    "evaluate_surface",
    "legendre_columns",
    "sph_harm_columns",
    "wigner_d_columns",
]


def legendre_columns(l_max: int, orders: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Fully normalised associated Legendre functions for a set of orders m, all degrees.

    The factor c_lm of Eq. 7 in its orthonormal form (see the module notes for the paper's
    misprint) times P_l^m: the θ part of Eq. 6.

    Returns P̄_lm(x) = N_lm P_l^m(x) (Condon–Shortley phase included), so that
    Y_lm(θ, φ) = P̄_lm(cos θ) e^{imφ}.

    Parameters
    ----------
    l_max : int
        Highest degree [1].
    orders : array_like of int, shape (M,)
        Non-negative orders m [1].
    x : array_like, shape (P,)
        Arguments cos θ [1].

    Returns
    -------
    ndarray, shape (l_max + 1, M, P)
        Entry [l, i, p] is P̄_{l, orders[i]}(x[p]); zero where l < m.
    """
    l_max = integer("l_max", l_max, minimum=0)
    orders = np.asarray(orders, dtype=int).ravel()
    if np.any(orders < 0):
        fail("orders", "orders >= 0", int(orders[orders < 0][0]))
    x = np.atleast_1d(np.asarray(x, dtype=float))
    sin_t = np.sqrt(np.clip(1.0 - x * x, 0.0, None))
    out = np.zeros((l_max + 1, orders.size, x.size))
    if orders.size == 0:
        return out
    # Seeds P̄_mm = (-1)^m sqrt((2m+1)/(4π) · Π_k (2k-1)/(2k)) sin^m θ, in log form.
    m_top = int(orders.max())
    k = np.arange(1, m_top + 1)
    log_prod = np.concatenate([[0.0], np.cumsum(np.log((2 * k - 1) / (2 * k)))])
    mf = orders.astype(float)
    log_c = 0.5 * (np.log((2 * mf + 1) / (4 * np.pi)) + log_prod[orders])
    with np.errstate(divide="ignore", invalid="ignore"):
        log_s = np.log(sin_t)
        pmm = np.exp(log_c[:, None] + np.where(orders[:, None] == 0, 0.0, mf[:, None] * log_s[None, :]))
    pmm *= np.where(orders % 2 == 1, -1.0, 1.0)[:, None]
    m2 = mf * mf
    for l in range(l_max + 1):
        seed = orders == l
        first = orders == l - 1
        rec = orders < l - 1
        if seed.any():
            out[l, seed] = pmm[seed]
        if first.any():
            out[l, first] = np.sqrt(2.0 * l + 1.0) * x[None, :] * out[l - 1, first]
        if rec.any():
            a = np.sqrt((4.0 * l * l - 1.0) / (l * l - m2[rec]))
            b = np.sqrt(((l - 1.0) ** 2 - m2[rec]) / (4.0 * (l - 1.0) ** 2 - 1.0))
            out[l, rec] = a[:, None] * (x[None, :] * out[l - 1, rec] - b[:, None] * out[l - 2, rec])
    return out


def sph_harm_columns(l_max: int, n_max: int, directions: np.ndarray) -> np.ndarray:
    """Orthonormal Y_ln at given unit directions for 0 <= n <= n_max and all l <= l_max.

    Eq. 6, Y_lm(θ, φ) = c_lm P_l^m(cos θ) e^{imφ}, with c_lm of Eq. 7 (orthonormal form).

    Parameters
    ----------
    l_max : int
        Highest degree [1].
    n_max : int
        Highest order n [1]; negative orders follow from Y_{l,−n} = (−1)^n conj(Y_ln).
    directions : array_like, shape (P, 3)
        Unit vectors (x, y, z) in the frame of the expansion [1].

    Returns
    -------
    ndarray of complex, shape (l_max + 1, n_max + 1, P)
    """
    n_max = integer("n_max", n_max, minimum=0)
    d = np.atleast_2d(real_array("directions", directions, finite=False))
    if d.ndim != 2 or d.shape[1] != 3:
        fail("directions", "shape (P, 3)", f"shape {d.shape}", InputShapeError, shown=True)
    x = np.clip(d[:, 2], -1.0, 1.0)
    eta = np.arctan2(d[:, 1], d[:, 0])
    p = legendre_columns(l_max, np.arange(n_max + 1), x)
    phase = np.exp(1j * np.arange(n_max + 1)[:, None] * eta[None, :])
    return p * phase[None, :, :]


def _seed_values(l0: np.ndarray, mp: np.ndarray, m: np.ndarray, beta: float) -> np.ndarray:
    """d^{l0}_{m' m}(β) at the seeding degree l0 = max(|m'|, |m|), computed in log form."""
    c = np.cos(beta / 2.0)
    s = np.sin(beta / 2.0)
    l0f = l0.astype(float)
    # Cases: m' = l0 ; m' = -l0 ; |m| = l0 > |m'| (m = +l0 or -l0).
    val = np.zeros(l0.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_c = np.log(abs(c)) if c != 0 else -np.inf
        log_s = np.log(abs(s)) if s != 0 else -np.inf

        def term(k_other: np.ndarray, pow_c: np.ndarray, pow_s: np.ndarray) -> np.ndarray:
            log_binom = 0.5 * (gammaln(2 * l0f + 1) - gammaln(l0f + k_other + 1) - gammaln(l0f - k_other + 1))
            lc = np.where(pow_c == 0, 0.0, pow_c * log_c)
            ls = np.where(pow_s == 0, 0.0, pow_s * log_s)
            sign = np.sign(c) ** pow_c * np.sign(s) ** pow_s
            return sign * np.exp(log_binom + lc + ls)

        # m' = l0:  d = (-1)^{l0-m} sqrt(C(2l0, l0+m)) c^{l0+m} s^{l0-m}
        case1 = mp == l0
        v1 = (-1.0) ** (l0 - m) * term(m, l0 + m, l0 - m)
        # m' = -l0: d = sqrt(C(2l0, l0+m)) c^{l0-m} s^{l0+m}
        case2 = (mp == -l0) & ~case1
        v2 = term(m, l0 - m, l0 + m)
        # m = l0 (> |m'|): d = sqrt(C(2l0, l0+m')) c^{l0+m'} s^{l0-m'}
        case3 = (m == l0) & ~case1 & ~case2
        v3 = term(mp, l0 + mp, l0 - mp)
        # m = -l0 (> |m'|): d^{l}_{m',-l} = (-1)^{m'+l} d^{l}_{-m', l}
        case4 = (m == -l0) & ~case1 & ~case2 & ~case3
        v4 = (-1.0) ** (mp + l0) * term(-mp, l0 - mp, l0 + mp)
    val = np.where(case1, v1, val)
    val = np.where(case2, v2, val)
    val = np.where(case3, v3, val)
    val = np.where(case4, v4, val)
    return np.nan_to_num(val, nan=0.0, posinf=0.0, neginf=0.0)


def wigner_d_columns(
    l_max: int, columns: np.ndarray, beta: float, *, rows: np.ndarray | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (l, d^l[rows, columns]) for l = 0 … l_max, by the stable recursion in l.

    The rotation matrices d^l_{mn}(θ_p) of Eq. 9, which carry the body-frame harmonics of
    Eq. 5 into the inertial frame (Eq. 10–12).

    Parameters
    ----------
    l_max : int
        Highest degree [1].
    columns : array_like of int, shape (C,)
        Second index m of d^l_{m' m}(β) [1].
    beta : float
        Rotation angle β [rad].
    rows : array_like of int, shape (R,), optional
        First index m' [1]; default −l_max … l_max.

    Yields
    ------
    l : int
    d : ndarray, shape (R, C)
        d^l_{rows, columns}(β); zero where |m'| > l or |m| > l. The same array object is
        reused between iterations: copy it to keep it.
    """
    l_max = integer("l_max", l_max, minimum=0)
    cols = np.asarray(columns, dtype=int)
    mp = np.arange(-l_max, l_max + 1) if rows is None else np.asarray(rows, dtype=int)
    MP, M = np.meshgrid(mp, cols, indexing="ij")
    l0 = np.maximum(np.abs(MP), np.abs(M))
    seeds = _seed_values(l0, MP, M, float(beta))
    cb = np.cos(beta)
    mm = (MP * M).astype(float)
    mp2 = (MP * MP).astype(float)
    m2 = (M * M).astype(float)
    d_prev = np.zeros(MP.shape)  # d^{l-2}
    d_cur = np.zeros(MP.shape)  # d^{l-1}
    for l in range(l_max + 1):
        if l == 0:
            d_new = np.where(l0 == 0, 1.0, 0.0)
        elif l == 1:
            d_new = np.where(l0 == 1, seeds, np.where(l0 == 0, cb, 0.0))
        else:
            lf = float(l)
            with np.errstate(divide="ignore", invalid="ignore"):
                pre = lf * (2 * lf - 1) / np.sqrt((lf * lf - mp2) * (lf * lf - m2))
                back = np.sqrt(((lf - 1) ** 2 - mp2) * ((lf - 1) ** 2 - m2)) / ((lf - 1) * (2 * lf - 1))
                rec = pre * ((cb - mm / ((lf - 1) * lf)) * d_cur - back * d_prev)
            d_new = np.where(l0 < l, rec, np.where(l0 == l, seeds, 0.0))
        d_prev, d_cur = d_cur, d_new
        yield l, d_cur


def evaluate_surface(alm: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Directly evaluate r(θ, φ) − r_0 = Σ_{l≥1} Σ_m A_lm Y_lm (Eq. 5) at body-frame directions.

    This is the independent, slow evaluation used to check the fast sensor models: it
    needs every order m, so its cost is O(l_max²) per direction.

    Parameters
    ----------
    alm : ndarray of complex, shape (l_max + 1, l_max + 1)
        Coefficients A_lm for m >= 0 [m]; negative m follow from the reality condition.
    directions : ndarray, shape (P, 3)
        Unit vectors in the body frame [1].

    Returns
    -------
    ndarray, shape (P,)
        Surface height above the nominal radius [m].
    """
    alm = np.asarray(alm)
    l_max = alm.shape[0] - 1
    d = np.atleast_2d(np.asarray(directions, dtype=float))
    x = np.clip(d[:, 2], -1.0, 1.0)
    phi = np.arctan2(d[:, 1], d[:, 0])
    total = np.zeros(d.shape[0])
    for m in range(l_max + 1):
        p = legendre_columns(l_max, np.array([m]), x)[:, 0, :]  # (l, P)
        coeff = alm[:, m].copy()
        coeff[0] = 0.0
        s = coeff @ p  # Σ_l A_lm P̄_lm, complex (P,)
        if m == 0:
            total += s.real
        else:
            # A_{l,-m} Y_{l,-m} = conj(A_lm Y_lm): the pair contributes 2 Re.
            total += 2.0 * (s * np.exp(1j * m * phi)).real
    return total
