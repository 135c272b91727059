"""The drag-free loop closed through an estimator (``mgrs dragfree``).

The drag-free file and :class:`DragFreeConfig` are in :mod:`.loop_config` (re-exported here).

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
    "FMU_STEPS",
    "DragFreeConfig",
    "build_dragfree_system",
    "check_duration",
    "fmu_block_samples",
    "format_report",
    "load_dragfree",
    "loop_controller",
    "loop_design",
    "loop_estimator",
    "run_dragfree",
    "run_dragfree_fmu",
    "shortest_duration",
]


def _estimator_options(cfg: DragFreeConfig) -> tuple[str, dict[str, float]]:
    """The factory's method name and options for the loop's estimator."""
    if cfg.estimator == "kf":
        return "kf", {"block_duration": cfg.block_duration, "output_rate": cfg.output_rate,
                      "attenuation": cfg.attenuation}
    return "ls", {"block_duration": cfg.block_duration}


def loop_design(cfg: DragFreeConfig):
    """The estimator's latency [s] (the age of a row's p when it is delivered: Kalman, half
    the output filter plus a block; batch LS, half a batch) and the controller designed for
    it (:func:`models.dragfree.design`)."""
    fs = cfg.scenario.sensors.sample_rate
    _control_chunk(cfg, fs)
    method, options = _estimator_options(cfg)
    if method == "kf":
        taps = output_filter_taps(fs, estimator_config(method, **options), cfg.scenario.spin.frequency)
        latency = 0.5 * (taps.size - 1) / fs + cfg.block_duration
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
    to the estimator's latency before the end; rounded up to whole control periods. A bound:
    the Kalman loop of ``scenarios/dragfree.toml`` runs at 4.5 s and not at 4 s (bound 5.1 s),
    the batch-LS loop of ``dragfree_ls.toml`` at 13 s and not at 11 s (bound 15 s)."""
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
                 traces: bool = False, on_progress=None) -> dict[str, Any]:
    """Run the closed loop in Python; return the summary; with ``output``, write ``bode.png``
    (loop gain and phase with the margins), ``residual_asd.png`` (against 3 nm/√Hz) and
    ``measurement_error_asd.png`` (against the floor, the attitude prediction and 10 pm/√Hz).
    With ``traces``, the summary also holds ``"traces"``: the true p at the sample rate
    (``t_p``, ``p``), the estimator rows (``t_hat``, ``p_hat``) and the applied thrust at the
    end of each control period (``t_control``, ``thrust``), numpy arrays. ``on_progress(s)``
    is called with the simulated seconds done, every 10 s."""
    check_duration(cfg)
    scenario = cfg.scenario
    plant = Plant(scenario, attitude_input=True)
    fs = plant.sample_rate
    sc = cfg.spacecraft
    est = loop_estimator(cfg, plant)
    rate = cfg.control_rate
    chunk = _control_chunk(cfg, fs)
    latency, loop = loop_design(cfg)
    dropouts = DropoutSchedule(cfg.dropouts)  # also when a list was assigned after construction
    held = HeldController(loop.to_controller(), hold_without_new_input=True)
    # disturbances drawn one control period at a time, as the loop drew them before the
    # stepper (the streams are chunk-invariant anyway)
    spacecraft = SpacecraftStepper(sc, fs, seed=scenario.simulation.seed + 1000, block=chunk)
    n_steps = int(round(cfg.duration * rate))
    thrust = np.zeros(3)  # within ±thrust_max: the stepper's limit leaves it as it is
    # Before the estimator has rows the controller has no measurement: it holds zero thrust.
    p_true, p_hat, t_hat, thrusts, clipped, lost, latest, measured = [], [], [], [], [], 0, None, 0
    start = time.perf_counter()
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
    wall = time.perf_counter() - start
    p_true = np.concatenate(p_true)
    t_p = np.arange(p_true.shape[0]) / fs
    t_hat, p_hat, thrusts = np.concatenate(t_hat), np.concatenate(p_hat), np.array(thrusts)
    summary = _summarise(cfg, plant, loop, latency, t_p, p_true, t_hat, p_hat, thrusts, np.array(clipped), lost,
                         wall)
    summary["engine"] = "library"
    if traces:
        summary["traces"] = {"t_p": t_p, "p": p_true, "t_hat": t_hat, "p_hat": p_hat,
                             "t_control": np.arange(1, n_steps + 1) / rate, "thrust": thrusts}
    if output is not None:
        summary["plots"] = _plots(Path(output), loop, linear_plant(sc), summary.pop("_spectra"))
    else:
        summary.pop("_spectra")
    return summary


