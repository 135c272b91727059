"""The drag-free loop closed through an estimator (``mgrs dragfree``).

The drag-free file and :class:`DragFreeConfig` are in :mod:`.loop_config` (re-exported here);
the loop as four FMUs in :mod:`.loop_fmu`.

Each control period: the spacecraft disturbances and the thrust held over the period move p
(``models.spacecraft.SpacecraftStepper``, the spacecraft FMU's object: ``RelativeMotion``,
exact ZOH at the sample rate); the spacecraft attitude jitter and p go into the plant; the
estimator (``estimators.factory.make_estimator``, the estimator FMU's factory) returns its
rows; the controller designed by ``models.dragfree.design`` for the estimator's latency
(Kalman: output-filter half-length plus one block; batch LS: half a batch, the estimate
refers to the batch middle) steps once per period on the latest row, and its command,
limited to ±thrust_max, is held over the next period; before the first row the thrust is
zero. During a dropout (``estimators.dropouts.DropoutSchedule``) the rows are lost: the
controller does not step and the command is held (``models.controller.HeldController``,
the controller FMU's hold, fed a count that advances every period outside a dropout once
there is a row). The controller FMU steps on new estimates only; the two agree when every
control period delivers a row (batch LS; Kalman blocks that divide the control period).

The summary also carries the attitude check of Eq. 16–18: the MC error per radian predicted
by ``models.systematics.attitude_mc_transfer`` for the plant's shape and layout, the
measurement-error ASD in the band against the sensor-noise floor plus that prediction,
and the attitude ASD that keeps the systematic under 10 pm/√Hz. This module only wires
library objects together.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from estimators.attitude_stage import smoothing_taps
from estimators.dropouts import DropoutSchedule
from estimators.factory import estimator_config, make_estimator
from estimators.kalman import output_filter_taps
from estimators.metrics import asd_log, shortest_record
from models.controller import HeldController
from models.dragfree import design, loop_transfer
from models.plant import Plant
from models.sensors import geometry_matrix, mc_noise_floor
from models.spacecraft import (
    SpacecraftStepper,
    linear_plant,
    saturate,
)
from models.systematics import (
    attitude_jitter_bound,
    attitude_mc_asd,
    attitude_mc_transfer,
)

from .loop_config import DragFreeConfig, load_dragfree
from .plots import save_figure

__all__ = [
    "DragFreeConfig",
    "check_duration",
    "format_report",
    "load_dragfree",
    "loop_controller",
    "loop_design",
    "loop_estimator",
    "run_dragfree",
    "shortest_duration",
]


def _estimator_options(cfg: DragFreeConfig) -> tuple[str, dict[str, float]]:
    """The factory's method name and options for the loop's estimator."""
    if cfg.estimator == "kf":
        return "kf", {"block_duration": cfg.block_duration, "output_rate": cfg.output_rate,
                      "attenuation": cfg.attenuation, "attitude": cfg.attitude}
    return "ls", {"block_duration": cfg.block_duration, "attitude": cfg.attitude}


def loop_design(cfg: DragFreeConfig):
    """The estimator's latency [s] (the age of a row's p when it is delivered: Kalman, half
    the output filter plus a block; batch LS, half a batch) and the controller designed for
    it (:func:`models.dragfree.design`)."""
    fs = cfg.scenario.sensors.sample_rate
    _control_chunk(cfg, fs)
    method, options = _estimator_options(cfg)
    if method == "kf":
        config = estimator_config(method, **options)
        taps = output_filter_taps(fs, config, cfg.scenario.spin.frequency)
        latency = 0.5 * (taps.size - 1) / fs + cfg.block_duration
        if cfg.attitude != "off":  # the stage's smoothing holds the MC path back (designed for it acting)
            stage = smoothing_taps(fs, cfg.scenario.spin.frequency + config.band_edge)
            latency += 0.5 * (stage.size - 1) / fs
    else:
        latency = 0.5 * cfg.block_duration
    return latency, design(cfg.spacecraft, control_rate=cfg.control_rate, delay=latency, crossover=cfg.crossover)


def _shortest(cfg: DragFreeConfig) -> tuple[float, float, float]:
    """:func:`shortest_duration`, the estimator's latency and the span of rows needed [s]."""
    latency, _ = loop_design(cfg)
    rate = cfg.control_rate
    rows = (shortest_record(rate, min(1.0, 0.4 * rate)) + 1) / rate
    if latency + rows <= cfg.settle:  # the settle time is half the run
        shortest = 2.0 * (latency + rows)
    else:
        shortest = cfg.settle + latency + rows
    # in whole control periods (check_duration), to round-off below the next
    return math.ceil(shortest * rate - 1e-9) / rate, latency, rows


