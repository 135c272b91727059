"""One block's lines synthesised at its samples: Chebyshev-weighted non-uniform FFTs.

:class:`~models.damped_polhode.DampedLines` gives each block of samples a Taylor polynomial
in θ_p of its line coefficients (:class:`BlockLines`); this module sums that polynomial over
the lines at the samples of one sub-block (:func:`synthesise`).

Sub-blocks. A block is cut into sub-blocks of M samples (``SUB_BLOCK`` of
:mod:`models.damped_polhode`, fewer where the tolerance asks, the last one shorter), on the
absolute sample index. Around the middle sample c of a sub-block (b = i − c, |b| <= M/2)
each line e^{inψ_p + imφ_p} (m = n + j) is

    e^{iΦ_c} e^{iν b} e^{imε(b)},   ν = nψ_p' + mφ_p'(c),   ε(b) = φ_p(c + b) − φ_p(c) − φ_p'(c) b

(ε, the bend of the polhode phase as Ω_p drifts, summed in closed form by :func:`_bend`), and
the block's polynomial is re-centred at θ_c = θ_p(c) exactly (c'_k = Σ_{j>=k} c_j
(θ_c − θ_a)^{j−k}/(j−k)!). With δ = θ_p − θ_c and e^{imε} = Σ_q (imε)^q/q!, a sample is the
sum over terms (k, q) of weights w_kq(b) = δ^k/k! ε^q times fixed-frequency line sums with
strengths c'_k (im)^q/q! e^{iΦ_c}.

Terms left out. Terms whose size bound S'_kq |δ|^k/k! |ε|^q (S'_kq = Σ_l |c'_k| |m|^q over a
sensor's lines and terms, gradient terms at 1 mrad) is small are left out, smallest first,
while they add up to <= tolerance/8; the bend series is cut at q = 6 (its tail bounded by
|mε|^7/7!).

Weights. The weights of the kept terms are Chebyshev polynomials in b/(M/2) of the lowest
degree D whose largest deviation, over the sub-block's samples, times S'_kq adds up to
<= tolerance/8; so the sub-block is D + 1 fixed-frequency sums, one per Chebyshev degree,
each a type-1 non-uniform FFT (FINUFFT) from the lines' frequencies ν to the M samples, two
real sensors' sums packed in one complex transform (:func:`_packed_type1`).

Error budget of a sample and sensor: tolerance/8 (terms left out) + tolerance/8 (bend tail)
+ tolerance/8 (the weights' fit) + tolerance/8 (phase rounding) + tolerance/2 (the FFTs: each
degree's transform at FINUFFT tolerance eps = share/(2 S), its error taken as eps times the
strengths' sum, as for :class:`~models.synthesis.LineSeries`). Two floors: the FFTs'
tolerance is at least 1e-14 (relative to the strengths, as the undamped model's), and the
phase of a mode b carries ~|b| 2^-52 rad of rounding (the frequency's and FINUFFT's), so the
sub-block is shortened until that stays below tolerance/8 (:func:`sub_block_length`, not
below 16 samples); a sub-block whose bounds are not met is halved.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import finufft
import numpy as np

from .phase import wrapped_phase
from .rigidbody import SymmetricMotion
from .synthesis import _FFTW_FLAGS

__all__ = ["BlockLines", "sub_block_length", "synthesise"]

_MIN_SUB_BLOCK = 16  # samples: the shortest sub-block a fit bound may halve to
_MAX_BEND = 6  # highest order Q of the bend expansion
_MAX_PLANS = 8  # non-uniform FFT plans kept
_MAX_DEGREE = 8  # highest Chebyshev degree of the weights in a sub-block
_TWO_PI = np.longdouble("6.28318530717958647692528676655900577")  # 2π in extended precision
_PHASE_ROUNDING = 2.0**-52  # rad per sample of |b|: the rounding in the phase of a type-1 mode b


class BlockLines:
    """One block's Taylor coefficients as lines: c[k, q, s, l] (the weight w_n = 2 of n >= 1
    included), each line's n and m = n + j, and the sizes Σ_l |c| |m|^q' per sensor.

    Parameters
    ----------
    c : ndarray of complex, shape (K + 1, Q, S, N+1, 2B+1)
        The block's line coefficients and their θ_p-derivatives at ``theta``
        [m/rad^k] (the ``terms`` of :class:`~models.damped_polhode.DampedLines`).
    mid : float
        The block's middle time [s].
    theta : float
        θ_p there [rad].
    """

    def __init__(self, c: np.ndarray, mid: float, theta: float) -> None:
        k1, q, s, n1, j = c.shape
        band = (j - 1) // 2
        c = c.astype(complex, copy=True)
        c[:, :, :, 1:, :] *= 2.0
        self.coefficients = c.reshape(k1, q, s, n1 * j)
        n = np.repeat(np.arange(n1), j)
        self.n = n.astype(float)
        self.m = (n + np.tile(np.arange(-band, band + 1), n1)).astype(float)
        self.mid = mid
        self.theta = theta
        scale = np.array([1.0] + [1e-3] * (q - 1))[None, :, None, None]  # gradient terms at 1 mrad
        mag = np.abs(self.coefficients) * scale
        am = np.abs(self.m)
        # size[k, r, s] = Σ_{q, l} |c[k, q, s, l]| |m_l|^r, r = 0 … _MAX_BEND + 1
        self.size = np.stack([np.einsum("kqsl,l->ks", mag, am**r) for r in range(_MAX_BEND + 2)], axis=1)
        self.flat = self.coefficients.reshape(k1, -1)


def sub_block_length(lines: BlockLines, tolerance: float, longest: int) -> int:
    """Sub-block length M [samples] for a block's lines: ``longest``, or shorter where the phase
    rounding of the modes (~|b| 2^-52 rad on lines of size S) would reach tolerance/8 within M/2."""
    size = float(lines.size[0, 0].max())
    if size == 0.0:
        return longest
    cap = 2 * math.floor(tolerance / (8 * size * _PHASE_ROUNDING))
    return max(_MIN_SUB_BLOCK, min(longest, cap))


def _bend(motion: SymmetricMotion, t: float, tau: np.ndarray) -> np.ndarray:
    """ε(τ) = φ_p(t + τ) − φ_p(t) − φ_p'(t) τ [rad]: Ω_∞ ∫_0^τ [cos θ_p(t + u) − cos θ_p(t)] du,
    summed as Σ_j (−1)^j θ^{2j}/(2j)! τ g(2jγτ), g(x) = (1 − e^{−x})/x − 1."""
    gamma = motion.damping_rate
    x2 = float(motion.theta(t)) ** 2
    tau = np.asarray(tau, dtype=float)
    total = np.zeros_like(tau)
    coeff = 1.0
    for j in range(1, 200):
        coeff *= -x2 / ((2 * j - 1) * (2 * j))
        x = 2.0 * j * gamma * tau
        small = np.abs(x) < 1e-3
        with np.errstate(invalid="ignore", divide="ignore"):
            g = -np.expm1(-x) / x - 1.0  # ~1e-13 relative where |x| >= 1e-3
        if small.any():
            xs = x[small]  # g = Σ_{r>=1} (−x)^r/(r+1)!, to (1e-3)^6/7!
            g[small] = xs * (-1 / 2 + xs * (1 / 6 + xs * (-1 / 24 + xs * (1 / 120 - xs / 720))))
        total += coeff * tau * g
        if abs(coeff) < 0.5e-18 * x2:
            break
    return motion.phi_rate_final * total


class _Window(NamedTuple):
    """A sub-block's samples about its middle sample c."""

    mid: int  # c [samples]
    tc: float  # its time [s]
    half: float  # M/2 [samples]
    x: np.ndarray  # b/(M/2) of each sample, in [−1, 1)
    shift: float  # θ_c − θ_a [rad]
    theta_c: float  # θ_c = θ_p(c) [rad]
    delta: np.ndarray  # δ = θ_p − θ_c of each sample [rad]
    bend: np.ndarray  # ε of each sample [rad]