def _control_chunk(cfg: DragFreeConfig, fs: float) -> int:
    chunk = int(round(fs / cfg.control_rate))
    if chunk < 1 or abs(chunk - fs / cfg.control_rate) > 1e-9 * chunk:
        key = "loop.output_rate" if cfg.estimator == "kf" else "loop.block_duration"
        raise ValueError(f"{key}: expected a control period (one estimate) of a whole number of samples at "
                         f"{fs:g} Hz, got {1 / cfg.control_rate!r} s")
    return chunk


def _summarise(cfg: DragFreeConfig, plant: Plant, loop, latency: float, t_p: np.ndarray, p_true: np.ndarray,
               t_hat: np.ndarray, p_hat: np.ndarray, thrusts: np.ndarray, clipped: np.ndarray, lost: int,
               wall: float) -> dict[str, Any]:
    """The figures of a run from its records: the true p at times ``t_p`` (the sample times
    of the plant), the estimator rows, the thrust at the control rate and the times at
    which a command was clipped."""
    scenario = cfg.scenario
    sc = cfg.spacecraft
    rate = cfg.control_rate
    delay_aa = plant.readout_delay
    settle = min(cfg.settle, 0.5 * cfg.duration)
    p_step = max(1, int(round(1.0 / (rate * float(np.median(np.diff(t_p)))))))
    resid = p_true[t_p > settle][::p_step]  # the residual at the control rate
    f, asd, _ = asd_log(resid - resid.mean(axis=0), rate, f_min=1e-3, f_max=0.5 * rate)
    band = (f >= 1e-3) & (f <= 3e-2)
    truth_at_rows = np.stack([np.interp(t_hat, t_p - delay_aa, p_true[:, a]) for a in range(3)], axis=1)
    err = p_hat[t_hat > settle] - truth_at_rows[t_hat > settle]
    err = err - err.mean(axis=0)
    # Measurement error in the science band against the sensor-noise floor through S† and
    # the attitude systematic of Eq. 16–18.
    rows_rate = 1.0 / float(np.median(np.diff(t_hat)))
    f_hi = min(1.0, 0.4 * rows_rate)
    fe, asd_err, _ = asd_log(err, rows_rate, f_min=1e-3, f_max=f_hi)
    in_band = (fe >= 1e-3) & (fe <= f_hi)
    floor = mc_noise_floor(geometry_matrix(plant.sensor_direction), scenario.sensors.noise_asd)
    transfer = attitude_mc_transfer(plant.shape, plant.sensor_direction, scenario.spin.axis)
    predicted_att = attitude_mc_asd(transfer, np.full(3, sc.attitude_asd))
    measured = np.median(asd_err[in_band], axis=0)
    sensitivity = np.sqrt(np.sum(transfer**2, axis=1))  # m/rad per axis, for the same jitter on all three
    bound_pred = attitude_jitter_bound(float(sensitivity.max()))
    excess = np.sqrt(np.maximum(measured**2 - floor**2, 0.0))  # m/√Hz the attitude adds to the floor
    bound_meas = attitude_jitter_bound(float((excess / sc.attitude_asd).max())) if sc.attitude_asd > 0 else math.inf
    late = thrusts[int(settle * rate):]
    schedule = DropoutSchedule(cfg.dropouts)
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


