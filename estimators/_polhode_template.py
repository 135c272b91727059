"""The template of lines n f_s + j f_p of the polhode stage (:mod:`estimators.polhode`, steps
3–4), as pure functions over small state records.

:class:`LineGrid` is the fixed geometry (the lines, which of them are learnable, the block's
constant-and-slope projection); :class:`Template` the learnt coefficients c_nj^k with their
noise; :class:`SpanFilter` the high-pass of S†r that gives the lines (0, j) in the span of S.
Shapes: lines (N+1, 2J_max+1) for n = 0 … N, j = −J_max … J_max; K sensors; M samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.signal

from ._polhode_search import PolhodeSearch, aliased_harmonics, distinct_lines, spin_harmonics
from ._polhode_track import PhaseMeasurement, PhaseReference, RotationBasis, rotation_projection, solve_normal

__all__ = ["LineGrid", "SpanFilter", "Template", "demodulate", "exponentials", "grow", "initial_template",
           "learn_template", "line_grid", "projection_gain", "rotated_phasors", "shrinkage_factors", "shrinkage_risk",
           "span_filter", "span_phasors", "template_risk", "template_values"]

_TWO_PI = 2.0 * math.pi
_HIGHPASS_ORDER = 4  # Butterworth high-pass of S†r for the lines (0, j) (module notes, step 3)
_HIGHPASS_FRACTION = 0.5  # its corner over f_p
_HIGHPASS_SETTLE = 3  # blocks after a (re)start before it is used
_GROW_EVERY = 8  # blocks between two tests of the template's width


@dataclass(frozen=True)
class LineGrid:
    """The lines (n, j) of the template and the block's projection."""

    n_main: int  # harmonics up to fs, the aliased ones above Nyquist fitted where they land [1]
    n_side: int  # harmonics below Nyquist, those with sidebands [1]
    j_max: int  # largest |j| [1]
    tau: np.ndarray  # (M,) samples about the block centre
    basis: np.ndarray  # (M, 2) orthonormal constant and slope
    n: np.ndarray  # (N+1, 2J_max+1) n of each line, float
    j: np.ndarray  # (N+1, 2J_max+1) j of each line, float
    cycles: np.ndarray  # (N+1, 2J_max+1) frequency of each line [cycles per sample]
    gain: np.ndarray  # (N+1, 2J_max+1) what the projection leaves of each line [1]
    mask: np.ndarray  # (N+1, 2J_max+1) the learnable lines
    memory_blocks: float  # blocks of the template's memory [1]

    def columns(self, j: int) -> slice:
        """The columns of |j'| <= ``j``."""
        return slice(self.j_max - j, self.j_max + j + 1)


