"""The drag-free loop closed through the Kalman filter (``mgrs dragfree``).

A drag-free file (TOML)::

    plant_scenario = "paper.toml"   # the plant's scenario, relative to this file
    duration = 10000.0              # s
    seed = 1                        # plant noise; the spacecraft disturbances use seed + 1000
    spin_frequency = 10.0037        # Hz, instead of the plant scenario's

    [spacecraft]                    # models.spacecraft.SpacecraftParameters fields
    mass = 480.0

    [loop]
    crossover = 0.1                 # Hz
    block = 0.1                     # s, the Kalman filter's phase-measurement block
    attenuation = 60.0              # dB, its output filter
    output_rate = 10.0              # Hz, the filter's rows = the control rate

Each control period (1/output_rate): the spacecraft disturbances and the thrust held over
the period move p (``models.spacecraft.RelativeMotion``, exact ZOH at the sample rate); the
plant turns p into sensor samples; the filter returns its rows; the controller designed by
``models.dragfree.design`` for the filter's latency (output-filter half-length plus one
block) steps once per row and the last command, limited to ±thrust_max, is held until the
next row. This module only wires library objects together.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from estimators.kalman import KalmanConfig, KalmanEstimator, output_filter_taps
from estimators.metrics import asd_log
from models.dragfree import _loop, design
from models.plant import Plant
from models.scenario import Scenario, load_scenario
from models.spacecraft import RelativeMotion, SpacecraftDisturbances, SpacecraftParameters, linear_plant, saturate

__all__ = ["DragFreeConfig", "format_report", "load_dragfree", "run_dragfree"]

_LOOP_KEYS = {"crossover", "block", "attenuation", "output_rate"}


@dataclass
class DragFreeConfig:
    """What :func:`run_dragfree` runs (see the module notes)."""

    scenario: Scenario
    duration: float = 10000.0
    spacecraft: SpacecraftParameters = field(default_factory=SpacecraftParameters)
    crossover: float = 0.1
    block: float = 0.1
    attenuation: float = 60.0
    output_rate: float = 10.0


def load_dragfree(path: str | Path) -> DragFreeConfig:
    """Read a drag-free file; unknown keys and bad values name the key and what is expected."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML: {error}") from None
    top = {"plant_scenario", "duration", "seed", "spin_frequency", "spacecraft", "loop"}
    unknown = sorted(set(data) - top)
    if unknown:
        raise ValueError(f"{path}: unknown key {unknown[0]!r}; expected one of {', '.join(sorted(top))}")
    plant_file = data.get("plant_scenario")
    if not isinstance(plant_file, str):
        raise ValueError(f"{path}: plant_scenario: expected the path of a scenario TOML, got {plant_file!r}")
    scenario = load_scenario((path.parent / plant_file).resolve())
    if "seed" in data:
        scenario = scenario.replace("simulation", seed=int(data["seed"]))
    if "spin_frequency" in data:
        scenario = scenario.replace("spin", frequency=float(data["spin_frequency"]))
    sc_fields = {f.name for f in fields(SpacecraftParameters)}
    sc = data.get("spacecraft", {})
    bad = sorted(set(sc) - sc_fields)
    if bad:
        raise ValueError(f"{path}: spacecraft.{bad[0]}: unknown key; expected one of {', '.join(sorted(sc_fields))}")
    loop = data.get("loop", {})
    bad = sorted(set(loop) - _LOOP_KEYS)
    if bad:
        raise ValueError(f"{path}: loop.{bad[0]}: unknown key; expected one of {', '.join(sorted(_LOOP_KEYS))}")
    duration = data.get("duration", 10000.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not duration > 0:
        raise ValueError(f"{path}: duration: expected a number > 0 s, got {duration!r}")
    if "srp_direction" in sc:
        sc["srp_direction"] = tuple(sc["srp_direction"])
    return DragFreeConfig(scenario, float(duration), SpacecraftParameters(**sc), **{k: float(v) for k, v in loop.items()})


def run_dragfree(cfg: DragFreeConfig, *, output: str | Path | None = None) -> dict[str, Any]:
    """Run the closed loop; return the summary; with ``output``, write ``bode.png`` (loop
    gain and phase with the margins) and ``residual_asd.png`` (against 3 nm/√Hz)."""
    scenario = cfg.scenario
    plant = Plant(scenario)
    fs = plant.sample_rate
    sc = cfg.spacecraft
    config = KalmanConfig(block_duration=cfg.block, acquisition_duration=3.0, attenuation=cfg.attenuation,
                          output_rate=cfg.output_rate)
    delay_aa = plant.antialias.group_delay_at_dc() if plant.antialias else 0.0
    est = KalmanEstimator(fs, plant.sensor_directions, config=config, delay=delay_aa)
    rate = config.output_rate
    chunk = int(round(fs / rate))
    taps = output_filter_taps(fs, config, scenario.spin.frequency)
    latency = 0.5 * (taps.size - 1) / fs + cfg.block
    loop = design(sc, control_rate=rate, delay=latency, crossover=cfg.crossover)
    ctrl = loop.to_controller()
    motion = RelativeMotion(sc, fs)
    disturbances = SpacecraftDisturbances(sc, fs, seed=scenario.simulation.seed + 1000)
    n_steps = int(round(cfg.duration * rate))
    thrust = np.zeros(3)
    # Before the filter has rows the controller has no measurement: it holds zero thrust.
    p_true, p_hat, t_hat, thrusts, saturated = [], [], [], [], False
    start = time.perf_counter()
    for _ in range(n_steps):
        force, a_tm = disturbances.draw(chunk)
        p = motion.step(a_tm - (thrust[None, :] + force) / sc.mass)
        p_true.append(p)
        out = est.step(plant.step(chunk, p=p).z)
        if out.time.size:
            p_hat.append(out.p)
            t_hat.append(out.time)
            command = np.zeros(3)
            for row in out.p:  # one controller step per row; the last command is applied
                command = ctrl.step(row)
            thrust, hit = saturate(command, sc.thrust_max)
            saturated |= hit
        thrusts.append(thrust.copy())
    wall = time.perf_counter() - start
    p_true = np.concatenate(p_true)
    p_hat, t_hat = np.concatenate(p_hat), np.concatenate(t_hat)
    thrusts = np.array(thrusts)
    settle = min(200.0, 0.2 * cfg.duration)
    t = np.arange(p_true.shape[0]) / fs
    resid = p_true[t > settle][::chunk]  # the residual at the control rate
    f, asd, _ = asd_log(resid - resid.mean(axis=0), rate, f_min=1e-3, f_max=0.5 * rate)
    band = (f >= 1e-3) & (f <= 3e-2)
    truth_at_rows = np.stack([np.interp(t_hat, t - delay_aa, p_true[:, a]) for a in range(3)], axis=1)
    err = p_hat[t_hat > settle] - truth_at_rows[t_hat > settle]
    late = thrusts[int(settle * rate):]
    summary = {
        "duration_s": cfg.duration, "crossover_hz": cfg.crossover, "block_s": cfg.block, "latency_s": latency,
        "gain_margin_db": loop.margins["nominal"]["gain_margin_db"],
        "phase_margin_deg": loop.margins["nominal"]["phase_margin_deg"],
        "margins_mass_x0.5": loop.margins["mass_x0.5"], "margins_mass_x1.5": loop.margins["mass_x1.5"],
        "residual_rms_m": [float(v) for v in resid.std(axis=0)],
        "residual_asd_max_1_30mHz_m_rthz": [float(v) for v in asd[band].max(axis=0)] if band.any() else None,
        "measurement_error_rms_m": [float(v) for v in (err - err.mean(axis=0)).std(axis=0)],
        "thrust_min_n": [float(v) for v in late.min(axis=0)], "thrust_max_n": [float(v) for v in late.max(axis=0)],
        "thrust_saturated": bool(saturated), "real_time_factor": cfg.duration / wall,
    }
    if output is not None:
        out_dir = Path(output)
        out_dir.mkdir(parents=True, exist_ok=True)
        _plots(out_dir, loop, linear_plant(sc), f, asd)
        summary["plots"] = [str(out_dir / "bode.png"), str(out_dir / "residual_asd.png")]
    return summary


def _plots(out_dir: Path, loop, plant, f: np.ndarray, asd: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lg = _loop(loop.discrete, plant, loop.dt, loop.delay)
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
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("ASD [m/√Hz]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "residual_asd.png", dpi=120)
    plt.close(fig)


def format_report(s: dict[str, Any]) -> str:
    """The summary of :func:`run_dragfree` as text lines."""
    lines = [f"margins: {s['gain_margin_db']:.1f} dB, {s['phase_margin_deg']:.1f} deg (latency {s['latency_s']:.2f} s; "
             f"mass x0.5 stable: {s['margins_mass_x0.5']['stable']}, x1.5: {s['margins_mass_x1.5']['stable']})",
             "residual RMS [nm]: " + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_rms_m"])]
    if s["residual_asd_max_1_30mHz_m_rthz"]:
        lines.append("residual ASD max 1-30 mHz [nm/sqrt(Hz)]: "
                     + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_asd_max_1_30mHz_m_rthz"]))
    lines.append("measurement error RMS [pm]: " + ", ".join(f"{v * 1e12:.3g}" for v in s["measurement_error_rms_m"]))
    lines.append("thrust [uN]: " + ", ".join(f"{lo * 1e6:.3g}..{hi * 1e6:.3g}"
                                              for lo, hi in zip(s["thrust_min_n"], s["thrust_max_n"]))
                 + f"; saturated: {s['thrust_saturated']}; {s['real_time_factor']:.0f}x real time")
    return "\n".join(lines)