SYSTEM_NAMES = ("spacecraft", "plant", "estimator", "controller")
#: the FMU loop's communication steps: a block of samples (the control period by default) or one sample
FMU_STEPS = ("block", "sample")


def fmu_block_samples(cfg: DragFreeConfig, fmu_step: str = "block", block_samples: int | None = None) -> int:
    """The samples one communication step of the FMU loop moves [1].

    Parameters
    ----------
    cfg : DragFreeConfig
        The loop.
    fmu_step : str
        ``"block"``: ``block_samples`` samples a step, handed between the FMUs as blocks
        (default: the control period's samples); ``"sample"``: one sample a step (1 ms at
        1 kHz), the FMUs' single-sample variables.
    block_samples : int, optional
        With ``"block"``: the block [1], a divisor of the control period's samples.

    Raises
    ------
    ValueError
        ``fmu_step`` not one of :data:`FMU_STEPS`; ``block_samples`` given with
        ``"sample"`` (other than 1) or not a divisor of the control period's samples.
    """
    if fmu_step not in FMU_STEPS:
        raise ValueError(f"fmu_step: expected one of {', '.join(map(repr, FMU_STEPS))}, got {fmu_step!r}")
    fs = cfg.scenario.sensors.sample_rate
    chunk = _control_chunk(cfg, fs)
    if fmu_step == "sample":
        if block_samples not in (None, 1):
            raise ValueError(f"block_samples: expected 1 (or none) with fmu_step 'sample', got {block_samples!r}")
        return 1
    if block_samples is None:
        return chunk
    if (isinstance(block_samples, bool) or not isinstance(block_samples, int) or block_samples < 1
            or chunk % block_samples):
        divisors = [d for d in range(1, chunk + 1) if chunk % d == 0]
        shown = ", ".join(map(str, divisors if len(divisors) <= 12 else divisors[:6] + ["..."] + divisors[-3:]))
        raise ValueError(f"block_samples: expected a divisor of the control period's {chunk} samples "
                         f"({1 / cfg.control_rate:g} s at {fs:g} Hz: {shown}), got {block_samples!r}")
    return block_samples


