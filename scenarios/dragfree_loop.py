"""The drag-free loop closed through the Kalman filter, in Python (first version).

    python scenarios/dragfree_loop.py [--duration 2000] [--crossover 0.1] [--block 0.1]
                                      [--seed N] [--output out/dragfree_loop]

``scenarios/paper.toml`` (K = 12) with the MC motion p produced by the loop instead of the
scenario's residual: the spacecraft (``models.spacecraft``: 480 kg, SRP, thruster and TM
acceleration noise, parasitic stiffness) moves relative to the TM; the plant turns p into
sensor samples; the Kalman filter (phase-measurement blocks of ``--block`` s, 10 Hz rows)
estimates p̂; the controller designed by ``models.dragfree.design`` for the filter's
latency (block + output-filter half-length) commands thrust at 10 Hz, held between rows and
limited to ±100 µN per axis. Prints the loop margins, the residual p RMS and ASD in 1–30 mHz,
the measurement error p̂ − p, the thrust range; JSON last. Attitude jitter, the batch
estimator in the loop and the FMU version are not in this first version.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators.kalman import KalmanConfig, KalmanEstimator  # noqa: E402
from estimators.metrics import asd_log  # noqa: E402
from models.dragfree import design  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario import load_scenario  # noqa: E402
from models.spacecraft import RelativeMotion, SpacecraftDisturbances, SpacecraftParameters, saturate  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper.toml"


def run(*, duration: float = 2000.0, crossover: float = 0.1, block: float = 0.1, seed: int | None = None,
        attenuation: float = 60.0, output: str | Path = "out/dragfree_loop") -> dict[str, object]:
    scenario = load_scenario(SCENARIO).replace("testmass", shape_seed=31).replace("spin", frequency=9.618)
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    plant = Plant(scenario)
    fs = plant.sample_rate
    sc = SpacecraftParameters()
    config = KalmanConfig(block_duration=block, acquisition_duration=3.0, attenuation=attenuation)
    delay_aa = plant.antialias.group_delay_at_dc() if plant.antialias else 0.0
    est = KalmanEstimator(fs, plant.sensor_directions, config=config, delay=delay_aa)
    rate = config.output_rate
    chunk = int(round(fs / rate))
    # Latency of a row behind the data it describes: FIR half-length, plus up to one block.
    fir_half = _fir_half_length(fs, config, scenario.spin.frequency)
    latency = fir_half + block
    loop = design(sc, control_rate=rate, delay=latency, crossover=crossover)
    ctrl = loop.to_controller()
    motion = RelativeMotion(sc, fs)
    disturbances = SpacecraftDisturbances(sc, fs, seed=scenario.simulation.seed + 1000)
    n_steps = int(round(duration * rate))
    thrust = np.zeros(3)
    # Before the filter has rows the controller has no measurement: it holds zero thrust.
    p_true, p_hat, t_hat, thrusts, saturated = [], [], [], [], False
    start = time.perf_counter()
    for _ in range(n_steps):
        force, a_tm = disturbances.draw(chunk)
        accel = a_tm - (thrust[None, :] + force) / sc.mass
        p = motion.step(accel)
        p_true.append(p)
        out = est.step(plant.step(chunk, p=p).z)
        if out.time.size:
            p_hat.append(out.p)
            t_hat.append(out.time)
            command = np.zeros(3)
            for row in out.p:  # one controller step per row, the last command is applied
                command = ctrl.step(row)
            thrust, hit = saturate(command + _srp_feedforward(sc), sc.thrust_max)
            saturated |= hit
        thrusts.append(thrust.copy())
    wall = time.perf_counter() - start
    p_true = np.concatenate(p_true)
    p_hat = np.concatenate(p_hat)
    t_hat = np.concatenate(t_hat)
    thrusts = np.array(thrusts)
    settle = min(200.0, 0.2 * duration)
    t = np.arange(p_true.shape[0]) / fs
    keep = t > settle
    resid = p_true[keep][::chunk]  # 10 Hz samples of the residual
    f, asd, _ = asd_log(resid - resid.mean(axis=0), rate, f_min=1e-3, f_max=0.5 * rate)
    band = (f >= 1e-3) & (f <= 3e-2)
    truth_at_rows = np.stack([np.interp(t_hat, t - delay_aa, p_true[:, a]) for a in range(3)], axis=1)
    use = t_hat > settle
    err = p_hat[use] - truth_at_rows[use]
    summary = {
        "duration_s": duration, "crossover_hz": crossover, "block_s": block, "latency_s": latency,
        "gain_margin_db": loop.margins["nominal"]["gain_margin_db"],
        "phase_margin_deg": loop.margins["nominal"]["phase_margin_deg"],
        "margins_mass_x0.5": loop.margins["mass_x0.5"], "margins_mass_x1.5": loop.margins["mass_x1.5"],
        "residual_rms_m": [float(v) for v in resid.std(axis=0)],
        "residual_asd_max_1_30mHz_m_rthz": [float(v) for v in asd[band].max(axis=0)] if band.any() else None,
        "measurement_error_rms_m": [float(v) for v in (err - err.mean(axis=0)).std(axis=0)],
        "thrust_min_n": [float(v) for v in thrusts[int(settle * rate):].min(axis=0)],
        "thrust_max_n": [float(v) for v in thrusts[int(settle * rate):].max(axis=0)],
        "thrust_saturated": bool(saturated),
        "real_time_factor": duration / wall,
    }
    Path(output).mkdir(parents=True, exist_ok=True)
    return summary


def _srp_feedforward(sc: SpacecraftParameters) -> np.ndarray:
    """No feed-forward: the integrator of the controller takes the mean solar pressure."""
    return np.zeros(3)


def _fir_half_length(fs: float, config: KalmanConfig, spin_frequency: float) -> float:
    from estimators._fir import lowpass

    stop = min(spin_frequency, config.output_rate) - config.band_edge
    return 0.5 * (lowpass(fs, config.band_edge, stop, config.attenuation).size - 1) / fs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2000.0)
    parser.add_argument("--crossover", type=float, default=0.1)
    parser.add_argument("--block", type=float, default=0.1)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--output", default="out/dragfree_loop")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, crossover=args.crossover, block=args.block, seed=args.seed, output=args.output)
    print(f"margins: {s['gain_margin_db']:.1f} dB, {s['phase_margin_deg']:.1f} deg (latency {s['latency_s']:.2f} s)")
    print("residual RMS [nm]: " + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_rms_m"]))
    if s["residual_asd_max_1_30mHz_m_rthz"]:
        print("residual ASD max 1-30 mHz [nm/rtHz]: " + ", ".join(f"{v * 1e9:.3g}" for v in s["residual_asd_max_1_30mHz_m_rthz"]))
    print("measurement error RMS [pm]: " + ", ".join(f"{v * 1e12:.3g}" for v in s["measurement_error_rms_m"]))
    print(f"thrust saturated: {s['thrust_saturated']}; {s['real_time_factor']:.0f}x real time")
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
