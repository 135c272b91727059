"""Sensor-noise-limited MC estimate: ASD of p̂ − p against the floor, K = 12.

    python scenarios/mc_floor.py [--duration 20000] [--seed N] [--output out/mc_floor]
                                 [--compare-harmonics]

Streams ``scenarios/paper.toml`` (spin set to 10.0037 Hz, not commensurate with the
sampling) through the batch least-squares estimator in chunks (nothing is kept but the
per-batch results), and compares p̂ with the truth averaged over the same batch windows,
shifted by the anti-alias group delay the estimator corrects for. The log-spaced ASD of the
error is divided by the floor 3 pm/√Hz·√diag((SᵀS)⁻¹) per decade from 0.1 mHz to 0.5 Hz,
with its 1σ statistical uncertainty. ``--compare-harmonics`` runs a second estimator that
fits only the harmonics below the anti-alias cut-off, to show what the lines between the
cut-off and Nyquist leak. Writes ``mc_floor.png``; prints a one-line JSON summary last
(``asd_ratio_to_floor_max``: the largest per-decade ratio).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators.batch_ls import BatchLSConfig, BatchLSEstimator  # noqa: E402
from estimators.metrics import asd_log, asd_ratio_by_decade, mc_noise_floor_asd  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper.toml"


class _DelayedBatchMean:
    """Batch means of the truth p(t − delay), streamed chunk by chunk."""

    def __init__(self, batch: int, delay_samples: float) -> None:
        self.batch = batch
        self.shift = delay_samples
        self.tail = np.zeros((0, 3))
        self.start = 0  # index of the first sample of self.tail
        self.pending = np.zeros((0, 3))

    def feed(self, p: np.ndarray) -> np.ndarray:
        keep = int(math.ceil(self.shift)) + 1
        data = np.concatenate([self.tail, p])
        first = self.start
        idx = np.arange(first + self.tail.shape[0], first + data.shape[0]) - self.shift
        pos = idx - first
        lo = np.floor(pos).astype(int)
        frac = pos - lo
        valid = lo >= 0
        shifted = np.full((p.shape[0], 3), np.nan)
        shifted[valid] = (data[lo[valid]] * (1 - frac[valid])[:, None] + data[np.minimum(lo[valid] + 1, data.shape[0] - 1)]
                          * frac[valid][:, None])
        # Before the record starts the truth is not known: hold the first value.
        shifted[~valid] = p[0]
        self.tail = data[-keep:]
        self.start = first + data.shape[0] - keep
        self.pending = np.concatenate([self.pending, shifted])
        n = self.pending.shape[0] // self.batch
        out = self.pending[: n * self.batch].reshape(n, self.batch, 3).mean(axis=1)
        self.pending = self.pending[n * self.batch:]
        return out


def run(*, duration: float = 20000.0, seed: int | None = None, output: str | Path = "out/mc_floor",
        compare_harmonics: bool = False, show: bool = False, scenario_path: str | Path = SCENARIO,
        chunk_seconds: float = 100.0) -> dict[str, object]:
    """Stream plant → estimator(s); return the summary (and write the plot)."""
    scenario = load_scenario(scenario_path).replace("spin", frequency=10.0037)
    scenario = scenario.replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    plant = Plant(scenario)
    fs = plant.sample_rate
    estimators = _estimators(plant, compare_harmonics)
    p_hat, truth_mean = _stream(plant, estimators, int(round(duration * fs)), int(round(chunk_seconds * fs)))
    floor = mc_noise_floor_asd(plant.sensor_direction, scenario.sensors.noise_asd)
    batch_rate = 1.0 / estimators["all_below_nyquist"].block_duration
    results, spectra = {}, {}
    for name, est_p in p_hat.items():
        results[name], spectra[name] = _figures(est_p, truth_mean, floor, batch_rate)
    main_result = results["all_below_nyquist"]
    summary = {
        "scenario": str(scenario_path),
        "duration_s": duration,
        "sensors": plant.n_sensors,
        "floor_m_rthz": [float(x) for x in floor],
        "asd_ratio_to_floor_max": main_result["asd_ratio_to_floor_max"],
        "peak_ratio_above_10mHz": main_result["peak_ratio_above_10mHz"],
        "decades": [[{k: float(v) for k, v in d.items()} for d in axis] for axis in main_result["decades"]],
    }
    if "below_cutoff" in results:
        summary["below_cutoff_asd_ratio_to_floor_max"] = results["below_cutoff"]["asd_ratio_to_floor_max"]
        summary["below_cutoff_peak_ratio_above_10mHz"] = results["below_cutoff"]["peak_ratio_above_10mHz"]
    summary["plot"] = str(_plot(Path(output), spectra, floor, plant.n_sensors, duration, show))
    return summary


def _estimators(plant: Plant, compare_harmonics: bool) -> dict[str, BatchLSEstimator]:
    """The batch-LS estimator of every harmonic below Nyquist and, with ``compare_harmonics``
    and a filter, one of the harmonics below the anti-alias cut-off only."""
    fs, delay = plant.sample_rate, plant.readout_delay
    estimators = {"all_below_nyquist": BatchLSEstimator(fs, plant.sensor_direction, delay=delay)}
    if compare_harmonics and plant.antialias.enabled:
        n_cut = int(math.floor(plant.antialias.cutoff / plant.scenario.spin.frequency))
        estimators["below_cutoff"] = BatchLSEstimator(
            fs, plant.sensor_direction, delay=delay, config=BatchLSConfig(n_harmonics=n_cut))
    return estimators


def _stream(plant: Plant, estimators: dict[str, BatchLSEstimator], n_total: int,
            n_chunk: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``n_total`` samples through the estimators in chunks: each one's p̂ per batch, and the
    truth p(t − delay) averaged over the same batches [m]."""
    first = next(iter(estimators.values()))
    truth = _DelayedBatchMean(first.batch_samples, plant.readout_delay * plant.sample_rate)
    p_hat: dict[str, list] = {k: [] for k in estimators}
    p_true = []
    done = 0
    while done < n_total:
        n = min(n_chunk, n_total - done)
        chunk = plant.step(n)
        for name, est in estimators.items():
            p_hat[name].append(est.step(chunk.z).p)
        p_true.append(truth.feed(chunk.p))
        done += n
    return {k: np.concatenate(v) for k, v in p_hat.items()}, np.concatenate(p_true)