class _Sizes(NamedTuple):
    """Bounds of the terms (k, q) of a sub-block."""

    taylor: np.ndarray  # (K+1, K+1): c' = taylor @ c re-centres the orders at θ_c
    size_c: np.ndarray  # (K+1, Q+2): S'_{k,r} of the re-centred orders
    term: np.ndarray  # (K+1, Q+1): S'_kq |δ|^k/k! |ε|^q
    tail: float  # bound of the bend series beyond q = Q


def _window(motion: SymmetricMotion, fs: float, lines: BlockLines, start: int, count: int) -> _Window:
    gamma = motion.damping_rate
    mid = start + count // 2  # sample c: b = i − c in [−⌊M/2⌋, M − 1 − ⌊M/2⌋]
    tc = mid / fs
    half = count / 2.0
    x = (np.arange(start, start + count) - mid) / half  # in [−1, 1)
    tau = x * (half / fs)
    shift = lines.theta * math.expm1(-gamma * (tc - lines.mid))  # θ_c − θ_a
    theta_c = lines.theta + shift
    return _Window(mid, tc, half, x, shift, theta_c, theta_c * np.expm1(-gamma * tau), _bend(motion, tc, tau))


def _term_sizes(lines: BlockLines, w: _Window) -> _Sizes:
    k1 = lines.flat.shape[0]
    d_max = float(np.abs(w.delta).max())
    e_max = float(np.abs(w.bend).max())
    # Sizes of the re-centred orders: S'_{k,r} <= Σ_{j>=k} S_{j,r} |θ_c − θ_a|^{j−k}/(j−k)!
    size = lines.size.max(axis=2)  # (K+1, r): per sensor, the largest
    taylor = np.array([[w.shift ** (j - k) / math.factorial(j - k) if j >= k else 0.0 for j in range(k1)]
                       for k in range(k1)])
    size_c = np.abs(taylor) @ size
    dk = np.array([d_max**k / math.factorial(k) for k in range(k1)])
    eq = np.array([e_max**q / math.factorial(q) for q in range(_MAX_BEND + 2)])
    term = size_c[:, : _MAX_BEND + 1] * dk[:, None] * eq[None, : _MAX_BEND + 1]  # (k, q)
    tail = float(dk @ size_c[:, _MAX_BEND + 1]) * eq[_MAX_BEND + 1]  # |e^{iy} − Σ_{q<=Q} (iy)^q/q!| <= |y|^{Q+1}/(Q+1)!
    return _Sizes(taylor, size_c, term, tail)


