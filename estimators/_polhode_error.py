"""What the polhode template's learning error adds to p̂ (:mod:`estimators.polhode`, step 4),
as pure functions over one state record.

A line subtracted with the error δc puts 2 Re(δc e^{iΦ}) into the sensors, which p̂ sees as
2 Re(H(f) S†δc e^{iΦ}) (H the output filter at the line's frequency f). The variance of each
line's S†δc is learnt from its block phasors projected by S†, from the scatter of their means
over groups of ``GROUP`` blocks (the 1 s blocks alias the MC motion at f ± 1 Hz, 2 Hz … onto
f, so their phasors are correlated from block to block), scaled by the weight the template's
running mean or memory gives its blocks, by the shrunk coefficient's error over that variance
(:func:`~estimators._polhode_template.shrinkage_risk`) and by the predictive factor of a
learnt variance (:func:`predictive_factor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ._polhode_template import LineGrid, Template

__all__ = ["GROUP", "ErrorMoments", "initial_moments", "learn_moments", "line_covariances", "line_response",
           "predictive_factor", "weighted"]

_TWO_PI = 2.0 * math.pi
GROUP = 8  # blocks per group mean of the template-covariance estimate


@dataclass(frozen=True)
class ErrorMoments:
    """The learnt second moments of the lines' projected phasors and the weights in them."""

    qvar: np.ndarray  # (N+1, 2J_max+1, 3, 3) G Re E[q̄ q̄ᴴ] of the group means q̄ [m²]
    qsum: np.ndarray  # (N+1, 2J_max+1, 3) complex sum of the current group's phasors [m]
    qcount: int  # blocks in the current group [1]
    groups: int  # groups learnt [1]
    qweight2: float  # Σw² of the group moments in qvar, 0 for the white prior [1]
    weight2: float  # Σ g_b² of the template's learnt mean over its blocks [1]
    weight2_span: float  # the same for the span part of the lines (0, j) [1]


def initial_moments(template: Template, pinv: np.ndarray) -> ErrorMoments:
    """The white-noise prior: each block phasor's noise projected by S† (``pinv`` (3, K))."""
    qvar = np.einsum("ck,njk,dk->njcd", pinv, template.dvar, pinv)
    weight2 = 1.0 / float(np.max(template.count))
    return ErrorMoments(qvar=qvar, qsum=np.zeros(qvar.shape[:3], complex), qcount=0, groups=0, qweight2=0.0,
                        weight2=weight2, weight2_span=weight2)


def predictive_factor(weight2: float) -> float:
    """ν/(ν − 2) for a variance learnt as a weighted mean of complex-normal second moments of
    Σw² = ``weight2`` (ν = 2/Σw² real degrees of freedom): the predictive variance of an error
    over that estimate (its Student-t variance) [1]. Infinite for ν <= 2 (one group): held
    at 3 (ν = 3) there, which only the blocks between the first and the second group see."""
    return 1.0 / max(1.0 - float(weight2), 1.0 / 3.0)


def _learn_weights(moments: ErrorMoments, template: Template, grid: LineGrid) -> ErrorMoments:
    """The weights Σg² after one more block of the template's mean (and of its span part)."""
    g = 1.0 / min(float(np.max(template.count)), grid.memory_blocks)
    weight2 = (1.0 - g) ** 2 * moments.weight2 + g * g
    if template.span_count:
        gs = 1.0 / min(template.span_count, grid.memory_blocks)
        weight2_span = (1.0 - gs) ** 2 * moments.weight2_span + gs * gs
    else:
        weight2_span = weight2
    return replace(moments, weight2=weight2, weight2_span=weight2_span)


def learn_moments(moments: ErrorMoments, template: Template, grid: LineGrid, phasors: np.ndarray, good: np.ndarray,
                  j: int, pinv: np.ndarray) -> ErrorMoments:
    """The moments after one block (``template`` already learnt on it): its phasors (N+1,
    2j+1, K) projected by S† join the group mean; a group of ``GROUP`` blocks without missing
    samples updates the moments of the lines |j'| <= ``j``; a block with missing samples
    restarts the group."""
    moments = _learn_weights(moments, template, grid)
    if not good.all():
        return replace(moments, qsum=np.zeros_like(moments.qsum), qcount=0)
    qsum = moments.qsum.copy()
    qsum[:, grid.columns(j)] += np.einsum("ck,njk->njc", pinv, phasors)
    if moments.qcount + 1 < GROUP:
        return replace(moments, qsum=qsum, qcount=moments.qcount + 1)
    mean = qsum / GROUP
    moment = GROUP * np.einsum("njc,njd->njcd", mean, np.conj(mean)).real
    groups = moments.groups + 1
    gg = 1.0 / min(groups, grid.memory_blocks / GROUP)
    live = grid.mask & (np.abs(grid.j) <= j)
    qvar = np.where(live[..., None, None], (1.0 - gg) * moments.qvar + gg * moment, moments.qvar)
    return replace(moments, qvar=qvar, qsum=np.zeros_like(qsum), qcount=0, groups=groups,
                   qweight2=(1.0 - gg) ** 2 * moments.qweight2 + gg * gg)


def line_covariances(moments: ErrorMoments, grid: LineGrid, risk: np.ndarray, sidebands: int) -> np.ndarray:
    """Each subtracted line's (j ≠ 0, |j| <= ``sidebands``, learnable) covariance of the
    template error in p̂ before the output filter (N+1, 2J_max+1, 3, 3) [m²], weighted by its
    shrunk coefficients' error over their variance ``risk`` (N+1, 2J_max+1, K) (mean over
    the sensors, clipped at 0)."""
    risk = np.maximum(risk.mean(axis=2), 0.0)
    live = grid.mask & (np.abs(grid.j) <= sidebands) & (grid.j != 0)
    weight2 = np.full(moments.qvar.shape[0], moments.weight2)
    weight2[0] = moments.weight2_span
    return 2.0 * predictive_factor(moments.qweight2) * (weight2[:, None] * np.where(live, risk, 0.0))[..., None, None] \
        * moments.qvar


def line_response(cycles: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """|H(f)|² [1] of the FIR ``taps`` at every line of frequency ``cycles`` (per sample;
    aliased where fs folds it), shape of ``cycles``."""
    taps = np.asarray(taps, dtype=float)
    k = np.arange(taps.size)
    response = np.empty(cycles.shape)
    for row in range(response.shape[0]):
        h = np.exp(-1j * _TWO_PI * np.multiply.outer(cycles[row], k)) @ taps
        response[row] = np.abs(h) ** 2
    return response


def weighted(response: np.ndarray, per_line: np.ndarray) -> np.ndarray:
    """Σ over lines of |H|² times each line's (3, 3) covariance, symmetric to the bit [m²]."""
    c = np.einsum("nj,njcd->cd", response, per_line)
    return 0.5 * (c + c.T)