def _figures(est_p: np.ndarray, truth_mean: np.ndarray, floor: np.ndarray,
             batch_rate: float) -> tuple[dict[str, object], tuple[np.ndarray, np.ndarray]]:
    """One estimator's error ASD over the floor per decade, its largest single-frequency
    ratio above 10 mHz and RMS; and its spectrum (f, ASD)."""
    m = min(est_p.shape[0], truth_mean.shape[0])
    err = est_p[:m] - truth_mean[:m]
    err = err[10:]  # the first batches run on the acquisition estimate of the spin
    f, asd, n_avg = asd_log(err, batch_rate, f_min=1e-4, f_max=0.5 * batch_rate)
    per_axis = [asd_ratio_by_decade(f, asd[:, axis], floor[axis], n_avg, f_min=1e-4, f_max=0.5 * batch_rate)
                for axis in range(3)]
    worst = max(d["ratio"] for axis in per_axis for d in axis)
    # Lines (leakage) show in single frequencies; above 10 mHz each point has > 20 averages.
    band = f >= 1e-2
    peak = float(np.max(asd[band] / floor[None, :])) if band.any() else float("nan")
    return ({"asd_ratio_to_floor_max": float(worst), "decades": per_axis, "peak_ratio_above_10mHz": peak,
             "error_rms_m": [float(x) for x in err.std(axis=0)]}, (f, asd))


def _plot(out_dir: Path, spectra: dict, floor: np.ndarray, n_sensors: int, duration: float, show: bool) -> Path:
    """``mc_floor.png``: the error's ASD per axis against the floor and the requirement."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    f, asd = spectra["all_below_nyquist"]
    for axis, label in enumerate("xyz"):
        ax.loglog(f, asd[:, axis], lw=1, label=f"p̂ − p, {label}")
    if "below_cutoff" in spectra:
        f2, asd2 = spectra["below_cutoff"]
        ax.loglog(f2, asd2[:, 0], lw=0.8, color="0.6", label="x, harmonics below the cut-off only")
    ax.axhline(floor[0], color="k", ls="--", lw=1, label=f"floor {floor[0] * 1e12:.2f} pm/√Hz")
    ax.axhline(10e-12, color="r", ls=":", lw=1, label="requirement 10 pm/√Hz")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("ASD [m/√Hz]")
    ax.set_title(f"MC estimate error, K = {n_sensors}, {duration:g} s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "mc_floor.png", dpi=110)
    if show:
        plt.show()
    plt.close(fig)
    return out_dir / "mc_floor.png"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20000.0)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--output", default="out/mc_floor")
    parser.add_argument("--compare-harmonics", action="store_true")
    args = parser.parse_args(argv)
    try:
        s = run(duration=args.duration, seed=args.seed, output=args.output, compare_harmonics=args.compare_harmonics)
    except ValueError as exc:
        print(f"mc_floor: error: {exc}", file=sys.stderr)
        return 2
    print(f"K = {s['sensors']}, {s['duration_s']:g} s; floor {s['floor_m_rthz'][0] * 1e12:.3f} pm/√Hz per axis")
    for axis, label in enumerate("xyz"):
        parts = ", ".join(f"{d['f_low']:.0e}–{d['f_high']:.0e} Hz: {d['ratio']:.3f}±{d['ratio_std']:.3f}"
                          for d in s["decades"][axis])
        print(f"  {label}: ASD/floor per decade  {parts}")
    print(f"largest ASD/floor at a single frequency above 10 mHz: {s['peak_ratio_above_10mHz']:.2f}")
    if "below_cutoff_asd_ratio_to_floor_max" in s:
        print(f"fitting only the harmonics below the anti-alias cut-off: worst decade ratio "
              f"{s['below_cutoff_asd_ratio_to_floor_max']:.3f}, largest single-frequency ratio above 10 mHz "
              f"{s['below_cutoff_peak_ratio_above_10mHz']:.2f}")
    print(f"plot: {s['plot']}")
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