def _line_frequencies(motion: SymmetricMotion, fs: float, lines: BlockLines, tc: float) -> np.ndarray:
    """ν of each line at sample c, n r_ψ + m (r_φ + ε'_c) [rad/sample]: summed in cycles in
    extended precision and rounded once."""
    psi_rate = motion.psi_rate / (2 * math.pi * fs)  # as DampedLines.phases
    phi_rate = motion.phi_rate_final / (2 * math.pi * fs)
    th2 = math.sin(0.5 * float(motion.theta(tc)))
    # Ω_p(c) − Ω_∞ (undamped: Ω_p is the constant phi_rate_final)
    excess_rate = -2.0 * motion.phi_rate_final * th2 * th2 / (2 * math.pi * fs) if motion.damping_rate > 0 else 0.0
    n_ld, m_ld = lines.n.astype(np.longdouble), lines.m.astype(np.longdouble)
    cyc = n_ld * np.longdouble(psi_rate) + m_ld * np.longdouble(phi_rate) + m_ld * np.longdouble(excess_rate)
    cyc -= np.round(cyc)
    return (cyc * _TWO_PI).astype(float)


def _weights(motion: SymmetricMotion, fs: float, w: _Window, corr: list[tuple[int, int]],
             strength_size: np.ndarray, tolerance: float) -> tuple[int, np.ndarray, bool]:
    """Chebyshev coefficients (T, D + 1) of the kept terms' weights w_kq = δ^k/k! ε^q in x, of
    the lowest degree D whose fit meets tolerance/8 (and whether one did; else D = 8)."""
    nodes = np.cos(np.pi * (np.arange(_MAX_DEGREE + 1) + 0.5) / (_MAX_DEGREE + 1))
    tn = nodes * (w.half / fs)
    dn, en = w.theta_c * np.expm1(-motion.damping_rate * tn), _bend(motion, w.tc, tn)
    full = np.linalg.solve(np.polynomial.chebyshev.chebvander(nodes, _MAX_DEGREE),
                           np.array([dn**k / math.factorial(k) * en**q for k, q in corr]).T).T
    wanted = np.array([w.delta**k / math.factorial(k) * w.bend**q for k, q in corr])  # (T, M)
    basis_full = np.polynomial.chebyshev.chebvander(w.x, _MAX_DEGREE)  # (M, D_max + 1)
    for degree in range(1, _MAX_DEGREE + 1):
        coef = full[:, : degree + 1]
        fit = float(np.abs(coef @ basis_full[:, : degree + 1].T - wanted).max(axis=1) @ strength_size)
        if fit <= tolerance / 8:
            return degree, coef, True
    return degree, coef, False