def shortest_duration(cfg: DragFreeConfig) -> float:
    """The shortest run [s] whose figures can be formed (:func:`check_duration`): the
    measurement-error ASD up to min(1 Hz, 0.4 × the row rate) needs
    :func:`estimators.metrics.shortest_record` rows, plus one for the row grid, after the
    settle time (``loop.settle``, at most half the run), and the last row refers at worst
    to the estimator's latency before the end; rounded up to whole control periods. It is a
    bound: a somewhat shorter run may still give its figures."""
    return _shortest(cfg)[0]


def check_duration(cfg: DragFreeConfig) -> None:
    """Refuse a ``duration`` shorter than :func:`shortest_duration`, naming it and the minimum,
    or not a whole number of control periods: the library loop steps whole periods, the FMU
    loop whole FMU steps (a sample, or a divisor of the period), so only then do they run the
    same time."""
    shortest, latency, rows = _shortest(cfg)
    if not cfg.duration >= shortest:
        raise ValueError(f"duration: expected at least {shortest:.10g} s (the measurement-error "
                         f"ASD needs {rows:.3g} s of estimator rows after the settle time, "
                         f"{min(cfg.settle, 0.5 * shortest):.3g} s, and the latency, {latency:.3g} s), "
                         f"got {cfg.duration:g} s")
    rate = cfg.control_rate
    periods = cfg.duration * rate
    if abs(periods - round(periods)) > 1e-9 * periods:
        raise ValueError(f"duration: expected a whole number of control periods ({1 / rate:.10g} s at {rate:.10g} "
                         f"Hz: {math.floor(periods) / rate:.10g} or {math.ceil(periods) / rate:.10g} s), "
                         f"got {cfg.duration!r} s")


def loop_controller(cfg: DragFreeConfig):
    """The discrete controller of the loop (:func:`loop_design`), as the controller FMU of
    ``mgrs fmu build controller --dragfree`` and :func:`build_dragfree_system` carry it."""
    return loop_design(cfg)[1].to_controller()


def loop_estimator(cfg: DragFreeConfig, plant: Plant):
    """The estimator of the loop for ``plant``'s layout and readout delay."""
    delay_aa = plant.readout_delay
    method, options = _estimator_options(cfg)
    return make_estimator(method, plant.sample_rate, plant.sensor_direction, delay=delay_aa, **options)


def run_dragfree(cfg: DragFreeConfig, *, output: str | Path | None = None,
                 traces: bool = False, on_progress=None, flown: tuple[Any, float] | None = None) -> dict[str, Any]:
    """Run the closed loop in Python; return the summary; with ``output``, write ``bode.png``
    (loop gain and phase with the margins), ``residual_asd.png`` (against 3 nm/√Hz) and
    ``measurement_error_asd.png`` (against the floor, the attitude prediction and 10 pm/√Hz).
    With ``traces``, the summary also holds ``"traces"``: the true p at the sample rate
    (``t_p``, ``p``), the estimator rows (``t_hat``, ``p_hat``) and the applied thrust at the
    end of each control period (``t_control``, ``thrust``), numpy arrays. ``on_progress(s)``
    is called with the simulated seconds done, every 10 s. ``flown`` = (spacecraft, latency
    change [s]) flies another spacecraft (``SpacecraftParameters``: mass, stiffness) than
    ``cfg.spacecraft``, which the controller stays designed for, and hands the controller each
    row with its latency changed by that many seconds: p̂ plus the true p's motion between the
    row's time and that time less the change (linear between samples; the figures of p̂ − p
    are those of the estimator's own rows). (``mgrs dragfree --robustness --monte-carlo``.)"""
    check_duration(cfg)
    plant = Plant(cfg.scenario, attitude_input=True)
    est = loop_estimator(cfg, plant)
    latency, loop = loop_design(cfg)
    start = time.perf_counter()
    p_true, t_hat, p_hat, thrusts, clipped, lost = _close_loop(cfg, plant, est, loop, on_progress, flown)
    wall = time.perf_counter() - start
    t_p = np.arange(p_true.shape[0]) / plant.sample_rate
    summary = _summarise(cfg, plant, loop, latency, t_p, p_true, t_hat, p_hat, thrusts, clipped, lost, wall)
    summary["engine"] = "library"
    n_steps = thrusts.shape[0]
    return _finish(summary, cfg, loop, output, {"t_p": t_p, "p": p_true, "t_hat": t_hat, "p_hat": p_hat,
                                                "t_control": np.arange(1, n_steps + 1) / cfg.control_rate,
                                                "thrust": thrusts} if traces else None)


