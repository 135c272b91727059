"""Spin frequency of the Kalman filter against the Cramér–Rao bound, over noise seeds.

    python scenarios/kalman_spin.py [--seeds 20] [--checkpoints 20,100,1000]
                                    [--spin-down 0] [--output out/kalman_spin]

Six sensors as the paper's Fig. 4 (``scenarios/paper_six_sensors.toml``), with a shape
realisation and spin rate the filter was not developed on (shape seed 23, 10.4411 Hz).
Each seed is one noise realisation of the whole run; at every checkpoint T the RMS over
seeds of f̂ − f is compared with the bound for T seconds of data, computed from the data
(harmonic amplitudes and the noise at each harmonic, :func:`estimators.metrics.harmonic_information`,
first 20 s, true phase), and the NEES of the stated σ with its 95% χ² band. The batch
least-squares reference runs on the first 20 s of the same data. ``--spin-down R`` adds a
constant rate R [Hz/s] (e.g. -1e-10): then the error is also given relative to the stated
σ over time, and the estimated rate. Writes ``kalman_spin.png``; prints a JSON line last.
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

from estimators.batch_ls import BatchLSEstimator  # noqa: E402
from estimators.kalman import KalmanEstimator  # noqa: E402
from estimators.metrics import harmonic_information, nees_band, spin_frequency_crlb  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402
from mgrs_fmu.runs.plots import save_figure  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper_six_sensors.toml"


def _print_report(s) -> None:
    """Print the figures of :func:`run`."""
    for r in s["checkpoints"]:
        print(f"T = {r['time_s']:g} s: RMS {r['rms_error_hz']:.3g} Hz = {r['crlb_ratio']:.2f} x bound "
              f"{r['crlb_hz']:.3g} Hz; NEES {r['nees_spin']:.2f} (band {r['nees_band'][0]:.2f}-{r['nees_band'][1]:.2f}); "
              f"mean error/σ {r['mean_error_over_std']:+.2f}; P(drift) {r['drift_probability_mean']:.2f}; "
              f"{r['crlb_white_ratio']:.2f} x the white-noise bound")
    print(f"batch LS at 20 s: RMS {s['ls_rms_error_20s_hz']:.3g} Hz = {s['ls_crlb_ratio_20s']:.0f} x bound")


@reporting(_print_report)
def run(*, seeds: int = 20, checkpoints: tuple[float, ...] = (20.0, 100.0, 1000.0), spin_down: float = 0.0,
        output: str | Path = "out/kalman_spin", scenario_path: str | Path = SCENARIO,
        first_seed: int = 1000) -> dict[str, object]:
    """Run the Monte Carlo; return the summary (and write the plot)."""
    base = load_scenario(scenario_path).replace("testmass", shape_seed=23)
    base = base.replace("spin", frequency=10.4411, frequency_drift=float(spin_down))
    duration = max(checkpoints) + 1.0
    runs = [_one_seed(base.replace("simulation", seed=first_seed + s, duration=duration), checkpoints, s == 0)
            for s in range(seeds)]
    err, std, drift, drift_std, prob = (np.array([r[k] for r in runs]) for k in ("err", "std", "drift", "drift_std",
                                                                                 "prob"))
    bound = runs[0]["bound"]
    f0 = float(base.spin.frequency)
    rows = []
    lo, hi = nees_band(1, seeds)
    for c, t in enumerate(checkpoints):
        rms = float(np.sqrt(np.mean(err[:, c] ** 2)))
        b = float(bound.bound(t))
        rows.append({
            "time_s": t, "rms_error_hz": rms, "crlb_hz": b, "crlb_ratio": rms / b,
            "rel_error_rms": rms / f0, "mean_error_hz": float(err[:, c].mean()),
            "mean_error_over_std": float(np.mean(err[:, c] / std[:, c])),
            "stated_std_rms_hz": float(np.sqrt(np.mean(std[:, c] ** 2))),
            "nees_spin": float(np.mean((err[:, c] / std[:, c]) ** 2)), "nees_band": [lo, hi],
            "drift_probability_mean": float(prob[:, c].mean()),
            "drift_hz_s_mean": float(drift[:, c].mean()), "drift_std_hz_s": float(np.mean(drift_std[:, c])),
        })
    # The white-noise bound of numbers.md (σ = ASD·√(fs/2) at every harmonic), for reference.
    fs = float(bound.sample_rate)
    sigma = base.sensors.noise_asd * math.sqrt(0.5 * fs)
    for r in rows:
        white = spin_frequency_crlb(bound.amplitudes, sigma, int(round(r["time_s"] * fs)), fs)
        r["crlb_white_hz"] = white
        r["crlb_white_ratio"] = r["rms_error_hz"] / white
    b20 = float(bound.bound(20.0))
    ls_rms = float(np.sqrt(np.mean(np.array([r["ls_err"] for r in runs]) ** 2)))
    _plot(Path(output), [r["curve"] for r in runs], bound, rows, checkpoints, f0, duration)
    return {
        "seeds": seeds, "spin_frequency_hz": f0, "spin_down_hz_s": spin_down, "checkpoints": rows,
        "crlb_ratio_20s": next((r["crlb_ratio"] for r in rows if r["time_s"] == 20.0), None),
        "ls_rms_error_20s_hz": ls_rms, "ls_crlb_ratio_20s": ls_rms / b20,
        "real_time_factor": seeds * duration / sum(r["wall"] for r in runs),
    }


def _one_seed(scenario, checkpoints: tuple[float, ...], with_bound: bool) -> dict[str, object]:
    """One noise seed: the filter's spin error, stated σ, drift and its probability at the
    checkpoints, the batch-LS error at 20 s, the error curve, the filter's time [s] and, with
    ``with_bound``, the Cramér–Rao bound from the first 20 s of the data."""
    plant = Plant(scenario)
    fs = plant.sample_rate
    chunk = plant.step(int(round(scenario.simulation.duration * fs)))
    delay = plant.readout_delay
    est = KalmanEstimator(fs, plant.sensor_direction, delay=delay)
    start = time.perf_counter()
    out = est.step(chunk.z)
    wall = time.perf_counter() - start
    idx = np.clip(np.round((out.time + delay) * fs).astype(int), 0, chunk.z.shape[0] - 1)
    f_true = chunk.spin_frequency[idx]
    at = [int(np.argmin(np.abs(out.time - t))) for t in checkpoints]
    ls = BatchLSEstimator(fs, plant.sensor_direction, delay=delay).step(chunk.z[: int(20 * fs)])
    n = int(20 * fs)
    return {
        "err": [out.spin_frequency[i] - f_true[i] for i in at], "std": [out.spin_frequency_std[i] for i in at],
        "drift": [out.extras["spin_drift"][i] for i in at], "drift_std": [out.extras["spin_drift_std"][i] for i in at],
        "prob": [out.extras["drift_probability"][i] for i in at],
        "ls_err": ls.spin_frequency[-1] - chunk.spin_frequency[int(19.5 * fs)],
        "curve": (out.time, np.abs(out.spin_frequency - f_true), out.spin_frequency_std), "wall": wall,
        "bound": harmonic_information(chunk.z[:n], np.unwrap(chunk.spin_phase[:n]), fs,
                                      float(chunk.spin_frequency[0])) if with_bound else None,
    }


def _plot(out_dir: Path, curves: list, bound, rows: list[dict], checkpoints: tuple[float, ...], f0: float,
          duration: float) -> None:
    """``kalman_spin.png``: five seeds' relative errors, the stated σ, the bound, the RMS."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (t, e, sd) in enumerate(curves[:5]):
        ax.loglog(t, e / f0, lw=0.5, color="C0", alpha=0.6, label="|f̂ − f|/f, five seeds" if k == 0 else None)
    ax.loglog(curves[0][0], curves[0][2] / f0, "C1--", lw=1.0, label="stated σ/f")
    tt = np.logspace(0.5, math.log10(duration), 100)
    ax.loglog(tt, bound.bound(tt) / f0, "k-", lw=1.2, label="Cramér–Rao bound")
    ax.loglog([t for t in checkpoints], [r["rms_error_hz"] / f0 for r in rows], "ko", mfc="none",
              label=f"RMS over {len(curves)} seeds")
    save_figure(fig, ax, out_dir / "kalman_spin.png", "time [s]", "relative spin-frequency error")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--checkpoints", default="20,100,1000")
    parser.add_argument("--spin-down", type=float, default=0.0)
    parser.add_argument("--output", default="out/kalman_spin")
    args = parser.parse_args(argv)
    checkpoints = tuple(float(x) for x in args.checkpoints.split(","))
    s = run(seeds=args.seeds, checkpoints=checkpoints, spin_down=args.spin_down, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
