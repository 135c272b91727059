"""Error budget of the MC measurement in the science band (paper Sec. V).

Each contribution is an ASD of the error of p̂ per housing axis [m/√Hz] over frequency, for
one scenario (shape realisation, sensor layout, spin axis) and a few environment figures
(:class:`BudgetInputs`):

- **sensor noise** through p̂ = S† z₀ (Eq. 25): the sensor ASD (white, or rising as 1/f
  below ``sensors.noise_knee_frequency``) times √((S†S†ᵀ)_ii);
- **attitude jitter** through Eq. 16–18: the zonal slope of every sensor
  (:func:`models.systematics.attitude_coupling`) through S†, times the attitude ASD (white,
  or rolling off above ``attitude_corner``); the paper's order of magnitude, 300 nm/rad of
  Eq. 18, is listed beside it; and what the Kalman filter's attitude stage
  (:mod:`estimators.attitude_stage`) leaves of it (:func:`attitude_after_stage`): the one zonal
  response it cannot learn, dz^k/d cos ξ^k equal at every sensor (the MC offset along the
  spin axis, whose tilt response is an MC shift), and the tilt's own noise at its
  Cramér–Rao bound through the zonal slope. That line is beside the total, not in it (the
  total is that of the estimators without the stage); :func:`attitude_limits` gives the
  attitude ASD that keeps the MC within 10% of the sensor floor with and without it;
- **angular rate** (spacecraft rotation or polhode decay) against the 0.6 µrad/s limit: an
  angle drifting at rate ω sweeps each sensor across the zonal harmonics, so harmonic l
  becomes a line at f_l = ω l / 2π of amplitude a_l = |A_l0| c_l0 |P_l(cos ξ)|, with
  |P_l(cos ξ)| ≈ √(2/(π l sin ξ)) away from the poles; the lines are Δf = ω/2π apart, so
  over a long record their power per unit frequency is a_l²/(2Δf) at l = 2πf/ω. Lines with
  l > l_max do not exist (the sensors average them out), so a rate under 2π f_low / l_max
  (0.6 µrad/s for l_max = 1000 and f_low = 0.1 mHz) puts nothing in the band. The shape's
  own A_l0 are used;
- **temperature gradient** along the spin axis: a gradient G across the TM changes its
  radius by α G R² cos θ (α the expansion coefficient), i.e. A_10 by α G R²/c_10 — which
  the sensors read exactly as a shift of p along the spin axis (z^k ∋ −A_10 c_10 cos ξ^k):
  an error α R² S_G along the spin axis for a gradient ASD S_G.

The total is their root-sum-square (independent sources), compared with the 10 pm/√Hz
science requirement and the 40 pm/√Hz optical-path budget of LISA (paper Sec. V.B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .noise import AttitudeJitter
from .noise_spectra import sensor_noise_psd
from .sensors import pseudo_inverse
from .systematics import (
    SCIENCE_BAND,
    SCIENCE_REQUIREMENT,
    angular_rate_limit,
    attitude_coupling,
    attitude_sensitivity_rss,
    scenario_tilt_bound,
)
from .testmass import TestMassShape
from .validation import non_negative

__all__ = ["OPTICAL_PATH_BUDGET", "BudgetInputs", "Contribution", "budget_requirements", "error_budget"]

OPTICAL_PATH_BUDGET = 40e-12  # m/√Hz, LISA's optical-path noise budget (paper Sec. V.B, ref. [2])


@dataclass(frozen=True)
class BudgetInputs:
    """Environment figures of the budget (SI units).

    Attributes
    ----------
    attitude_asd : float
        Attitude jitter per axis [rad/√Hz]; default the paper's bound, 30 µrad/√Hz.
    attitude_corner : float
        Its roll-off frequency; 0: white [Hz].
    angular_rate : float
        Spacecraft angular rate or polhode decay rate [rad/s]; default LISA's annual
        0.2 µrad/s (paper Sec. V.B).
    expansion_coefficient : float
        Thermal expansion of the TM [1/K]; default 1e-5/K, a metal (an assumption, not from
        the paper).
    gradient_asd : float
        Temperature-gradient fluctuation along the spin axis [K/m/√Hz]; default 1e-5 (an
        assumption).
    """

    attitude_asd: float = 30e-6
    attitude_corner: float = 0.0
    angular_rate: float = 0.2e-6
    expansion_coefficient: float = 1e-5
    gradient_asd: float = 1e-5

    def __post_init__(self) -> None:
        for name, unit in (("attitude_asd", "rad/√Hz"), ("attitude_corner", "Hz"), ("angular_rate", "rad/s"),
                           ("expansion_coefficient", "1/K"), ("gradient_asd", "K/m/√Hz")):
            non_negative(f"budget.{name}", getattr(self, name), unit)


@dataclass(frozen=True)
class Contribution:
    """One line of the budget.

    Attributes
    ----------
    name : str
        Short name of the contribution.
    description : str
        How it is computed.
    asd : ndarray, shape (n_freq, 3)
        ASD of the p̂ error per housing axis over the budget's frequencies [m/√Hz].
    """

    name: str
    description: str
    asd: np.ndarray

    def band_max(self) -> float:
        """Largest ASD over the axes and frequencies [m/√Hz]."""
        return float(np.max(self.asd)) if self.asd.size else 0.0


def error_budget(scenario, inputs: BudgetInputs | None = None, frequencies: np.ndarray | None = None, *,
                 after: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, list[Contribution]]:
    """The budget of ``scenario`` (a :class:`models.scenario.Scenario`: its shape
    realisation, layout, spin axis, sensor noise) over ``frequencies`` (default 40
    log-spaced points over the science band): the frequencies and the contributions,
    the total last. ``after``: :func:`attitude_after_stage` of the scenario, when the
    caller has it (it runs the plant's line table)."""
    from .plant import build_shape, sensor_direction

    inp = inputs or BudgetInputs()
    f = (np.logspace(math.log10(SCIENCE_BAND[0]), math.log10(SCIENCE_BAND[1]), 40)
         if frequencies is None else np.asarray(frequencies, dtype=float))
    shape = build_shape(scenario)
    s = sensor_direction(scenario)
    e = np.asarray(scenario.spin.axis, dtype=float)
    e = e / np.linalg.norm(e)
    tm, sn = scenario.testmass, scenario.sensors
    pinv = pseudo_inverse(s)
    gain = np.sqrt(np.sum(pinv**2, axis=1))  # (3,) per-axis noise gain of S†
    out: list[Contribution] = []
    sensor = np.sqrt(sensor_noise_psd(f, sn.noise_asd, sn.noise_knee_frequency, sn.sample_rate))
    out.append(Contribution("sensor noise", "sensor ASD through S† (Eq. 25)", sensor[:, None] * gain[None, :]))
    transfer = pinv @ attitude_coupling(shape, s, e)  # (3, 3) m/rad
    per_axis = np.sqrt(np.sum(transfer**2, axis=1))
    # the ASD of the plant's own jitter model (white, or its roll-off above the corner)
    jitter = AttitudeJitter(sn.sample_rate, inp.attitude_asd, corner_frequency=inp.attitude_corner,
                            rng=np.random.default_rng(0))
    att = np.sqrt(jitter.psd(f)[:, 0])
    out.append(Contribution("attitude jitter", "zonal slope of Eq. 16-17 through S†, this shape and layout",
                            att[:, None] * per_axis[None, :]))
    rss = attitude_sensitivity_rss(mc_offset_rms=tm.mc_offset_rms, shape_amplitude=tm.shape_amplitude,
                                   l_max=shape.l_max, spectral_index=tm.spectral_index)
    out.append(Contribution("attitude (Eq. 18 RSS)", "the paper's order of magnitude: RSS slope x attitude, "
                            "one sensor at the equator", np.repeat((att * rss)[:, None], 3, axis=1)))
    out.append(Contribution("angular rate", f"rate {inp.angular_rate:.3g} rad/s against the limit "
                            f"{angular_rate_limit(shape.l_max):.3g} rad/s: swept zonal harmonics through S†",
                            _swept_shape(shape, s, e, inp.angular_rate, f)[:, None] * gain[None, :]))
    thermal = inp.expansion_coefficient * tm.radius**2 * inp.gradient_asd
    out.append(Contribution("temperature gradient", "change of A_10 = α G R²/c_10, read as p along the spin axis",
                            np.full((f.size, 3), thermal) * np.abs(e)[None, :]))
    residual, tilt_noise = attitude_after_stage(scenario) if after is None else after
    after = np.sqrt((att[:, None] * np.sqrt(np.sum(residual**2, axis=1))[None, :]) ** 2 + tilt_noise[None, :] ** 2)
    out.append(Contribution(AFTER_STAGE, "what the attitude stage leaves: the MC offset along the spin axis "
                            "(its response an MC shift) and the tilt's noise at its bound", after))
    beside = ("attitude (Eq. 18 RSS)", AFTER_STAGE)
    total = np.sqrt(sum(c.asd**2 for c in out if c.name not in beside))
    out.append(Contribution("total", "root-sum-square of the above but the Eq. 18 line (the order-of-magnitude "
                            "form of the attitude line) and the line after the attitude stage", total))
    return f, out


AFTER_STAGE = "attitude after the stage"


def attitude_after_stage(scenario) -> tuple[np.ndarray, np.ndarray]:
    """What the attitude stage leaves of the attitude systematic: the MC transfer (3, 3)
    [m/rad] of the zonal response it cannot learn, and the MC error ASD (3,) [m/√Hz] of the
    tilt's noise at its Cramér–Rao bound through the full zonal transfer.

    The stage learns each sensor's zonal response d^k δθ^k from the cross-sensor residual
    by least squares of minimum norm; the combination the residual cannot see is
    d^k ∝ sin ξ^k (dz^k/d cos ξ^k equal at every sensor), which it leaves whole.
    """
    from .plant import build_shape, sensor_direction

    shape = build_shape(scenario)
    s = sensor_direction(scenario)
    e = np.asarray(scenario.spin.axis, dtype=float)
    e = e / np.linalg.norm(e)
    coupling = attitude_coupling(shape, s, e)  # (K, 3) = dz/dcos ξ^k · dcos ξ^k/dα
    dcos = np.stack([np.cross(np.eye(3)[j], s) @ e for j in range(3)], axis=1)
    slope = np.einsum("kj,kj->k", coupling, dcos) / np.maximum(np.einsum("kj,kj->k", dcos, dcos), 1e-300)
    sin_xi = np.sqrt(np.clip(1.0 - (s @ e) ** 2, 0.0, 1.0))
    d = -slope * sin_xi  # per unit latitude change
    u = sin_xi / np.linalg.norm(sin_xi)
    kept = -(u * (u @ d)) / np.maximum(sin_xi, 1e-12)  # back to dz/dcos ξ
    pinv = pseudo_inverse(s)
    residual = pinv @ (kept[:, None] * dcos)
    bound = scenario_tilt_bound(scenario)
    transfer = pinv @ coupling  # (3, 3) per housing rotation
    along = transfer @ bound.axes.T  # (3, 2) per rad along the tilt's principal axes
    noise = np.sqrt((along**2) @ bound.asd**2)
    return residual, noise


def attitude_limits(scenario, excess: float = 0.1, *,
                    after: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    """The attitude ASD (white, per axis) [rad/√Hz] that keeps the MC error within
    ``excess`` of the sensor floor on every axis, without the attitude stage and with it
    (its residual and the tilt's noise, :func:`attitude_after_stage`, or ``after`` when
    the caller has it); inf when nothing limits it."""
    from .plant import build_shape, sensor_direction

    s = sensor_direction(scenario)
    e = np.asarray(scenario.spin.axis, dtype=float)
    floor = scenario.sensors.noise_asd * np.sqrt(np.sum(pseudo_inverse(s) ** 2, axis=1))
    room = ((1.0 + excess) ** 2 - 1.0) * floor**2  # (3,) power the attitude may add
    full = pseudo_inverse(s) @ attitude_coupling(build_shape(scenario), s, e / np.linalg.norm(e))
    residual, noise = attitude_after_stage(scenario) if after is None else after

    def limit(transfer: np.ndarray, fixed: np.ndarray) -> float:
        gain = np.sqrt(np.sum(transfer**2, axis=1))
        left = room - fixed**2
        if np.any(left <= 0):
            return 0.0
        with np.errstate(divide="ignore"):
            return float(np.min(np.where(gain > 0, np.sqrt(left) / gain, np.inf)))

    return {"without_stage_rad_rthz": limit(full, np.zeros(3)), "with_stage_rad_rthz": limit(residual, noise)}


def _swept_shape(shape: TestMassShape, directions: np.ndarray, spin_axis: np.ndarray, rate: float,
                 f: np.ndarray) -> np.ndarray:
    """Per-sensor RMS ASD of the zonal harmonics swept at ``rate`` [rad/s] (module notes) [m/√Hz]."""
    if rate <= 0:
        return np.zeros_like(f)
    spacing = rate / (2 * math.pi)  # Hz between lines
    l = 2 * math.pi * f / rate  # the harmonic seen at each frequency
    l_int = np.rint(l).astype(int)
    ok = (l_int >= 1) & (l_int <= shape.l_max)
    a = np.abs(shape.alm[:, 0].real)
    c = np.sqrt((2 * np.arange(shape.l_max + 1) + 1) / (4 * np.pi))
    sin_xi = np.sqrt(np.clip(1.0 - (directions @ spin_axis) ** 2, 1e-6, 1.0))
    out = np.zeros_like(f)
    for i in np.flatnonzero(ok):
        li = l_int[i]
        amp = a[li] * c[li] * np.sqrt(2.0 / (math.pi * li * sin_xi))  # (K,)
        out[i] = float(np.sqrt(np.mean(amp**2) / (2 * spacing)))
    return out


def budget_requirements() -> dict[str, float]:
    """The lines the budget is held against [m/√Hz]."""
    return {"science requirement": SCIENCE_REQUIREMENT, "optical-path budget": OPTICAL_PATH_BUDGET}
