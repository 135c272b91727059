"""What an undamped polhode leaves in the MC estimates (full model, Eq. 11–12).

    python scenarios/polhode_leak.py [--duration 2000] [--polhode-angle 0.01] [--seed N]
                                     [--output out/polhode_leak]

``scenarios/paper.toml`` with the full sensor model, a symmetric test mass (k1 = 0.1,
k3 = 0) whose polhode is not damped (θ_p = 0.01 rad), shape seed 31 and 9.618 Hz. The
sensor output then has lines at −n f_s + j f_p (f_p the polhode frequency, ≈ k1·f_s), some
inside the MC band. Both estimators assume a damped polhode (lines at n f_s only); this
script measures how much of the polhode each leaks into p̂: the ASD of p̂ − p per decade
over the floor (p through each method's output filter), with the in-band lines of the
plant listed (frequency, largest amplitude over the sensors). Writes ``polhode_leak.png``;
prints a JSON line last.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS  # noqa: E402
from estimators.factory import make_estimator  # noqa: E402
from estimators.metrics import asd_log, asd_ratio_by_decade, filtered_truth, mc_noise_floor_asd  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper.toml"


def _in_band_lines(plant: Plant, f_max: float, floor_amplitude: float) -> list[dict[str, float]]:
    """Lines of the plant's series below ``f_max`` [Hz] with an amplitude above ``floor_amplitude`` [m]."""
    amp, n, j = plant.readout.line_amplitudes()  # (K, N+1, 2B+1): each real line's peak
    band = (amp.shape[2] - 1) // 2
    freq = plant.motion.line_frequencies(n, j)
    amp = amp.max(axis=0)
    keep = (np.abs(freq) < f_max) & (amp > floor_amplitude) & ~((n == 0) & (j <= 0))
    rows = [{"n": int(a), "j": int(jj - band), "frequency_hz": float(abs(freq[a, jj])),
             "amplitude_m": float(amp[a, jj])} for a, jj in zip(*np.nonzero(keep))]
    return sorted(rows, key=lambda r: -r["amplitude_m"])


def _print_report(s) -> None:
    """Print the figures of :func:`run`."""
    print(f"polhode frequency {s['polhode_frequency_hz']:.6f} Hz, spin {s['spin_frequency_hz']:g} Hz")
    for line in s["in_band_lines"][:6]:
        print(f"  line n={line['n']} j={line['j']:+d} at {line['frequency_hz']:.5f} Hz: {line['amplitude_m']:.3g} m")
    for name in METHODS:
        r = s[name]
        print(f"{name}: largest MC ASD/floor per decade {r['asd_ratio_to_floor_max']:.3g}; "
              f"spin error at the end {r['spin_error_end_hz']:.3g} Hz (stated {r['spin_std_end_hz']:.3g})")


@reporting(_print_report)
def run(*, duration: float = 2000.0, polhode_angle: float = 0.01, seed: int | None = None,
        output: str | Path = "out/polhode_leak", scenario_path: str | Path = SCENARIO) -> dict[str, object]:
    scenario = load_scenario(scenario_path).replace("sensors", model="full")
    scenario = scenario.replace("spin", frequency=9.618, polhode_angle=float(polhode_angle))
    scenario = scenario.replace("testmass", shape_seed=31, k1=0.1, k3=0.0).replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    plant = Plant(scenario)
    fs = plant.sample_rate
    delay = plant.readout_delay
    chunk = plant.step(int(round(duration * fs)))
    floor = mc_noise_floor_asd(plant.sensor_direction, scenario.sensors.noise_asd)
    results: dict[str, object] = {}
    spectra = {}
    for name in METHODS:
        est = make_estimator(name, fs, plant.sensor_direction, delay=delay)
        out = est.step(chunk.z)
        ref = filtered_truth(lambda a, b: chunk.p[a:b], chunk.p.shape[0], fs, est.output_filter, out.time)
        use = np.all(np.isfinite(ref), axis=1) & (out.time > 10.0)
        err = out.p[use] - ref[use]
        err -= err.mean(axis=0)
        rate = 1.0 / float(np.median(np.diff(out.time)))
        f, asd, n_avg = asd_log(err, rate, f_min=max(1e-4, 20.0 / duration), f_max=0.5 * rate)
        decades = [asd_ratio_by_decade(f, asd[:, a], floor[a], n_avg, f_min=f[0], f_max=min(1.0, 0.5 * rate))
                   for a in range(3)]
        spectra[name] = (f, asd)
        f_err = out.spin_frequency[-1] - float(chunk.spin_frequency[-1])
        results[name] = {
            "asd_ratio_to_floor_max": float(max(d["ratio"] for axis in decades for d in axis)),
            "decades": [[{k: float(v) for k, v in d.items()} for d in axis] for axis in decades],
            "spin_error_end_hz": float(f_err), "spin_std_end_hz": float(out.spin_frequency_std[-1]),
        }
    lines = _in_band_lines(plant, 2.0, 10e-12)
    summary = {"duration_s": duration, "polhode_angle_rad": polhode_angle,
               "polhode_frequency_hz": float(plant.polhode_rate / (2 * np.pi)),
               "spin_frequency_hz": float(scenario.spin.frequency), "in_band_lines": lines[:12], **results}
    out_dir = Path(output)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, colour in zip(METHODS, ("tab:blue", "tab:red")):
        f, asd = spectra[name]
        ax.loglog(f, asd[:, 0], color=colour, lw=0.8, label=f"{name}: p̂ − p, x")
    ax.axhline(float(floor[0]), color="0.3", lw=2.5, alpha=0.5, label="sensor-noise floor")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("ASD [m/√Hz]")
    ax.set_title(f"undamped polhode θ_p = {polhode_angle:g} rad, full model, K = {plant.n_sensors}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "polhode_leak.png", dpi=120)
    plt.close(fig)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2000.0)
    parser.add_argument("--polhode-angle", type=float, default=0.01)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--output", default="out/polhode_leak")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, polhode_angle=args.polhode_angle, seed=args.seed, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
