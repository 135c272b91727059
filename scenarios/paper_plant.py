"""The paper's plant end to end: simulate its scenario, write the sensor-data file, print
the figures of Sec. III–V and write plots.

    python scenarios/paper_plant.py [--scenario scenarios/paper.toml] [--duration 100]
                                    [--output out/paper_plant] [--seed N]

Plots (PNG, in the output folder): the shape spectrum against the paper's rough model
(its Fig. 3), the first spin periods of three sensors, and the amplitude spectral density
of one sensor with its spin harmonics above the 3 pm/√Hz noise floor. The last line
printed is a one-line JSON summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import h5py
import matplotlib.pyplot as plt
import numpy as np
from scipy.signal import welch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

from mgrs_fmu.cli.scripts import reporting
from mgrs_fmu.runs.simulate import simulate_to_file
from models.plant import Plant
from models.scenario_toml import load_scenario
from models.sensors import geometry_matrix, mc_noise_floor
from models.systematics import systematics_report
from models.testmass import degree_rms


def _print_report(summary) -> None:
    """Print the figures of :func:`run`."""
    print(f"simulated {summary['duration_s']:g} s of {summary['sensors']} sensors "
          f"({summary['sensor_model']} model, {summary['harmonics_kept']} spin harmonics) "
          f"at {summary['real_time_factor']:.0f}x real time -> {summary['data_file']}")
    print(f"sensor noise: measured {summary['measured_noise_asd_m_rthz'] * 1e12:.3f} pm/√Hz "
          f"(configured {summary['configured_noise_asd_m_rthz'] * 1e12:g})")
    print("MC noise floor per axis: " + ", ".join(f"{x * 1e12:.3f}" for x in summary["mc_noise_floor_m_rthz"])
          + " pm/√Hz")
    print(f"attitude sensitivity (Eq. 17-18, RSS): {summary['attitude_sensitivity_rss_m_per_rad'] * 1e9:.0f} nm/rad"
          f" -> attitude bound {summary['attitude_jitter_bound_rad_rthz'] * 1e6:.0f} µrad/√Hz"
          f"; angular-rate limit {summary['angular_rate_limit_rad_s'] * 1e6:.2f} µrad/s")
    out = Path(summary["data_file"]).parent
    print(f"plots: {out}/shape_spectrum.png, sensor_output.png, sensor_asd.png")


@reporting(_print_report)
def run(
    scenario_path: str | Path = ROOT / "scenarios" / "paper.toml",
    *,
    output: str | Path = "out/paper_plant",
    duration: float | None = None,
    seed: int | None = None,
    show: bool = False,
) -> dict[str, object]:
    """Simulate, write ``sensor_data.h5`` and plots into ``output``; return the summary."""
    scenario = load_scenario(scenario_path)
    if duration is not None:
        scenario = scenario.replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    data_path = out / "sensor_data.h5"
    written = simulate_to_file(scenario, data_path)
    fs = written.sample_rate
    n_total = written.samples

    # Spectra from the first 200 s at most: the samples read back, and the noise as their
    # difference to a plant with the same draws and no sensor noise.
    keep = int(min(n_total, 200 * fs))
    with h5py.File(data_path, "r") as f:
        z = np.asarray(f["z"][:keep], dtype=float)
    plant = Plant(scenario)
    quiet = plant.without_noise()
    n_chunk = max(1, round(scenario.simulation.chunk_duration * fs))
    clean = [quiet.step(min(n_chunk, keep - done)).z for done in range(0, keep, n_chunk)]
    noise = z - np.concatenate(clean)

    f, psd_noise = welch(noise, fs=fs, nperseg=min(keep, int(10 * fs)), axis=0)
    band = (f > 1.0) & (f < 0.25 * fs)
    noise_asd = float(np.sqrt(np.mean(psd_noise[band])))
    floor = mc_noise_floor(geometry_matrix(plant.sensor_direction), scenario.sensors.noise_asd)
    report = systematics_report(scenario)
    summary = {
        "scenario": str(scenario_path),
        "duration_s": n_total / fs,
        "sensors": plant.n_sensors,
        "sensor_model": scenario.sensors.model,
        "harmonics_kept": plant.n_harmonics,
        "real_time_factor": written.duration / (written.wall_time - written.setup_time),
        "setup_s": written.setup_time,
        "sensor_output_rms_m": float(np.sqrt(np.mean(z**2))),
        "measured_noise_asd_m_rthz": noise_asd,
        "configured_noise_asd_m_rthz": scenario.sensors.noise_asd,
        "mc_noise_floor_m_rthz": [float(x) for x in floor],
        "attitude_sensitivity_rss_m_per_rad": report["attitude_sensitivity_rss"]["value"],
        "attitude_jitter_bound_rad_rthz": report["attitude_jitter_bound_rss"]["value"],
        "angular_rate_limit_rad_s": report["angular_rate_limit"]["value"],
        "data_file": str(data_path),
    }
    _plots(out, plant, z, fs, scenario.sensors.noise_asd)
    if show:
        plt.show()
    plt.close("all")
    return summary


def _plots(out: Path, plant: Plant, z: np.ndarray, fs: float, asd: float) -> None:
    rms = degree_rms(plant.shape)
    l = np.arange(rms.size)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(l[1:], rms[1:] * 1e9, ".", ms=2, label="this shape (RMS of A_lm over m)")
    model = np.where(l > 1, 30.0 / np.maximum(l, 1), 300.0)
    ax.loglog(l[1:], model[1:], "k-", lw=1, label="paper's model: 300 nm (l=1), 30/l nm")
    ax.set_xlabel("harmonic degree l")
    ax.set_ylabel("amplitude [nm]")
    ax.set_title("Test-mass shape spectrum (paper Fig. 3)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "shape_spectrum.png", dpi=110)

    n = int(min(z.shape[0], 0.3 * fs))
    t = np.arange(n) / fs
    fig, ax = plt.subplots(figsize=(6, 4))
    for k in range(min(3, z.shape[1])):
        ax.plot(t, z[:n, k] * 1e9, lw=1, label=f"sensor {k + 1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("z [nm]")
    ax.set_title("Sensor output (Eq. 20): spin harmonics of the shape")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "sensor_output.png", dpi=110)

    f, psd = welch(z[:, 0], fs=fs, nperseg=min(z.shape[0], int(10 * fs)), window="blackmanharris")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(f[1:], np.sqrt(psd[1:]), lw=0.8, label="sensor 1")
    ax.axhline(asd, color="k", ls="--", lw=1, label=f"noise {asd * 1e12:g} pm/√Hz")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("ASD [m/√Hz]")
    ax.set_title("Sensor ASD: spin lines over the noise floor")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "sensor_asd.png", dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    parser.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--output", default="out/paper_plant")
    args = parser.parse_args(argv)
    try:
        summary = run(args.scenario, output=args.output, duration=args.duration, seed=args.seed, show=True)
    except ValueError as exc:
        print(f"paper_plant: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