def _finish(summary: dict[str, Any], cfg: DragFreeConfig, loop, output: str | Path | None,
            traces: dict[str, np.ndarray] | None) -> dict[str, Any]:
    """The summary with its ``traces`` (when given) and, with ``output``, its plots written
    there (see :func:`run_dragfree`); the spectra the plots are drawn from taken out."""
    if traces is not None:
        summary["traces"] = traces
    if output is not None:
        summary["plots"] = _plots(Path(output), loop, linear_plant(cfg.spacecraft), summary.pop("_spectra"))
    else:
        summary.pop("_spectra")
    return summary


def _close_loop(cfg: DragFreeConfig, plant: Plant, est, loop, on_progress, flown=None):
    """Step the loop over ``cfg.duration``, one control period at a time (see the module
    notes); the true p at every sample, the estimator's times and rows, the thrust at the end
    of every period, the times a command was clipped and the rows lost to dropouts (``flown``:
    :func:`run_dragfree`'s)."""
    scenario = cfg.scenario
    fs = plant.sample_rate
    sc = cfg.spacecraft
    rate = cfg.control_rate
    chunk = _control_chunk(cfg, fs)
    dropouts = DropoutSchedule(cfg.dropouts)  # also when a list was assigned after construction
    held = HeldController(loop.to_controller(), hold_without_new_input=True)
    # disturbances drawn one control period at a time (the streams are chunk-invariant: the
    # numbers do not depend on it)
    flown_sc, later = flown if flown is not None else (sc, 0.0)
    spacecraft = SpacecraftStepper(flown_sc, fs, seed=scenario.simulation.seed + 1000, block=chunk)
    n_steps = int(round(cfg.duration * rate))
    thrust = np.zeros(3)  # within ±thrust_max: the stepper's limit leaves it as it is
    # Before the estimator has rows the controller has no measurement: it holds zero thrust.
    p_true, p_hat, t_hat, thrusts, clipped, lost, latest, measured = [], [], [], [], [], 0, None, 0
    for i in range(n_steps):
        moved = spacecraft.step_chunk(thrust, chunk)
        p_true.append(moved.p)
        out = est.step(plant.step(chunk, p=moved.p, attitude=moved.attitude).z)
        now = (i + 1) / rate
        if out.time.size:
            p_hat.append(out.p)
            t_hat.append(out.time)
        if dropouts.covers(now):
            lost += out.time.size  # rows lost: the count stands still, the command is held
        else:
            if out.time.size:
                latest = out.p[-1]
                if later:
                    t_ref = out.time[-1] - plant.readout_delay  # the time the row's p̂ is of
                    latest = latest + _truth_at(p_true, fs, t_ref - later) - _truth_at(p_true, fs, t_ref)
            if latest is not None:
                measured += 1  # a row to act on: one controller step per period on the latest row
        if latest is not None:
            command = held.substep(latest, measured)
            if held.updated:
                thrust, hit = saturate(command, sc.thrust_max)
                if hit:
                    clipped.append(now)
        thrusts.append(thrust.copy())
        if on_progress is not None and (i + 1) % max(1, int(round(10 * rate))) == 0:
            on_progress(10)
    return (np.concatenate(p_true), np.concatenate(t_hat), np.concatenate(p_hat), np.array(thrusts),
            np.array(clipped), lost)


