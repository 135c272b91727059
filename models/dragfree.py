"""Drag-free controller design with python-control (loop shaping, per axis).

Plant per axis (:func:`models.spacecraft.linear_plant`): thrust → p,
G(s) = −1/(M (s² + ω_s²)). The measurement is the estimator's p̂ at the control rate,
late by ``delay`` (the Kalman filter's output filter and block latency, or half a batch of
the batch estimator); in the discrete loop a delay of m + α control periods is z^−m times
the linear interpolation (1 − α) + α z^−1.

Controller (continuous design, then ``c2d`` Tustin at the control rate), ``shape="pid"``
(the default)::

    C(s) = −M·k · (s + ω_a)(s + ω_b) / (s · (1 + s/ω_f))

a PID: integral action (the constant solar pressure, and gain in the science band), two
real zeros at ω_a = ω_c/7 and ω_b = ω_c/4 and above them a differentiator up to its filter
at ω_f = 0.9·π/dt (0.9 of the Nyquist frequency); k sets |L| = 1 at the crossover ω_c in
the discrete loop with its delay. Over the crossover region the loop falls at −20 dB/decade
with its phase near −90° less the zeros' remaining lag and the delay's, flat over a decade:
a mass off by ×0.5…×1.5 (loop gain ×2…×0.67) moves the crossover along that flat phase
instead of off the top of a narrow lead, and the gain falls by 6 dB before the delay turns
the phase through −180°. The lower zero sets the slowest closed-loop mode (a time constant
of about 7/ω_c: 11 s at 0.1 Hz, 37 s at 0.03 Hz), the tail of the start against the solar
pressure. ``shape="lead"`` is the narrower form it replaces, kept for comparison::

    C(s) = −M·k · (1 + s/ω_z)/(1 + s/ω_p) · (1 + ω_i/s) · 1/(1 + s/ω_r)

a lead centred on the crossover ω_c (ω_z = ω_c/√α, ω_p = ω_c·√α, α = ``lead_ratio``,
maximum phase asin((α−1)/(α+1))), an integrator at ω_i = ω_c/10 and a roll-off at
ω_r = 10·ω_c, k setting |C·G(iω_c)| = 1 in continuous time. In both forms the −M makes
the loop gain L = C·G positive for negative feedback u = −C p̂.

:func:`design` returns the continuous and discrete controllers, and the gain and phase
margins from ``control.stability_margins`` of the discrete loop with the delay, for the
nominal mass and for the mass off by the factors in ``mass_factors`` (±50%: the
controller's M is wrong by that much).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controller import DiscreteController
from .spacecraft import SpacecraftParameters, linear_plant
from .validation import fail, non_negative, positive

__all__ = ["SHAPES", "DragFreeDesign", "bumpless_start", "design", "loop_transfer", "margins"]


@dataclass
class DragFreeDesign:
    """A designed drag-free loop.

    Attributes
    ----------
    controller : control.TransferFunction
        The continuous controller.
    discrete : control.TransferFunction
        Its discrete equivalent at ``dt``.
    dt : float
        Control period [s].
    delay : float
        Measurement delay designed for [s].
    crossover : float
        Crossover frequency [Hz].
    margins : dict
        Per mass case (nominal, off-nominal): gain margin [dB], phase margin [deg], their
        frequencies [Hz] and whether the loop is stable.
    shape : str
        The controller's form (:data:`SHAPES`).
    """

    controller: object
    discrete: object
    dt: float
    delay: float
    crossover: float
    margins: dict[str, dict[str, float | bool]]
    shape: str = "pid"

    def to_controller(self) -> DiscreteController:
        """The 3-axis discrete controller (the same SISO law on each axis), input p̂ [m],
        output thrust [N], with its bumpless start (:func:`bumpless_start`): a
        ``DiscreteController`` for the library and the controller FMU."""
        import control
        import scipy.linalg

        siso = control.ss(self.discrete)
        a, b, c, d, x0 = (scipy.linalg.block_diag(*[m] * 3) for m in
                          (siso.A, siso.B, siso.C, siso.D, bumpless_start(siso.A, siso.B)))
        # u = −C(z) p̂: the sign of negative feedback is in the controller's output.
        return DiscreteController(a, b, -c, -d, self.dt, x0)


def bumpless_start(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """X such that x = X u is the state of x_{k+1} = A x_k + B u_k held at a constant u with
    its modes at z = 1 (the integral action) empty: (I − A) x = (B u less its share in those
    modes), x with no share in them. Shape that of ``b``."""
    n = a.shape[0]
    eig, left = np.linalg.eig(a.T)
    at_one = np.abs(eig - 1.0) < 1e-9
    w = left[:, at_one].T.real  # left eigenvectors of the integral modes, (k, n)
    if w.size:
        _, right = np.linalg.eig(a)
        v = right[:, np.abs(np.linalg.eigvals(a) - 1.0) < 1e-9].real  # (n, k)
        b = b - v @ np.linalg.solve(w @ v, w @ b)  # B less its integral-mode share
    lhs = np.vstack([np.eye(n) - a, w]) if w.size else np.eye(n) - a
    rhs = np.vstack([b, np.zeros((w.shape[0], b.shape[1]))]) if w.size else b
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def loop_transfer(controller_d, plant, dt: float, delay: float):
    """The discrete loop gain L(z) = C(z) · G(z) · D(z) the margins are taken of.

    Parameters
    ----------
    controller_d : control.TransferFunction
        The discrete controller C(z) at ``dt`` (:attr:`DragFreeDesign.discrete`).
    plant : control.TransferFunction
        The continuous plant G(s) (:func:`models.spacecraft.linear_plant`), made discrete
        here with a zero-order hold.
    dt : float
        Control period [s].
    delay : float
        Measurement delay [s]: D(z) = z^−m ((1 − α) + α z^−1) for ``delay = (m + α) dt``.

    Returns
    -------
    control.TransferFunction
        L(z), discrete at ``dt``.
    """
    import control

    plant_d = control.c2d(plant, dt, method="zoh")
    # A delay of (m + α) periods: z^−m times the linear interpolation (1 − α) + α z^−1.
    steps = int(math.floor(delay / dt + 1e-9))
    frac = delay / dt - steps
    if frac < 1e-9:
        delay_tf = control.tf([1.0], [1.0] + [0.0] * steps, dt)
    else:
        delay_tf = control.tf([1.0 - frac, frac], [1.0] + [0.0] * (steps + 1), dt)
    return controller_d * plant_d * delay_tf


def margins(loop) -> dict[str, float | bool]:
    """Gain margin [dB] (the smaller of the upper and lower ones), phase margin [deg] and
    crossover frequencies [Hz] of a discrete loop, and whether its closed loop is stable."""
    import warnings

    import control

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # its 'poly'→'frd' fallback notice
        gms, pms, _, wpcs, wgcs, _ = control.stability_margins(loop, returnall=True)
    closed = control.feedback(loop, 1)
    stable = bool(np.all(np.abs(control.poles(closed)) < 1.0))
    # A conditionally stable loop (double integrator, integral action) has a lower gain
    # margin as well as an upper one: the smallest factor away from 1, in dB, counts.
    gms = [g for g in np.atleast_1d(gms) if math.isfinite(g) and g > 0]
    if gms:
        i = int(np.argmin([abs(math.log10(g)) for g in gms]))
        gm_db, wpc = abs(20.0 * math.log10(gms[i])), float(np.atleast_1d(wpcs)[i])
    else:
        gm_db, wpc = math.inf, math.nan
    pms, wgcs = np.atleast_1d(pms), np.atleast_1d(wgcs)
    j = int(np.argmin(pms)) if pms.size else 0
    pm = float(pms[j]) if pms.size else math.inf
    wgc = float(wgcs[j]) if wgcs.size else math.nan
    return {"gain_margin_db": gm_db, "phase_margin_deg": pm, "phase_crossover_hz": wpc / (2 * math.pi),
            "gain_crossover_hz": wgc / (2 * math.pi), "stable": stable}


SHAPES = ("pid", "lead")
"""The controller forms :func:`design` knows (see the module notes)."""

# The "pid" form's zeros in units of the crossover ω_c, its derivative filter in units of
# the Nyquist frequency π/dt (see the module notes).
_ZEROS, _FILTER = (1.0 / 7.0, 0.25), 0.9


def _shape(kind: str, wc: float, dt: float, lead_ratio: float):
    """The controller's shape C(s)/(−M·k) for crossover ``wc`` [rad/s] at period ``dt`` [s]."""
    import control

    s = control.tf("s")
    if kind == "pid":
        return (s + _ZEROS[0] * wc) * (s + _ZEROS[1] * wc) / (s * (1 + s / (_FILTER * math.pi / dt)))
    sa = math.sqrt(lead_ratio)
    return (1 + s / (wc / sa)) / (1 + s / (wc * sa)) * (1 + (wc / 10.0) / s) / (1 + s / (10.0 * wc))