def projection_gain(cycles: np.ndarray, tau: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """1 − ‖Qᵀu‖²/M for u = e^{2πiντ} at ν = ``cycles`` per sample: what of a line the
    block's constant-and-slope projection Q leaves [1]."""
    u = np.exp(1j * _TWO_PI * np.multiply.outer(cycles, tau))  # (..., M)
    proj = u @ basis  # (..., 2)
    return 1.0 - np.sum(np.abs(proj) ** 2, axis=-1) / tau.size


def line_grid(ref: PhaseReference, acquisition_samples: int, *, block_duration: float, max_sidebands: int,
              max_loss: float, memory: float) -> LineGrid:
    """The lines (n, j) on a grid n = 0 … n_main, j = −J_max … J_max and the learnable ones:
    distinct over the acquisition (or the block), one of each conjugate pair, sidebands
    only below Nyquist, and no more than ``max_loss`` of them taken by the block projection."""
    fs, m = ref.sample_rate, ref.block_samples
    n_main = aliased_harmonics(ref.spin_frequency, fs, block_duration)
    n_side = spin_harmonics(ref.spin_frequency, fs, block_duration)
    jm = int(max_sidebands)
    tau = np.arange(m) - 0.5 * (m - 1)
    basis, _ = np.linalg.qr(np.column_stack([np.ones(m), tau]))
    n_grid, j_grid = np.meshgrid(np.arange(n_main + 1), np.arange(-jm, jm + 1), indexing="ij")
    grid = np.column_stack([n_grid.ravel(), j_grid.ravel()])
    side_ok = (grid[:, 1] == 0) | (grid[:, 0] <= n_side)
    half = (grid[:, 0] > 0) | (grid[:, 1] > 0)
    kept = distinct_lines(grid[side_ok & half], ref.spin_frequency, ref.polhode_frequency, fs,
                          max(acquisition_samples / fs, block_duration))
    mask = np.zeros(n_grid.shape, bool)
    mask[kept[:, 0], kept[:, 1] + jm] = True
    cycles = n_grid * ref.rate_s + j_grid * ref.rate_p
    gain = projection_gain(cycles, tau, basis)
    mask &= gain >= 1.0 - max_loss
    return LineGrid(n_main=n_main, n_side=n_side, j_max=jm, tau=tau, basis=basis, n=n_grid.astype(float),
                    j=j_grid.astype(float), cycles=cycles, gain=gain, mask=mask,
                    memory_blocks=max(1.0, memory / block_duration))


@dataclass(frozen=True)
class Template:
    """The learnt lines and their noise."""

    coef: np.ndarray  # (N+1, 2J_max+1, K) complex c_nj^k [m], z ∋ 2 Re(c e^{i(nφ_s + jφ_p)})
    sigma2: np.ndarray  # (K,) per-sample noise variance of the residual [m²]
    dvar: np.ndarray  # (N+1, 2J_max+1, K) noise of each line's block phasor [m²]
    count: np.ndarray  # (K,) blocks learnt, the acquisition's prior weight among them [1]
    sidebands: int  # J, the |j| subtracted so far [1]
    span_count: float = 0.0  # blocks in the mean of the span part of the lines (0, j) [1]


def initial_template(search: PolhodeSearch, grid: LineGrid, acquisition_samples: int,
                     block_samples: int) -> Template:
    """The acquisition's lines and noise, weighted as its blocks; each block phasor's noise
    white at first (then learnt from the phasors' scatter: the MC motion at 1–10 Hz,
    coloured noise, the anti-alias roll-off among it)."""
    jm, m = grid.j_max, block_samples
    k = search.coefficients.shape[1]
    coef = np.zeros((grid.n_main + 1, 2 * jm + 1, k), complex)
    for (n, j), c in zip(search.lines, search.coefficients, strict=True):
        if n <= grid.n_main and abs(j) <= jm and grid.mask[n, j + jm]:
            coef[n, j + jm] = c
    sidebands = int(min(jm, np.max(np.abs(search.lines[:, 1])))) if search.lines.size else 1
    sigma2 = np.where(np.isfinite(search.noise_variance), search.noise_variance, np.nanmax(search.noise_variance))
    count = np.full(k, max(1.0, acquisition_samples / m))
    dvar = (sigma2 / m)[None, None, :] / np.maximum(grid.gain, 1e-3)[..., None]
    return Template(coef=coef, sigma2=sigma2, dvar=dvar, count=count, sidebands=sidebands)


def _powers(phase: float, step: float, tau: np.ndarray, count: int) -> np.ndarray:
    """e^{ik(phase + step·τ)} for k = 0 … count, shape (count + 1, len(τ)), by doubling."""
    e = np.empty((count + 1, tau.size), complex)
    e[0] = 1.0
    if count:
        e[1] = np.exp(1j * (phase + step * tau))
    k = 2
    while k <= count:
        take = min(k - 1, count - k + 1)
        np.multiply(e[1 : 1 + take], e[k - 1], out=e[k : k + take])
        k += take
    return e


def exponentials(grid: LineGrid, phases: tuple[float, float, float, float], tau: np.ndarray, j: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """e^{inφ_s} (N+1, M) and e^{ij'φ_p} for j' = −j … j (2j+1, M) over ``tau`` at the
    block's ``phases`` (c_s, d_s, c_p, d_p)."""
    c_s, d_s, c_p, d_p = phases
    e_p = _powers(c_p, d_p, tau, j)
    return _powers(c_s, d_s, tau, grid.n_main), np.concatenate([np.conj(e_p[:0:-1]), e_p])


def template_values(grid: LineGrid, coef: np.ndarray, e_s: np.ndarray, e_p: np.ndarray, j: int,
                    sidebands_only: bool) -> np.ndarray:
    """The template (M, K) [m] of ``coef`` (N+1, 2J_max+1, K) over |j'| <= j: 2 Re Σ c e^{iΦ};
    ``sidebands_only``: the lines j' ≠ 0 alone."""
    jm = grid.j_max
    n_side = grid.n_side + 1
    k = coef.shape[2]
    part = coef[:n_side, jm - j : jm + j + 1] * grid.mask[:n_side, jm - j : jm + j + 1, None]
    if sidebands_only:
        part = part.copy()
        part[:, j] = 0.0
    f = (part.transpose(0, 2, 1).reshape(n_side * k, 2 * j + 1) @ e_p).reshape(n_side, k, -1)
    out = np.einsum("nt,nkt->tk", e_s[:n_side], f)
    if not sidebands_only and grid.n_main >= n_side:  # the aliased harmonics (j = 0)
        main = coef[n_side:, jm] * grid.mask[n_side:, jm, None]
        out += (e_s[n_side:].T @ main)
    return 2.0 * out.real


def demodulate(grid: LineGrid, resid: np.ndarray, e_s: np.ndarray, e_p: np.ndarray, j: int,
               good: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The residual phasors (N+1, 2j+1, K) [m] of the block (``resid`` (M, K) after its
    projection) at every learnable line, the projection's loss divided out (0 elsewhere and
    for the sensors not ``good``), and the lines measured (N+1, 2j+1)."""
    m, k = resid.shape
    n_side = grid.n_side + 1
    demod = np.zeros((grid.n_main + 1, 2 * j + 1, k), complex)
    a = np.conj(e_s[:n_side])[:, None, :] * resid.T[None, :, :]  # (n, K, M)
    demod[:n_side] = (a.reshape(n_side * k, m) @ np.conj(e_p).T).reshape(n_side, k, 2 * j + 1) \
        .transpose(0, 2, 1)
    demod[n_side:, j] = np.conj(e_s[n_side:]) @ resid
    gain = grid.gain[:, grid.columns(j)]
    mask = grid.mask[:, grid.columns(j)] & (gain > 0)
    demod = np.where(mask[..., None], demod / (m * np.where(mask, gain, 1.0))[..., None], 0.0)
    demod[:, :, ~good] = 0.0
    return demod, mask


def rotated_phasors(phasors: np.ndarray, mask: np.ndarray, coef: np.ndarray, rotation: np.ndarray,
                    span_part: np.ndarray | None, span: np.ndarray) -> np.ndarray:
    """The block's phasors (N+1, 2j+1, K) at the updated phases: the common rotation
    i(n Δδ_s + j Δδ_p) c of the lines ``coef`` taken off (``rotation`` (N+1, 2j+1) [rad]), and
    the lines (0, j) given their span of S (``span`` = S S†) from the high-passed S†r
    (``span_part`` (2j+1, K), None while the high-pass settles)."""
    if span_part is not None:
        phasors = phasors.copy()
        phasors[0] = np.where(mask[0][:, None], phasors[0] + span_part - phasors[0] @ span.T, phasors[0])
    return phasors - np.where(mask[..., None], 1j * rotation[..., None] * coef, 0.0)


def _learnt_variance(template: Template, grid: LineGrid) -> np.ndarray:
    """Variance of each learnt coefficient (N+1, 2J_max+1, K) [m²]: a block phasor's,
    averaged over its memory."""
    return template.dvar / np.minimum(template.count, grid.memory_blocks)[None, None, :]


def shrinkage_factors(template: Template, grid: LineGrid) -> np.ndarray:
    """max(0, 1 − var ĉ/|ĉ|²) (N+1, 2J_max+1, K) [1], by which each coefficient is subtracted:
    a line that stands above its noise is taken out whole, one that does not (fading with a
    decaying polhode, or never there) is not, and its learning noise — the MC motion near DC
    among it — is not added to the data; in between the factor moves smoothly."""
    power = np.abs(template.coef) ** 2
    return np.clip(1.0 - _learnt_variance(template, grid) / np.maximum(power, 1e-300), 0.0, 1.0)


def shrinkage_risk(ratio: np.ndarray) -> np.ndarray:
    """Stein's unbiased estimate of E|k·ĉ − c|² / v [1] for the positive-part shrinkage
    k = max(0, 1 − v/|ĉ|²) of a complex normal ĉ about c of variance v = E|ĉ − c|², from
    ``ratio`` = |ĉ|²/v: 1 + 1/ratio where ĉ is kept (ratio > 1), ratio − 1 where it is
    dropped. Two real dimensions, so the shrinkage's divergence term vanishes where it
    keeps ĉ. Unbiased, so negative for some draws: average before clipping."""
    ratio = np.asarray(ratio, dtype=float)
    return np.where(ratio > 1.0, 1.0 + 1.0 / np.maximum(ratio, 1.0), ratio - 1.0)


def template_risk(template: Template, grid: LineGrid) -> np.ndarray:
    """The error of each shrunk coefficient keep·ĉ over var ĉ (N+1, 2J_max+1, K) [1]
    (:func:`shrinkage_risk`; its mean over the sensors is clipped at 0 where used). keep ×
    var ĉ is its limit for a strong line only."""
    var = _learnt_variance(template, grid)
    return shrinkage_risk(np.abs(template.coef) ** 2 / np.maximum(var, 1e-300))


def learn_template(template: Template, grid: LineGrid, phasors: np.ndarray, resid: np.ndarray, mask: np.ndarray,
                   good: np.ndarray, rotation: tuple[RotationBasis, PhaseMeasurement] | None, span: np.ndarray,
                   span_learnt: bool) -> Template:
    """The template after one block: noise and coefficients learnt with gain
    1/min(blocks, memory) (a running mean, then an exponential memory).

    ``phasors`` (N+1, 2j+1, K) are the block's, at the updated phases; ``resid`` (M, K) the
    projected residual; ``rotation`` the basis of the common rotation and the block's phase
    measurement (None without one): the rotation stays with the phases,
    so learning cannot feed on tracking errors. With ``span_learnt`` the span part (``span``
    = S S†) of the lines (0, j) has a running mean of its own from its first block on.
    """
    j = template.sidebands
    cols = grid.columns(j)
    dof = resid.shape[0] - grid.basis.shape[1]
    gain_k = 1.0 / np.minimum(template.count + 1.0, grid.memory_blocks)
    var = np.einsum("ij,ij->j", resid, resid) / dof
    sigma2 = np.where(good, (1.0 - gain_k) * template.sigma2 + gain_k * var, template.sigma2)
    dvar = template.dvar.copy()
    old = template.dvar[:, cols]
    learnt = mask[..., None] & good[None, None, :]
    dvar[:, cols] = np.where(learnt, (1.0 - gain_k) * old + gain_k * np.abs(phasors) ** 2, old)
    step = phasors * gain_k[None, None, :]
    if rotation is not None:
        basis, measurement = rotation
        alpha = solve_normal(measurement, rotation_projection(basis, step))
        step = step - (alpha[0] * basis.spin + alpha[1] * basis.polhode)
    step[:, :, ~good] = 0.0
    coef = template.coef.copy()
    coef[:, cols] += np.where(mask[..., None], step, 0.0)
    span_count = template.span_count
    if span_learnt:
        span_count += 1.0
        extra = 1.0 / min(span_count, grid.memory_blocks) - gain_k
        span_step = (phasors[0] @ span.T) * extra[None, :]
        coef[0, cols] += np.where(mask[0][:, None], span_step, 0.0)
    count = np.where(good, template.count + 1.0, template.count)
    return replace(template, coef=coef, sigma2=sigma2, dvar=dvar, count=count, span_count=span_count)


def grow(template: Template, grid: LineGrid, blocks: int) -> Template:
    """The template widened by two sidebands (every ``_GROW_EVERY`` blocks, up to J_max) while
    its outermost ones stand above their noise."""
    j = template.sidebands
    if j >= grid.j_max or blocks % _GROW_EVERY:
        return template
    jm = grid.j_max
    edge = template.coef[:, [jm - j, jm + j]]
    live = grid.mask[:, [jm - j, jm + j]]
    if not live.any():
        return template
    var = template.dvar[:, [jm - j, jm + j]] / np.minimum(template.count, grid.memory_blocks)[None, None, :]
    snr2 = np.where(live[..., None], np.abs(edge) ** 2 / var, 0.0)
    terms = live.sum() * edge.shape[2]
    if snr2.sum() > terms + 5.0 * math.sqrt(terms):
        return replace(template, sidebands=min(jm, j + 2))
    return template


@dataclass(frozen=True)
class SpanFilter:
    """The Butterworth high-pass of S†r at ``_HIGHPASS_FRACTION`` f_p, continuous across blocks."""

    sos: np.ndarray  # second-order sections
    gain: np.ndarray  # (2J_max+1,) complex response at j f_p, H(−f) = H(f)*
    state: np.ndarray | None = None  # (sections, 2, 3), None before the first block or after a gap
    blocks: int = 0  # complete blocks since the (re)start


def span_filter(polhode_frequency: float, sample_rate: float, j_max: int) -> SpanFilter:
    """The high-pass of the lines (0, j) and its response at each j f_p."""
    sos = scipy.signal.butter(_HIGHPASS_ORDER, _HIGHPASS_FRACTION * polhode_frequency, "highpass", fs=sample_rate,
                              output="sos")
    j_all = np.arange(-j_max, j_max + 1)
    _, h = scipy.signal.sosfreqz(sos, worN=np.abs(j_all) * polhode_frequency, fs=sample_rate)
    return SpanFilter(sos=sos, gain=np.where(j_all > 0, h, np.where(j_all < 0, np.conj(h), 1.0)))


def span_phasors(filt: SpanFilter, resid: np.ndarray, pinv: np.ndarray, direction: np.ndarray, e_p: np.ndarray,
                 j: int, good: np.ndarray) -> tuple[np.ndarray | None, SpanFilter]:
    """Phasors (2j+1, K) [m] of the lines (0, j') in the span of S: S†r (r the residual
    before the block's constant-and-slope projection) high-passed across blocks,
    demodulated over the block, its gain divided out, mapped back by S; and the filter after
    the block. None while the filter settles (after a block with missing samples).

    The block projection takes the MC motion below ~1 Hz out of every line's phasor, but not
    evenly: its share at f − 1 Hz, f − 2 Hz … is the same in every 1 s block, so the mean
    over blocks learns the MC motion there as a line at f. The high-pass takes the motion
    below f_p out without it.
    """
    if not good.all():
        return None, replace(filt, state=None, blocks=0)
    y = resid @ pinv.T  # (M, 3)
    state = np.zeros((filt.sos.shape[0], 2, 3)) if filt.state is None else filt.state
    y, state = scipy.signal.sosfilt(filt.sos, y, axis=0, zi=state)
    filt = replace(filt, state=state, blocks=filt.blocks + 1)
    if filt.blocks <= _HIGHPASS_SETTLE:
        return None, filt
    jm = (filt.gain.size - 1) // 2
    q = (np.conj(e_p) @ y) / (y.shape[0] * filt.gain[jm - j : jm + j + 1, None])  # (2j+1, 3)
    return q @ direction.T, filt