def build_dragfree_system(cfg: DragFreeConfig, directory: str | Path, *, fmu_step: str = "sample",
                          block_samples: int | None = None) -> Path:
    """Build the four FMUs of the loop (spacecraft, plant, estimator, controller) into
    ``directory`` and write ``dragfree_system.toml``, the system file for ``mgrs cosim``
    and :func:`run_dragfree_fmu`; return its path.

    ``fmu_step`` and ``block_samples`` as :func:`fmu_block_samples` takes them (default here:
    ``"sample"``, one sample a step). With blocks of N samples the step is N/fs for all four
    FMUs: the spacecraft moves N samples under the thrust held over them and outputs them
    as ``p_block``/``attitude_block``, the plant computes them (``z_block``) and the
    estimator takes them in one call — the library loop's calls (:func:`run_dragfree`) —
    and the controller steps once per control period; ``samples``/``input_samples`` tell
    a consumer whether its input block is new (an engine with one step of delay per
    connection delivers the first block a step later). The system records p at every
    sample (``spacecraft.p_block.*``) and the others once a step.
    """
    from ..fmi.export.builder import (
        build_controller_fmu,
        build_estimator_fmu,
        build_plant_fmu,
        build_spacecraft_fmu,
    )

    block = fmu_block_samples(cfg, fmu_step, block_samples)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    scenario = cfg.scenario
    fs = scenario.sensors.sample_rate
    _, loop = loop_design(cfg)
    build_spacecraft_fmu(directory / "MgrsSpacecraft.fmu", cfg.spacecraft, sample_rate=fs,
                         seed=scenario.simulation.seed + 1000, block_samples=block)
    build_plant_fmu(directory / "MgrsPlant.fmu", scenario, block_samples=block)
    build_estimator_fmu(directory / "MgrsEstimator.fmu", scenario, method=_estimator_options(cfg)[0],
                        output_rate=cfg.output_rate, block_duration=cfg.block_duration, attenuation=cfg.attenuation,
                        dropouts=str(DropoutSchedule(cfg.dropouts)), block_samples=block)
    # the controller steps on new estimates only: through a dropout it holds its command
    build_controller_fmu(directory / "MgrsController.fmu", loop.to_controller(), hold_without_new_input=True)
    axes = "xyz"
    p_record = ([f'"spacecraft.p.{a}"' for a in axes] if block == 1
                else [f'"spacecraft.p_block.{a}[*]"' for a in axes])
    what = "one sample a step" if block == 1 else f"blocks of {block} samples a step"
    lines = [f"# The drag-free loop as four FMUs (mgrs dragfree --fmu), stepped in this order, {what}.",
             f"stop_time = {round(cfg.duration * fs / block) * block / fs!r}", f"step = {block / fs!r}",
             "record = [" + ", ".join(p_record + [f'"estimator.p_hat.{a}"' for a in axes]
                                      + ['"estimator.estimate_time"', '"estimator.estimates"']
                                      + [f'"controller.thrust.{a}"' for a in axes]
                                      + ['"spacecraft.saturated_steps"']) + "]", ""]
    for name, fmu in zip(SYSTEM_NAMES, ("MgrsSpacecraft.fmu", "MgrsPlant.fmu", "MgrsEstimator.fmu",
                                        "MgrsController.fmu")):
        lines += ["[[component]]", f'name = "{name}"', f'fmu = "{fmu}"', ""]
    if block == 1:
        handover = ([(f"spacecraft.p.{a}", f"plant.p.{a}") for a in axes]
                    + [(f"spacecraft.attitude.{a}", f"plant.attitude.{a}") for a in axes]
                    + [("plant.z[*]", "estimator.z[*]")])
    else:
        handover = ([(f"spacecraft.p_block.{a}[*]", f"plant.p_block.{a}[*]") for a in axes]
                    + [(f"spacecraft.attitude_block.{a}[*]", f"plant.attitude_block.{a}[*]") for a in axes]
                    + [("spacecraft.samples", "plant.input_samples"), ("plant.z_block[*]", "estimator.z_block[*]"),
                       ("plant.samples", "estimator.input_samples")])
    pairs = (handover
             + [(f"estimator.p_hat.{a}", f"controller.p_hat.{a}") for a in axes]
             + [("estimator.estimates", "controller.input_count")]
             + [(f"controller.thrust.{a}", f"spacecraft.thrust.{a}") for a in axes])
    for src, dst in pairs:
        lines += ["[[connection]]", f'from = "{src}"', f'to = "{dst}"', ""]
    path = directory / "dragfree_system.toml"
    path.write_text("\n".join(lines))
    return path


