"""Systematic errors from orientation variations (paper Sec. V.B, Eq. 15–18).

Once the spin and polhode harmonics are removed, what is left of sensor k is Eq. 15,
z^k = … − Σ_l A_l0 c_l0 P_l(cos ξ^k) P_l(cos θ_p), c_l0 = √((2l+1)/4π): variations of
the polar angle ξ^k (spacecraft attitude) or of θ_p (polhode decay) couple to the
spin-symmetric Y_l0 harmonics. Eq. 17 gives the slope at ξ = π/2, where the l = 1 (MC
offset) term is steepest:

    dz/dξ |_{ξ=π/2} = Σ_l A_l0 c_l0 l P_{l−1}(0)          (P_l'(0) = l P_{l−1}(0)),

the sign being that of z = −Σ_l A_l0 c_l0 P_l(cos ξ) in Eq. 15 (Eq. 16 drops the minus).

The paper's order-of-magnitude figure (Eq. 18, ~300 nm/rad) is the root-sum-square of the
terms for the rough model's amplitudes |A_l0| = 300 nm (l = 1), 30/l nm (l >= 2) summed
to l = 1000; :func:`attitude_sensitivity_rss` gives it, :func:`attitude_sensitivity`
the signed value for one shape realisation. Dividing the 10 pm/√Hz science requirement by
the slope bounds the attitude jitter in the science band (paper: 30 µrad/√Hz).

For a whole sensor layout, :func:`attitude_coupling` gives the same zonal (n = 0) slope for
every sensor and every housing rotation axis, dz^k/da_j with d(cos ξ^k)/da_j = (e_j × ŝ^k)·ê,
and :func:`attitude_mc_transfer` carries it through p̂ = S† z₀ (Eq. 25): the MC error per
radian of attitude, the in-band systematic of a jitter a(t) (its sidebands around the spin
harmonics are out of band when the jitter rolls off below the spin frequency).
:func:`attitude_mc_asd` turns an attitude ASD into the MC error ASD.

The same rotation also moves every sensor across the spinning shape, so the spin harmonics
n >= 1 carry it as well: :func:`tilt_bound` is the Cramér–Rao bound on the tilt of the spin
axis in the housing read from them, from the gradients of the plant's line table along the
housing axes (:class:`models.sensor_readout.SensorReadout`). A line of peak gradient G^k_a
[m/rad] modulated by a slow rotation a(t) brings, per sample, the Fisher information
½ Re(G^k_a G^k_b*)/σ² with σ² = a_n² f_s/2 for a white sensor noise of ASD a_n; summed over
the lines and sensors into I [m²/rad²], the rotation's error in the band of the modulation
(below the spin frequency) has a one-sided ASD of at least a_n/√λ(I) along each principal
axis. The rotation about the spin axis is the spin phase, which the data do not tell from
it: it is a nuisance taken out by the Schur complement, and the bound is for the two tilt
axes perpendicular to the spin axis. A static tilt is not in the bound: it changes the
lines, which an estimator that learns its template from the data takes as the shape.

The rate limit: the finest harmonic the sensors resolve, l_max ≈ 1000, has an angular size
2π/l_max ≈ 6 mrad; an angle drifting through it in 1/f_low = 1e4 s puts a signal at the
bottom of the band, so the spacecraft angular rate and the polhode decay rate must stay
below 2π f_low / l_max ≈ 0.6 µrad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import eval_legendre

from .testmass import TestMassShape

__all__ = [
    "legendre_at_zero",
    "attitude_sensitivity",
    "attitude_sensitivity_rss",
    "attitude_jitter_bound",
    "angular_rate_limit",
    "harmonic_angular_size",
    "annual_attitude_rate",
    "slope_from_surface",
    "attitude_coupling",
    "attitude_mc_transfer",
    "attitude_mc_asd",
    "TiltBound",
    "tilt_bound",
    "scenario_tilt_bound",
    "systematics_report",
    "SCIENCE_REQUIREMENT",
    "SCIENCE_BAND",
]

SCIENCE_REQUIREMENT = 10e-12  # m/√Hz, MC measurement in the science band (paper Sec. I)
SCIENCE_BAND = (1e-4, 1.0)  # Hz (paper Sec. I)


def legendre_at_zero(l_max: int) -> np.ndarray:
    """P_l(0) for l = 0 … l_max, by the stable ratio P_l(0) = −(l−1)/l · P_{l−2}(0) [1]."""
    p = np.zeros(l_max + 1)
    p[0] = 1.0
    for l in range(2, l_max + 1, 2):
        p[l] = -(l - 1) / l * p[l - 2]
    return p


def _slope_terms(a_l0: np.ndarray) -> np.ndarray:
    """The terms A_l0 c_l0 l P_{l−1}(0) of Eq. 17 for l = 0 … l_max [m/rad]."""
    l_max = a_l0.size - 1
    l = np.arange(l_max + 1)
    p0 = legendre_at_zero(max(l_max - 1, 0))
    p_lm1 = np.zeros(l_max + 1)
    p_lm1[1:] = p0[: l_max]
    return a_l0 * np.sqrt((2 * l + 1) / (4 * np.pi)) * l * p_lm1


def attitude_sensitivity(shape: TestMassShape) -> float:
    """Signed dz/dξ at ξ = π/2 of Eq. 17 for one shape realisation [m/rad]."""
    return float(np.sum(_slope_terms(shape.alm[:, 0].real)))


def attitude_sensitivity_rss(
    *, mc_offset_rms: float = 300e-9, shape_amplitude: float = 30e-9, l_max: int = 1000,
    spectral_index: float = 1.0
) -> float:
    """Root-sum-square of the Eq. 17 terms for the rough model's amplitudes (Eq. 18) [m/rad]."""
    l = np.arange(l_max + 1, dtype=float)
    a = np.zeros(l_max + 1)
    a[1] = mc_offset_rms
    a[2:] = shape_amplitude * l[2:] ** (-spectral_index)
    return float(np.sqrt(np.sum(_slope_terms(a) ** 2)))