def _line_rotations(motion: SymmetricMotion, fs: float, lines: BlockLines, w: _Window) -> np.ndarray:
    """e^{iΦ_c} of each line, Φ_c = n ψ_p(c) + m φ_p(c)."""
    psi_rate = motion.psi_rate / (2 * math.pi * fs)
    phi_rate = motion.phi_rate_final / (2 * math.pi * fs)
    psi_c = wrapped_phase(np.array([w.mid]), psi_rate, offset=motion.psi0 / (2 * math.pi))[0] / (2 * math.pi)
    phi_c = (wrapped_phase(np.array([w.mid]), phi_rate, offset=motion.phi0 / (2 * math.pi))[0]
             + float(motion.phi_excess(np.array([w.tc]))[0])) / (2 * math.pi)
    cycles = lines.n * psi_c + lines.m * phi_c
    cycles -= np.round(cycles)
    return np.exp(2j * np.pi * cycles)


def _degree_strengths(lines: BlockLines, sizes: _Sizes, corr: list[tuple[int, int]], coef: np.ndarray,
                      degree: int, rot: np.ndarray, strength_size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The line strengths of each Chebyshev degree p, (D + 1, Q, S, L), and their sums' bounds
    (D + 1,), from the re-centred orders c'_k = Σ_{j>=k} c_j (θ_c − θ_a)^{j−k}/(j−k)!."""
    nq, ns, nl = lines.coefficients.shape[1:]
    orders = sorted({0} | {k for k, _ in corr})
    recentred = dict(zip(orders, (sizes.taylor[orders] @ lines.flat).reshape(len(orders), nq, ns, nl)))
    main = recentred[0] * rot
    per_degree = np.zeros((degree + 1, nq, ns, nl), complex)
    per_degree[0] = main
    bounds = np.zeros(degree + 1)
    bounds[0] = sizes.size_c[0, 0]
    if corr:
        im = 1j * lines.m
        terms = np.stack([recentred[k] * (im**q / math.factorial(q) * rot) for k, q in corr])
        per_degree += (coef.T @ terms.reshape(len(corr), -1)).reshape(per_degree.shape)
        bounds += np.abs(coef).T @ strength_size
    return per_degree, bounds


def _transforms(per_degree: np.ndarray, bounds: np.ndarray, basis: np.ndarray, nu: np.ndarray, count: int,
                tolerance: float, plans: dict) -> np.ndarray:
    """Σ_p T_p(x) × (the line sums of degree p), (Q, S, count): one packed type-1 FFT for degree
    0, one for degree 1, one for degrees 2 … D together."""
    degree = per_degree.shape[0] - 1
    nq, ns, nl = per_degree.shape[1:]
    # FFT error tolerance/2: half for degree 0, half shared by the others (a packed pair errs
    # by <= 2 eps S); degree 1, the largest of them, apart from degrees 2 … D at their looser eps
    share = tolerance / (8 * max(degree, 1))
    out = _packed_type1(per_degree[0].reshape(nq * ns, nl), nu, count, _eps(tolerance / 8, bounds[0]), plans)
    out = out.reshape(nq, ns, count)
    for low, high in ((1, min(degree, 1)), (2, degree)):
        if high < low:
            continue
        eps = min(_eps(share, s) for s in bounds[low: high + 1])
        more = _packed_type1(per_degree[low: high + 1].reshape(-1, nl), nu, count, eps, plans)
        more = more.reshape(high + 1 - low, nq, ns, count)
        for p in range(low, high + 1):
            out += more[p - low] * basis[:, p]
    return out


def synthesise(motion: SymmetricMotion, fs: float, lines: BlockLines, start: int, count: int,
               tolerance: float, plans: dict) -> np.ndarray:
    """Series values (Q, S, count) of samples start … start+count−1 of one block (module
    notes): within ``tolerance`` of the block's Taylor polynomial summed over its lines at the
    samples' phases; the sub-block is halved while a bound is not met.

    Parameters
    ----------
    motion : SymmetricMotion
        The (damped) motion [rad].
    fs : float
        Sample rate [Hz].
    lines : BlockLines
        The block's lines.
    start, count : int
        First sample index and number of samples of the sub-block [1].
    tolerance : float
        Error allowed per sample and sensor [m].
    plans : dict
        Non-uniform FFT plans, kept between calls (filled here).
    """
    w = _window(motion, fs, lines, start, count)
    sizes = _term_sizes(lines, w)
    # The phase of mode b carries ~|b| 2^-52 rad of rounding (the frequency's and FINUFFT's)
    rounding = float(np.sum(sizes.term)) * w.half * _PHASE_ROUNDING
    halvable = count >= 2 * _MIN_SUB_BLOCK
    if (sizes.tail > tolerance / 8 or rounding > tolerance / 8) and halvable:
        return _halves(motion, fs, lines, start, count, tolerance, plans)
    kept = list(zip(*np.nonzero(_keep(sizes.term, tolerance / 8))))  # the left-out terms: <= tolerance/8
    corr = [(int(k), int(q)) for k, q in kept if (k, q) != (0, 0)]
    strength_size = np.array([sizes.size_c[k, q] / math.factorial(q) for k, q in corr])  # Σ_l |c'_k| |m|^q/q!
    degree, coef = 0, np.zeros((0, 1))
    if corr:
        degree, coef, fits = _weights(motion, fs, w, corr, strength_size, tolerance)
        if not fits and halvable:
            return _halves(motion, fs, lines, start, count, tolerance, plans)
    basis = np.polynomial.chebyshev.chebvander(w.x, degree)
    rot = _line_rotations(motion, fs, lines, w)
    per_degree, bounds = _degree_strengths(lines, sizes, corr, coef, degree, rot, strength_size)
    nu = _line_frequencies(motion, fs, lines, w.tc)
    return _transforms(per_degree, bounds, basis, nu, count, tolerance, plans)


def _halves(motion: SymmetricMotion, fs: float, lines: BlockLines, start: int, count: int, tolerance: float,
            plans: dict) -> np.ndarray:
    """:func:`synthesise` of the two halves of a sub-block, joined."""
    first = count // 2
    return np.concatenate([synthesise(motion, fs, lines, start, first, tolerance, plans),
                           synthesise(motion, fs, lines, start + first, count - first, tolerance, plans)], axis=2)


def _packed_type1(strength: np.ndarray, nu: np.ndarray, count: int, eps: float, plans: dict) -> np.ndarray:
    """Re Σ_l strength[t, l] e^{i ν_l b} for b = −⌊count/2⌋ … (T, count), two rows per transform.

    Rows t and t' (pairs) go into one type-1 FFT of the points ±ν with strengths (c + i c')/2 and
    (c̄ + i c̄')/2: its values are Re(row t) + i Re(row t'), for half the FFTs. ``eps`` is rounded
    down to a power of ten, and the plans are kept in ``plans``."""
    rows = strength.shape[0]
    if rows % 2:
        strength = np.concatenate([strength, np.zeros((1, strength.shape[1]), complex)])
    n_lines = strength.shape[1]
    packed = np.empty((strength.shape[0] // 2, 2 * n_lines), complex)
    first, second = packed[:, :n_lines], packed[:, n_lines:]
    np.multiply(strength[1::2], 1j, out=first)
    np.subtract(strength[0::2], first, out=second)  # c − i c'
    first += strength[0::2]  # c + i c'
    np.conjugate(second, out=second)  # c̄ + i c̄'
    packed *= 0.5
    eps = 10.0 ** math.floor(math.log10(eps))  # a few plans, kept (the FFTW set-up is costly)
    key = (count, packed.shape[0], eps)
    plan = plans.get(key)
    if plan is None:
        if len(plans) >= _MAX_PLANS:
            plans.clear()
        # σ = 1.25, the cheaper grid, where FINUFFT's kernel reaches the tolerance (eps >= 1e-8)
        options = {"upsampfac": 1.25} if eps >= 1e-8 else {}
        plan = plans[key] = finufft.Plan(1, (count,), n_trans=packed.shape[0], eps=eps, isign=1, nthreads=1,
                                         fftw=_FFTW_FLAGS, **options)
    plan.setpts(np.concatenate([nu, -nu]))
    z = plan.execute(packed)
    out = np.empty((z.shape[0] * 2, count))
    out[0::2] = z.real
    out[1::2] = z.imag
    return out[:rows]


def _keep(term: np.ndarray, budget: float) -> np.ndarray:
    """Which terms to keep: the smallest are left out while their sizes add up to <= budget;
    the first, (0, 0), is always kept."""
    order = np.argsort(term, axis=None, kind="stable")
    left = np.cumsum(term.ravel()[order]) <= budget
    keep = np.ones(term.size, bool)
    keep[order[left]] = False
    keep[0] = True
    return keep.reshape(term.shape)


def _eps(budget: float, size: float) -> float:
    """Non-uniform FFT tolerance for a term whose strengths sum to ``size`` at most, given its
    share ``budget`` of the error [1]; between 1e-14 and 1e-2."""
    return 1e-2 if size == 0.0 else min(1e-2, max(1e-14, budget / size))