def run_dragfree_fmu(cfg: DragFreeConfig, *, engine: str = "python", output: str | Path | None = None,
                     fmu_dir: str | Path | None = None, record_rate: float = 100.0,
                     traces: bool = False, system: str | Path | None = None, on_progress=None,
                     fmu_step: str = "block", block_samples: int | None = None,
                     timing: dict[str, float] | None = None) -> dict[str, Any]:
    """The loop as a pure FMU co-simulation: build the four FMUs (into ``fmu_dir``, default
    ``output/fmus`` or a temporary directory; ``fmu_step``, ``block_samples``: as
    :func:`build_dragfree_system` takes them, default here blocks of one control period),
    run them with ``engine`` (``python``: the harness, Gauss–Seidel; ``libcosim``: one step
    of delay per connection; ``system``: a system file written before by
    :func:`build_dragfree_system`, run instead, its step whatever it was built with), and
    summarise as :func:`run_dragfree` does (with ``traces``: the same arrays, the thrust at
    the control rate; ``on_progress(s)`` is called with the simulated seconds done).

    One sample a step: p is recorded at ``record_rate`` [Hz]. Blocks: p at every sample,
    the rest once a step. In the harness with blocks of one control period the FMUs make
    the library loop's calls in its order, and the summary's figures are
    :func:`run_dragfree`'s bit for bit (``tests/test_loop_blocks.py``; ``rows_lost`` and the
    timing aside). libcosim delays every connection by one step: with blocks, the plant
    sees the spacecraft's block, the estimator the plant's and the controller the
    estimator's one step later, three steps more latency in the loop than the library's
    (3 ms with one sample a step, 0.3 s with blocks of 0.1 s): smaller blocks bring it
    closer (``block_samples``). ``timing``, a dict, receives the engine's timings
    (:meth:`mgrs_fmu.fmi.host.master.Master.run`, :func:`mgrs_fmu.fmi.host.libcosim.run_libcosim`).
    """
    import tempfile

    from ..fmi.host.system import load_system

    if engine not in ("python", "libcosim"):
        raise ValueError(f"engine: expected 'python' or 'libcosim', got {engine!r}")
    check_duration(cfg)
    with tempfile.TemporaryDirectory(prefix="mgrs_dragfree_") as tmp:
        where = Path(fmu_dir) if fmu_dir else (Path(output) / "fmus" if output is not None else Path(tmp))
        system = load_system(system if system is not None else build_dragfree_system(
            cfg, where, fmu_step=fmu_step, block_samples=block_samples))
        plant = Plant(cfg.scenario, attitude_input=True)
        fs = plant.sample_rate
        block = round(system.step * fs)
        blocks = any(c == "spacecraft" and v.startswith("p_block.") for c, v in system.record)
        every = 1 if blocks else max(1, int(round(fs / record_rate)))
        if every * cfg.control_rate > fs:
            raise ValueError(f"record_rate: expected at least the control rate {cfg.control_rate:g} Hz, got {record_rate!r}")
        start = time.perf_counter()

        def tick(steps: int) -> None:
            if on_progress is not None:
                on_progress(steps * system.step)

        if engine == "python":
            from ..fmi.host.master import FmuComponent, Master

            parts = [FmuComponent(c["fmu"], c["name"], c["parameters"]) for c in system.components]
            series = Master(parts, system.connections).run(cfg.duration, system.step, record=system.record,
                                                           record_every=every, on_progress=tick, timing=timing)
        else:
            from ..fmi.host.libcosim import LibcosimFmu, run_libcosim

            parts = [LibcosimFmu(c["fmu"], c["name"], c["parameters"]) for c in system.components]
            series = run_libcosim(parts, system.connections, cfg.duration, system.step, record=system.record,
                                  record_every=every, on_progress=tick, timing=timing)
        wall = time.perf_counter() - start
    latency, loop = loop_design(cfg)
    if blocks:
        t_p, p_true, t_control, thrusts, clipped, series = _block_records(cfg, series, block, fs)
    else:
        t_p = series["time"]
        p_true = np.stack([series[f"spacecraft.p.{a}"] for a in "xyz"], axis=1)
        # The thrust applied over period k: the controller output just after t_k (it updates
        # in the step that starts on the period).
        t_control = np.arange(1, int(round(cfg.duration * cfg.control_rate))) / cfg.control_rate
        after = np.searchsorted(t_p, t_control + 1e-9, side="right")
        t_control = t_control[after < t_p.size]
        after = after[after < t_p.size]
        thrusts = np.stack([series[f"controller.thrust.{a}"][after] for a in "xyz"], axis=1)
        steps_clipped = series["spacecraft.saturated_steps"]
        clipped = t_p[np.flatnonzero(np.diff(steps_clipped, prepend=0) > 0)]  # to the record interval
    count = series["estimator.estimates"]
    new = np.flatnonzero(np.diff(count, prepend=0) > 0)  # points where a new row was out
    t_hat = series["estimator.estimate_time"][new]
    p_hat = np.stack([series[f"estimator.p_hat.{a}"][new] for a in "xyz"], axis=1)
    summary = _summarise(cfg, plant, loop, latency, t_p, p_true, t_hat, p_hat, thrusts, clipped, 0, wall)
    summary["engine"] = engine
    summary["fmu_step"] = "block" if blocks else "sample"
    summary["block_samples"] = block if blocks else 1
    summary["rows_missed_by_record"] = int(count[-1] - new.size)
    if traces:
        summary["traces"] = {"t_p": t_p, "p": p_true, "t_hat": t_hat, "p_hat": p_hat,
                             "t_control": t_control, "thrust": thrusts}
    if output is not None:
        summary["plots"] = _plots(Path(output), loop, linear_plant(cfg.spacecraft), summary.pop("_spectra"))
    else:
        summary.pop("_spectra")
    return summary