def attitude_jitter_bound(sensitivity: float, requirement: float = SCIENCE_REQUIREMENT) -> float:
    """Largest attitude ASD whose effect stays under ``requirement`` [rad/√Hz]."""
    if sensitivity == 0:
        return math.inf
    return requirement / abs(sensitivity)


def harmonic_angular_size(l_max: int) -> float:
    """Angular size 2π/l of the finest resolved harmonic [rad]."""
    return 2.0 * math.pi / l_max


def angular_rate_limit(l_max: int = 1000, f_low: float = SCIENCE_BAND[0]) -> float:
    """Maximum angular (or polhode-decay) rate 2π f_low / l_max [rad/s] (Sec. V.B)."""
    return harmonic_angular_size(l_max) * f_low


def annual_attitude_rate() -> float:
    """LISA's attitude rate from its 60° inclination, (π/3)(2π)/(1 yr) [rad/s] (Sec. V.B)."""
    return (math.pi / 3.0) * (2.0 * math.pi) / (365.25 * 86400.0)


def slope_from_surface(shape: TestMassShape, *, step: float = 1e-6) -> float:
    """dz/dξ at ξ = π/2 by central difference of the spin-averaged surface (check of Eq. 17) [m/rad].

    z(ξ) = −Σ_l A_l0 c_l0 P_l(cos ξ): the part of the surface that spinning about I3 does
    not average out.
    """
    l = np.arange(shape.l_max + 1)
    a = shape.alm[:, 0].real.copy()
    a[0] = 0.0
    c = np.sqrt((2 * l + 1) / (4 * np.pi))

    def z(xi: float) -> float:
        return -float(np.sum(a * c * eval_legendre(l, math.cos(xi))))

    return (z(math.pi / 2 + step) - z(math.pi / 2 - step)) / (2 * step)


def _legendre_derivatives(l_max: int, x: np.ndarray) -> np.ndarray:
    """P_l'(x) for l = 0 … l_max, (l_max + 1, len(x)), by P'_{l+1} = P'_{l−1} + (2l+1) P_l
    (stable at x = ±1, where the quotient form divides by zero)."""
    x = np.asarray(x, dtype=float)
    p = np.zeros((l_max + 1,) + x.shape)
    dp = np.zeros_like(p)
    p[0] = 1.0
    if l_max >= 1:
        p[1] = x
        dp[1] = 1.0
    for l in range(1, l_max):
        p[l + 1] = ((2 * l + 1) * x * p[l] - l * p[l - 1]) / (l + 1)
        dp[l + 1] = dp[l - 1] + (2 * l + 1) * p[l]
    return dp


