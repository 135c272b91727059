"""The Kalman filter's MC estimate against the sensor-noise floor, K = 12, streamed.

    python scenarios/kalman_mc.py [--duration 20000] [--seed N] [--output out/kalman_mc]

Streams ``scenarios/paper.toml`` with a shape realisation and spin rate the filter was not
developed on (shape seed 31, 9.618 Hz) through :class:`estimators.kalman.KalmanEstimator`
in chunks. The truth p(t − delay) goes through the estimator's own output filter (flat to
1 Hz within 1e-5; what a noiseless estimate shows), and the log-spaced ASD of the error is
divided by the floor 3 pm/√Hz·√diag((SᵀS)⁻¹) per decade from 0.1 mHz (or 10/T) to 1 Hz,
with its 1σ statistical uncertainty. The NEES of p over rows one filter length apart is
given with its 95% band. Writes ``kalman_mc.png``; prints a one-line JSON summary last
(``asd_ratio_to_floor_max``, ``asd_ratio_to_floor_min``, ``nees_p``, ``real_time_factor``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators.fir import DelayedDecimator  # noqa: E402
from estimators.kalman import KalmanEstimator  # noqa: E402
from estimators.metrics import asd_log, asd_ratio_by_decade, mc_noise_floor_asd, nees, nees_band  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper.toml"


def _print_report(s) -> None:
    """Print the figures of :func:`run`."""
    for a, axis in enumerate(s["decades"]):
        cells = ", ".join(f"{d['f_low']:.2g}-{d['f_high']:.2g} Hz {d['ratio']:.3f}±{d['ratio_std']:.3f}" for d in axis)
        print(f"axis {'xyz'[a]}: {cells}")
    print(f"NEES p {s['nees_p']:.2f} (95% band {s['nees_p_band'][0]:.2f}-{s['nees_p_band'][1]:.2f}, "
          f"{s['nees_p_samples']} samples); {s['real_time_factor']:.0f}x real time")


@reporting(_print_report)
def run(*, duration: float = 20000.0, seed: int | None = None, output: str | Path = "out/kalman_mc",
        scenario_path: str | Path = SCENARIO, chunk_seconds: float = 100.0, settle: float = 10.0) -> dict[str, object]:
    """Stream plant → Kalman filter; return the summary (and write the plot)."""
    scenario = load_scenario(scenario_path).replace("testmass", shape_seed=31).replace("spin", frequency=9.618)
    scenario = scenario.replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    plant = Plant(scenario)
    fs = plant.sample_rate
    est = KalmanEstimator(fs, plant.sensor_direction, delay=plant.readout_delay)
    rows, ref, wall = _stream(plant, est, int(round(duration * fs)), int(round(chunk_seconds * fs)))
    p_hat = np.concatenate([r.p for r in rows])
    cov = np.concatenate([r.p_covariance for r in rows])
    t = np.concatenate([r.time for r in rows])
    m = min(p_hat.shape[0], ref.shape[0])
    err_all = p_hat[:m] - ref[:m]
    use = t[:m] > settle
    err = err_all[use] - err_all[use].mean(axis=0)
    rate = fs / est.decimation
    floor = mc_noise_floor_asd(plant.sensor_direction, scenario.sensors.noise_asd)
    f_lo = max(1e-4, 10.0 / duration)
    f, asd, n_avg = asd_log(err, rate, f_min=f_lo, f_max=0.5 * rate)
    per_axis = [asd_ratio_by_decade(f, asd[:, a], floor[a], n_avg, f_min=f[0], f_max=1.0) for a in range(3)]
    ratios = [d["ratio"] for axis in per_axis for d in axis]
    stride = int(math.ceil(est.output_filter.size / est.decimation))
    sel = np.flatnonzero(use)[::stride]
    e = nees(err_all[sel] - err_all[use].mean(axis=0), cov[:m][sel])
    band = nees_band(3, e.size)
    _plot(Path(output), f, asd, floor[0], plant.n_sensors, duration)
    return {
        "scenario": str(scenario_path),
        "duration_s": duration,
        "sensors": plant.n_sensors,
        "floor_m_rthz": [float(x) for x in floor],
        "asd_ratio_to_floor_max": float(max(ratios)),
        "asd_ratio_to_floor_min": float(min(ratios)),
        "decades": [[{k: float(v) for k, v in d.items()} for d in axis] for axis in per_axis],
        "nees_p": float(e.mean()),
        "nees_p_band": [float(band[0]), float(band[1])],
        "nees_p_samples": int(e.size),
        "real_time_factor": duration / wall,
    }


def _stream(plant: Plant, est: KalmanEstimator, n_total: int, n_chunk: int) -> tuple[list, np.ndarray, float]:
    """``n_total`` samples of ``plant`` through ``est`` in chunks of ``n_chunk``: the estimator's
    rows, the truth p(t − delay) through its output filter at the rows [m] (from the first
    chunk, once the filter is known after acquisition), and the estimator's time [s]."""
    truth = None
    rows, refs = [], []
    done = 0
    wall = 0.0
    pending_p: list[np.ndarray] = []
    while done < n_total:
        n = min(n_chunk, n_total - done)
        chunk = plant.step(n)
        start = time.perf_counter()
        out = est.step(chunk.z)
        wall += time.perf_counter() - start
        if truth is None and est.output_filter.size > 1:  # the output filter is known after acquisition
            truth = DelayedDecimator(est.output_filter, est.decimation, 3, plant.readout_delay * plant.sample_rate)
            for p in pending_p:
                refs.append(truth.push(p)[1])
            pending_p = []
        if truth is None:
            pending_p.append(chunk.p)
        else:
            refs.append(truth.push(chunk.p)[1])
        rows.append(out)
        done += n
    return rows, np.concatenate(refs), wall


def _plot(out_dir: Path, f: np.ndarray, asd: np.ndarray, floor: float, n_sensors: int, duration: float) -> None:
    """``kalman_mc.png``: the error's ASD per axis against the floor."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for a, name in enumerate("xyz"):
        ax.loglog(f, asd[:, a], lw=0.8, label=f"p̂ − p, {name}")
    ax.loglog(f, np.full_like(f, floor), "k-", lw=1.2, label="sensor-noise floor")
    ax.axvline(1.0, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("ASD [m/√Hz]")
    ax.set_title(f"Kalman-filter MC error, K = {n_sensors}, {duration:g} s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "kalman_mc.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20000.0)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--output", default="out/kalman_mc")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, seed=args.seed, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