def design(parameters: SpacecraftParameters | None = None, *, control_rate: float = 10.0, delay: float = 1.0,
           crossover: float = 0.02, lead_ratio: float = 16.0,
           mass_factors: tuple[float, ...] = (0.5, 1.5), shape: str = "pid") -> DragFreeDesign:
    """Design the controller of form ``shape`` (:data:`SHAPES`; ``lead_ratio`` is the "lead"
    form's) for crossover ``crossover`` [Hz] with measurement ``delay`` [s] at
    ``control_rate`` [Hz]; margins for the nominal and the off-nominal masses."""
    import control

    prm = parameters or SpacecraftParameters()
    control_rate = positive("control_rate", control_rate, "Hz")
    crossover = positive("crossover", crossover, "Hz")
    lead_ratio = positive("lead_ratio", lead_ratio, "1")
    delay = non_negative("delay", delay, "s")
    if shape not in SHAPES:
        fail("shape", f"one of {', '.join(SHAPES)}", shape)
    if crossover >= 0.1 * control_rate:
        fail("crossover", f"below a tenth of the control rate ({0.1 * control_rate:g} Hz)", crossover)
    dt = 1.0 / control_rate
    wc = 2.0 * math.pi * crossover
    plant = linear_plant(prm)
    raw = -prm.mass * _shape(shape, wc, dt, lead_ratio)
    if shape == "pid":  # k from the discrete loop with its delay: the crossover lands where asked
        gain = 1.0 / abs(complex(loop_transfer(control.c2d(raw, dt, method="tustin"), plant, dt, delay)(
            np.exp(1j * wc * dt))))
    else:  # the "lead" form's own rule, from the continuous loop without the delay
        gain = 1.0 / abs(control.evalfr(raw * plant, 1j * wc))
    controller = control.minreal(raw * gain, verbose=False)
    discrete = control.c2d(controller, dt, method="tustin")
    result = {"nominal": margins(loop_transfer(discrete, plant, dt, delay))}
    for factor in mass_factors:
        off = SpacecraftParameters(**{**prm.__dict__, "mass": prm.mass * factor})
        result[f"mass_x{factor:g}"] = margins(loop_transfer(discrete, linear_plant(off), dt, delay))
    return DragFreeDesign(controller, discrete, dt, delay, crossover, result, shape)