def attitude_coupling(shape: TestMassShape, sensor_direction: np.ndarray, spin_axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """dz^k/da_j [m/rad], (K, 3): the spin-averaged output of sensor k (Eq. 16, with the
    minus of Eq. 15) per small housing rotation a_j about housing axis j.

    ``sensor_direction`` (K, 3) [1] and ``spin_axis`` (3,) [1] are in the housing frame.
    """
    s = np.asarray(sensor_direction, dtype=float)
    e = np.asarray(spin_axis, dtype=float)
    e = e / np.linalg.norm(e)
    l = np.arange(shape.l_max + 1)
    a = shape.alm[:, 0].real.copy()
    a[0] = 0.0
    weights = a * np.sqrt((2 * l + 1) / (4 * np.pi))
    dz_dcos = -weights @ _legendre_derivatives(shape.l_max, s @ e)  # (K,)
    # Rotating the housing by a_j about e_j turns ŝ^k by a_j e_j × ŝ^k relative to the spin axis.
    dcos = np.stack([np.cross(np.eye(3)[j], s) @ e for j in range(3)], axis=1)  # (K, 3)
    return dz_dcos[:, None] * dcos


def attitude_mc_transfer(shape: TestMassShape, sensor_direction: np.ndarray, spin_axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """dp̂_i/da_j [m/rad], (3, 3): :func:`attitude_coupling` through p̂ = S† z₀ (Eq. 25)."""
    from .sensors import pseudo_inverse

    return pseudo_inverse(sensor_direction) @ attitude_coupling(shape, sensor_direction, spin_axis)


def attitude_mc_asd(transfer: np.ndarray, attitude_asd) -> np.ndarray:
    """MC error ASD per axis (3,) [m/√Hz] for independent attitude ASDs per axis [rad/√Hz]."""
    asd = np.broadcast_to(np.asarray(attitude_asd, dtype=float), (3,))
    return np.sqrt((np.asarray(transfer) ** 2) @ asd**2)


@dataclass(frozen=True)
class TiltBound:
    """The Cramér–Rao bound on the spin axis's tilt in the housing (:func:`tilt_bound`).

    Attributes
    ----------
    information : ndarray, shape (3, 3)
        Σ over the lines n >= 1 and sensors of ½ Re(G_a G_b*) [m²/rad²], housing axes a, b:
        the per-sample Fisher information of a rotation vector times σ².
    axes : ndarray, shape (2, 3)
        The principal tilt axes perpendicular to the spin axis, housing frame [1].
    asd : ndarray, shape (2,)
        The bound along them, one-sided [rad/√Hz], most informative axis first.
    spin_axis : ndarray, shape (3,)
        The spin axis, housing frame [1] (the rotation about it is not in the data).
    """

    information: np.ndarray
    axes: np.ndarray
    asd: np.ndarray
    spin_axis: np.ndarray


def tilt_bound(gradients: np.ndarray, frequencies: np.ndarray, spin_axis, noise_asd: float,
               sample_rate: float) -> TiltBound:
    """Cramér–Rao bound on a slow tilt of the spin axis read from the spin harmonics.

    Parameters
    ----------
    gradients : ndarray, shape (3, K, N+1, J)
        The line table's gradients along the housing axes (the attitude terms of
        :attr:`models.sensor_readout.SensorReadout.series`, rows 1–3): peak amplitudes per
        radian [m/rad] of line (n, j) on sensor k for n >= 1.
    frequencies : ndarray, shape (N+1, J)
        The lines' frequencies [Hz] (:meth:`models.spin_motion.SpinMotion.line_frequencies`);
        only the lines with |f| below ``sample_rate``/2 − 1 Hz count, as the estimators
        model no aliased line.
    spin_axis : array_like, shape (3,)
        The spin axis in the housing frame.
    noise_asd : float
        White sensor noise, one-sided [m/√Hz].
    sample_rate : float
        [Hz].
    """
    g = np.asarray(gradients)
    e = np.asarray(spin_axis, dtype=float)
    e = e / np.linalg.norm(e)
    use = (np.abs(np.asarray(frequencies)) < 0.5 * sample_rate - 1.0)
    use[0] = False  # n = 0: the zonal term and its polhode sidebands, the systematic itself
    flat = (g * use[None, None]).reshape(3, -1)
    info = 0.5 * np.real(flat @ flat.conj().T)
    # Housing → (two axes perpendicular to the spin axis, the spin axis); Schur complement on the last.
    basis = np.linalg.svd(np.eye(3) - np.outer(e, e))[0][:, :2].T
    full = np.vstack([basis, e])
    j = full @ info @ full.T
    perp = j[:2, :2] - np.outer(j[:2, 2], j[2, :2]) / j[2, 2]
    values, vectors = np.linalg.eigh(perp)
    order = np.argsort(values)[::-1]
    return TiltBound(information=info, axes=(vectors[:, order].T @ basis),
                     asd=noise_asd / np.sqrt(values[order]), spin_axis=e)


def scenario_tilt_bound(scenario) -> TiltBound:
    """:func:`tilt_bound` of a scenario's plant at its sensor noise (the simplified model's lines
    where the scenario asks for direct evaluation, which has no line table)."""
    from .plant import Plant  # local: plant imports much more

    if scenario.sensors.model == "direct":
        scenario = scenario.replace("sensors", model="simplified")
    plant = Plant(scenario, attitude_input=True)
    coeff = plant.readout.series.coefficients
    band = (coeff.shape[3] - 1) // 2
    n, j = np.arange(coeff.shape[2])[:, None], np.arange(-band, band + 1)[None, :]
    return tilt_bound(coeff[1:4], plant.motion.line_frequencies(n, j), scenario.spin.axis,
                      scenario.sensors.noise_asd, plant.sample_rate)


def systematics_report(scenario) -> dict[str, dict[str, object]]:
    """The Sec. V.B figures for a scenario: name -> {value, unit, description}."""
    from .plant import build_shape  # local: plant imports much more

    tm = scenario.testmass
    shape = build_shape(scenario)
    rss = attitude_sensitivity_rss(mc_offset_rms=tm.mc_offset_rms, shape_amplitude=tm.shape_amplitude,
                                   l_max=shape.l_max, spectral_index=tm.spectral_index)
    real = attitude_sensitivity(shape)
    tilt = scenario_tilt_bound(scenario)
    return {
        "attitude_sensitivity_rss": {
            "value": rss, "unit": "m/rad",
            "description": "dz/dξ at ξ=π/2, root-sum-square over l of Eq. 17 for the model amplitudes (paper Eq. 18: ~300 nm/rad)",
        },
        "attitude_sensitivity_realisation": {
            "value": real, "unit": "m/rad",
            "description": f"dz/dξ at ξ=π/2 of Eq. 17 for this shape (seed {tm.shape_seed})",
        },
        "attitude_jitter_bound_rss": {
            "value": attitude_jitter_bound(rss), "unit": "rad/√Hz",
            "description": "attitude ASD keeping the effect under 10 pm/√Hz, from the RSS slope (paper: 30 µrad/√Hz)",
        },
        "attitude_jitter_bound_realisation": {
            "value": attitude_jitter_bound(real), "unit": "rad/√Hz",
            "description": "the same bound from this shape's slope",
        },
        "tilt_bound_best_axis": {
            "value": float(tilt.asd[0]), "unit": "rad/√Hz",
            "description": "Cramér–Rao bound on the spin axis's tilt read from the spin harmonics, "
                           "its best-read axis (below the spin frequency; the rotation about the spin axis "
                           "is the spin phase)",
        },
        "tilt_bound_worst_axis": {
            "value": float(tilt.asd[1]), "unit": "rad/√Hz",
            "description": "the same bound on the other tilt axis",
        },
        "harmonic_angular_size": {
            "value": harmonic_angular_size(shape.l_max), "unit": "rad",
            "description": f"angular size 2π/l of the finest harmonic, l = {shape.l_max} (paper: ~6 mrad)",
        },
        "angular_rate_limit": {
            "value": angular_rate_limit(shape.l_max), "unit": "rad/s",
            "description": "max spacecraft angular rate / polhode decay rate for signals above 0.1 mHz (paper: 0.6 µrad/s)",
        },
        "annual_attitude_rate": {
            "value": annual_attitude_rate(), "unit": "rad/s",
            "description": "LISA's rate from its 60° inclination (paper: ~0.2 µrad/s, below the limit)",
        },
    }