def _block_records(cfg: DragFreeConfig, series: dict[str, np.ndarray], block: int, fs: float):
    """From the records of a run in blocks of ``block`` samples (one row a step, the harness's
    first at t = 0 with no block yet): the sample times and p at every sample as
    :func:`run_dragfree` keeps them, the thrust at the control rate as it keeps it (the
    command of the controller step that used the rows of the period ending at t_k: the step
    ending at t_k when it is one period long, the step starting at t_k otherwise), the times
    a clipped command was computed, and the rows of the steps (t > 0)."""
    stepped = series["time"] > 0.5 * block / fs
    rows = {key: values[stepped] for key, values in series.items()}
    t_rec = rows["time"]
    p_true = np.concatenate([np.stack([rows[f"spacecraft.p_block.{a}[{j}]"] for a in "xyz"], axis=-1)
                             [:, None, :] for j in range(1, block + 1)], axis=1).reshape(-1, 3)
    t_p = np.arange(p_true.shape[0]) / fs
    period = 1.0 / cfg.control_rate
    ratio = round(period * fs / block)
    t_control = np.arange(1, round(cfg.duration * cfg.control_rate) + 1) / cfg.control_rate
    at = np.searchsorted(t_rec, t_control + (block / fs if ratio > 1 else 0.0) - 1e-9, side="left")
    t_control, at = t_control[at < t_rec.size], at[at < t_rec.size]
    thrusts = np.stack([rows[f"controller.thrust.{a}"][at] for a in "xyz"], axis=1)
    # a clipped command counts in the step that applies it, one period after it was computed
    applied = np.flatnonzero(np.diff(rows["spacecraft.saturated_steps"], prepend=0) > 0)
    clipped = t_rec[applied] - period
    return t_p, p_true, t_control, thrusts, clipped, rows


def _plots(out_dir: Path, loop, plant, spectra) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f, asd, fe, asd_err, floor, predicted_att = spectra
    out_dir.mkdir(parents=True, exist_ok=True)
    lg = loop_transfer(loop.discrete, plant, loop.dt, loop.delay)
    freq = np.logspace(-4, math.log10(0.45 / loop.dt), 400)
    resp = np.array([complex(lg(np.exp(2j * math.pi * fr * loop.dt))) for fr in freq])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.loglog(freq, np.abs(resp), color="tab:blue")
    ax1.axhline(1.0, color="0.5", lw=0.8)
    ax1.set_ylabel("|L|")
    ax1.set_title(f"loop with {loop.delay:.2f} s delay: GM {loop.margins['nominal']['gain_margin_db']:.1f} dB, "
                  f"PM {loop.margins['nominal']['phase_margin_deg']:.1f}°")
    phase = np.unwrap(np.angle(resp)) * 180 / math.pi
    # Shift by whole turns so that the phase at the gain crossover lies in (−360°, 0°]:
    # the phase margin is then its distance above the −180° line.
    at_crossover = phase[int(np.argmin(np.abs(np.abs(resp) - 1.0)))]
    phase -= 360.0 * math.ceil(at_crossover / 360.0)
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