def _truth_at(chunks: list[np.ndarray], fs: float, t: float) -> np.ndarray:
    """The true p at ``t`` [s] from the chunks of samples so far (sample k at k/fs), linear
    between samples, held at the first and the last sample outside them."""
    size = chunks[0].shape[0]
    last = len(chunks) * size - 1
    if last == 0:
        return chunks[0][0]
    x = min(max(t * fs, 0.0), float(last))
    k = min(int(x), last - 1)
    frac = x - k
    return (1.0 - frac) * chunks[k // size][k % size] + frac * chunks[(k + 1) // size][(k + 1) % size]


def _control_chunk(cfg: DragFreeConfig, fs: float) -> int:
    chunk = int(round(fs / cfg.control_rate))
    if chunk < 1 or abs(chunk - fs / cfg.control_rate) > 1e-9 * chunk:
        key = "loop.output_rate" if cfg.estimator == "kf" else "loop.block_duration"
        raise ValueError(f"{key}: expected a control period (one estimate) of a whole number of samples at "
                         f"{fs:g} Hz, got {1 / cfg.control_rate!r} s")
    return chunk


def _measurement_error(plant: Plant, t_p: np.ndarray, p_true: np.ndarray, t_hat: np.ndarray, p_hat: np.ndarray,
                       settle: float):
    """p̂ − p after ``settle`` [s] (p at the rows' times less the readout delay, means taken
    out), its ASD over 1 mHz to min(1 Hz, 0.4 × the row rate), that upper frequency, and the
    ASD's median in the band per axis."""
    delay_aa = plant.readout_delay
    truth_at_rows = np.stack([np.interp(t_hat, t_p - delay_aa, p_true[:, a]) for a in range(3)], axis=1)
    err = p_hat[t_hat > settle] - truth_at_rows[t_hat > settle]
    err = err - err.mean(axis=0)
    rows_rate = 1.0 / float(np.median(np.diff(t_hat)))
    f_hi = min(1.0, 0.4 * rows_rate)
    fe, asd_err, _ = asd_log(err, rows_rate, f_min=1e-3, f_max=f_hi)
    in_band = (fe >= 1e-3) & (fe <= f_hi)
    return err, fe, asd_err, f_hi, np.median(asd_err[in_band], axis=0)


def _attitude_check(cfg: DragFreeConfig, plant: Plant, measured: np.ndarray):
    """The measurement error in the science band against the sensor-noise floor through S†
    and the attitude systematic of Eq. 16–18: the floor, the MC error per radian, the
    attitude's predicted MC error, and the attitude ASD bound predicted and measured."""
    scenario, sc = cfg.scenario, cfg.spacecraft
    floor = mc_noise_floor(geometry_matrix(plant.sensor_direction), scenario.sensors.noise_asd)
    transfer = attitude_mc_transfer(plant.shape, plant.sensor_direction, scenario.spin.axis)
    predicted_att = attitude_mc_asd(transfer, np.full(3, sc.attitude_asd))
    sensitivity = np.sqrt(np.sum(transfer**2, axis=1))  # m/rad per axis, for the same jitter on all three
    bound_pred = attitude_jitter_bound(float(sensitivity.max()))
    excess = np.sqrt(np.maximum(measured**2 - floor**2, 0.0))  # m/√Hz the attitude adds to the floor
    bound_meas = attitude_jitter_bound(float((excess / sc.attitude_asd).max())) if sc.attitude_asd > 0 else math.inf
    return floor, transfer, predicted_att, bound_pred, bound_meas


def _dropout_figures(cfg: DragFreeConfig, schedule: DropoutSchedule, t_p: np.ndarray, p_true: np.ndarray,
                     clipped: np.ndarray) -> list[dict[str, Any]]:
    """Per dropout, the largest excursion of p in it and in the recovery after it (10 /
    crossover seconds, or up to the next dropout), and whether a command was clipped then."""
    dropouts = []
    recovery = 10.0 / cfg.crossover  # s after a dropout in which its transient is judged
    starts = sorted(a for a, _ in schedule)
    for a, b in schedule:
        end = min([recovery + a + b] + [c for c in starts if c > a])  # the next dropout ends "after"
        # Excursions from where the loop held p before the dropout (the loop centres p̂, so
        # p sits at a constant offset: the spin-averaged shape's share of z₀).
        before = (t_p >= a - recovery) & (t_p < a)
        ref = p_true[before].mean(axis=0) if before.any() else np.zeros(3)
        during = (t_p >= a) & (t_p < a + b)
        after = (t_p >= a + b) & (t_p < end)
        dropouts.append({"start_s": a, "length_s": b,
                         "max_residual_m": float(np.abs(p_true[during] - ref).max()) if during.any() else None,
                         "max_residual_after_m": (float(np.abs(p_true[after] - ref).max()) if after.any()
                                                  else None),
                         "saturated_after": bool(np.any((clipped >= a) & (clipped < end)))})
    return dropouts


def _summarise(cfg: DragFreeConfig, plant: Plant, loop, latency: float, t_p: np.ndarray, p_true: np.ndarray,
               t_hat: np.ndarray, p_hat: np.ndarray, thrusts: np.ndarray, clipped: np.ndarray, lost: int,
               wall: float) -> dict[str, Any]:
    """The figures of a run from its records: the true p at times ``t_p`` (the sample times
    of the plant), the estimator rows, the thrust at the control rate and the times at
    which a command was clipped."""
    sc = cfg.spacecraft
    rate = cfg.control_rate
    settle = min(cfg.settle, 0.5 * cfg.duration)
    p_step = max(1, int(round(1.0 / (rate * float(np.median(np.diff(t_p)))))))
    resid = p_true[t_p > settle][::p_step]  # the residual at the control rate
    f, asd, _ = asd_log(resid - resid.mean(axis=0), rate, f_min=1e-3, f_max=0.5 * rate)
    band = (f >= 1e-3) & (f <= 3e-2)
    err, fe, asd_err, f_hi, measured = _measurement_error(plant, t_p, p_true, t_hat, p_hat, settle)
    floor, transfer, predicted_att, bound_pred, bound_meas = _attitude_check(cfg, plant, measured)
    late = thrusts[int(settle * rate):]
    schedule = DropoutSchedule(cfg.dropouts)
    dropouts = _dropout_figures(cfg, schedule, t_p, p_true, clipped)
    return {
        "estimator": cfg.estimator, "duration_s": cfg.duration, "control_rate_hz": rate,
        "crossover_hz": cfg.crossover, "block_s": cfg.block_duration, "latency_s": latency, "settle_s": settle,
        "gain_margin_db": loop.margins["nominal"]["gain_margin_db"],
        "phase_margin_deg": loop.margins["nominal"]["phase_margin_deg"],
        "margins_mass_x0.5": loop.margins["mass_x0.5"], "margins_mass_x1.5": loop.margins["mass_x1.5"],
        "residual_rms_m": [float(v) for v in resid.std(axis=0)],
        "residual_asd_max_1_30mHz_m_rthz": [float(v) for v in asd[band].max(axis=0)] if band.any() else None,
        "measurement_error_rms_m": [float(v) for v in err.std(axis=0)],
        "measurement_error_asd_m_rthz": [float(v) for v in measured],
        "measurement_error_band_hz": [1e-3, f_hi],
        "measurement_floor_m_rthz": [float(v) for v in floor],
        "attitude_asd_rad_rthz": sc.attitude_asd, "attitude_corner_hz": sc.attitude_corner,
        "attitude_mc_transfer_m_per_rad": [[float(v) for v in row] for row in transfer],
        "attitude_mc_asd_predicted_m_rthz": [float(v) for v in predicted_att],
        "measurement_error_asd_predicted_m_rthz": [float(v) for v in np.sqrt(floor**2 + predicted_att**2)],
        "attitude_jitter_bound_rad_rthz": bound_pred,
        "attitude_jitter_bound_measured_rad_rthz": bound_meas,
        "dropout_s": schedule.total, "rows_lost": int(lost), "dropouts": dropouts,
        "thrust_min_n": [float(v) for v in late.min(axis=0)], "thrust_max_n": [float(v) for v in late.max(axis=0)],
        "thrust_saturated": bool(clipped.size), "saturation_times_s": [float(v) for v in clipped[:20]],
        "real_time_factor": cfg.duration / wall,
        "_spectra": (f, asd, fe, asd_err, floor, predicted_att),
    }


def loop_response(loop_tf, dt: float, freq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The discrete loop ``loop_tf`` at ``freq`` [Hz]: its complex response and its phase [deg],
    unwrapped and shifted by whole turns so that the phase at the gain crossover lies in
    (−360°, 0°] (the phase margin is then its distance above the −180° line)."""
    resp = np.array([complex(loop_tf(np.exp(2j * math.pi * fr * dt))) for fr in freq])
    phase = np.unwrap(np.angle(resp)) * 180 / math.pi
    phase -= 360.0 * math.ceil(phase[int(np.argmin(np.abs(np.abs(resp) - 1.0)))] / 360.0)
    return resp, phase


def _plots(out_dir: Path, loop, plant, spectra) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, asd, fe, asd_err, floor, predicted_att = spectra
    out_dir.mkdir(parents=True, exist_ok=True)
    freq = np.logspace(-4, math.log10(0.45 / loop.dt), 400)
    resp, phase = loop_response(loop_transfer(loop.discrete, plant, loop.dt, loop.delay), loop.dt, freq)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.loglog(freq, np.abs(resp), color="tab:blue")
    ax1.axhline(1.0, color="0.5", lw=0.8)
    ax1.set_ylabel("|L|")
    ax1.set_title(f"loop with {loop.delay:.2f} s delay: GM {loop.margins['nominal']['gain_margin_db']:.1f} dB, "
                  f"PM {loop.margins['nominal']['phase_margin_deg']:.1f}°")
    ax2.semilogx(freq, phase, color="tab:blue")
    ax2.axhline(-180.0, color="0.5", lw=0.8)
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [Hz]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "bode.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for a, name in enumerate("xyz"):
        ax.loglog(f, asd[:, a], lw=0.8, label=f"residual p, {name}")
    ax.axhline(3e-9, color="0.3", lw=2.5, alpha=0.5, label="3 nm/√Hz")
    ax.axvspan(1e-3, 3e-2, color="0.9", zorder=0)
    save_figure(fig, ax, out_dir / "residual_asd.png", "frequency [Hz]", "ASD [m/√Hz]")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for a, name in enumerate("xyz"):
        line, = ax.loglog(fe, asd_err[:, a], lw=0.8, label=f"p̂ − p, {name}")
        ax.axhline(math.hypot(floor[a], predicted_att[a]), color=line.get_color(), ls="--", lw=0.8)
    ax.axhline(10e-12, color="0.3", lw=2.5, alpha=0.5, label="10 pm/√Hz")
    ax.plot([], [], color="0.4", ls="--", lw=0.8, label="noise floor ⊕ attitude (Eq. 16–18)")
    save_figure(fig, ax, out_dir / "measurement_error_asd.png", "frequency [Hz]", "ASD [m/√Hz]")
    return [str(out_dir / n) for n in ("bode.png", "residual_asd.png", "measurement_error_asd.png")]


def format_report(s: dict[str, Any]) -> str:
    """The summary of :func:`run_dragfree` as text lines."""
    lines = [f"estimator {s['estimator']} at {s['control_rate_hz']:g} Hz ({s['engine']}); "
             f"margins: {s['gain_margin_db']:.1f} dB, {s['phase_margin_deg']:.1f} deg (latency {s['latency_s']:.2f} s; "
             f"mass x0.5 stable: {s['margins_mass_x0.5']['stable']}, x1.5: {s['margins_mass_x1.5']['stable']})",
             "residual RMS [nm]: " + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_rms_m"])]
    if s["residual_asd_max_1_30mHz_m_rthz"]:
        lines.append("residual ASD max 1-30 mHz [nm/sqrt(Hz)]: "
                     + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_asd_max_1_30mHz_m_rthz"]))
    lines.append("measurement error RMS [pm]: " + ", ".join(f"{v * 1e12:.3g}" for v in s["measurement_error_rms_m"]))
    lo, hi = s["measurement_error_band_hz"]
    lines.append(f"measurement error ASD {lo * 1e3:g} mHz-{hi:g} Hz [pm/sqrt(Hz)]: "
                 + ", ".join(f"{v * 1e12:.3g}" for v in s["measurement_error_asd_m_rthz"])
                 + "; floor + attitude (Eq. 16-18): "
                 + ", ".join(f"{v * 1e12:.3g}" for v in s["measurement_error_asd_predicted_m_rthz"]))
    lines.append(f"attitude {s['attitude_asd_rad_rthz'] * 1e6:.3g} urad/sqrt(Hz): jitter bound for 10 pm/sqrt(Hz) "
                 f"{s['attitude_jitter_bound_rad_rthz'] * 1e6:.3g} urad/sqrt(Hz) predicted, "
                 f"{s['attitude_jitter_bound_measured_rad_rthz'] * 1e6:.3g} measured")
    for d in s["dropouts"]:
        lines.append(f"dropout {d['length_s']:g} s at {d['start_s']:g} s (command held): max |p - p before| "
                     f"{d['max_residual_m'] * 1e9:.3g} nm in it, {d['max_residual_after_m'] * 1e9:.3g} nm after; "
                     f"saturated after: {d['saturated_after']}")
    lines.append("thrust [uN]: " + ", ".join(f"{lo * 1e6:.3g}..{hi * 1e6:.3g}"
                                              for lo, hi in zip(s["thrust_min_n"], s["thrust_max_n"]))
                 + f"; saturated: {s['thrust_saturated']}; {s['real_time_factor']:.0f}x real time")
    return "\n".join(lines)
