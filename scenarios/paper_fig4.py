"""The paper's Fig. 4: spin-frequency convergence of the combined algorithm, six sensors.

    python scenarios/paper_fig4.py [--duration 30] [--seed N] [--output out/paper_fig4]

Simulates ``scenarios/paper_six_sensors.toml`` and runs the batch least-squares estimator
(Sec. VII.C) with its defaults, then with the spin phase referenced at the batch start (the
paper's wording) or the middle, the fit at the long-baseline frequency or at each batch's
own estimate, from the FFT acquisition and from a start 0.2 Hz off, to measure what the
reference changes. Writes
``fig4.png`` (a: estimate and truth, b: estimated and actual relative error) and prints a
one-line JSON summary last: ``spin_rel_error_20s`` (|f̂ − f|/f of the batch ending at 20 s),
``error_tracking_ratio`` (RMS actual over RMS estimated error after 5 s) and the variants.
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

from estimators.batch_ls import BatchLSConfig, BatchLSEstimator  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper_six_sensors.toml"


def _convergence(plant_z, truth_f, fs, directions, delay, reference, fit="long_baseline", initial=None,
                 t_at=20.0):
    config = BatchLSConfig(phase_reference=reference, fit_frequency=fit, initial_frequency=initial)
    est = BatchLSEstimator(fs, directions, config=config, delay=delay)
    out = est.step(plant_z)
    m = est.batch_samples
    truth = truth_f[: out.time.size * m].reshape(-1, m).mean(axis=1)
    rel = (out.spin_frequency - truth) / truth
    rel_std = out.spin_frequency_std / truth
    end = (np.arange(out.time.size) + 1) * est.block_duration  # batch end times
    i20 = int(np.argmin(np.abs(end - t_at)))
    window = end > min(5.0, end[-1] / 2)
    ratio = float(np.sqrt(np.mean(rel[window] ** 2)) / np.sqrt(np.mean(rel_std[window] ** 2)))
    late = (end > 10) & (end <= 20)
    return out, rel, rel_std, end, {
        "spin_rel_error_20s": float(abs(rel[i20])),
        "spin_rel_error_rms_10_20s": float(np.sqrt(np.mean(rel[late] ** 2))) if late.any() else None,
        "error_tracking_ratio": ratio,
        "refactorisations": est.refits,
    }


def run(*, duration: float = 30.0, seed: int | None = None, output: str | Path = "out/paper_fig4",
        show: bool = False, scenario_path: str | Path = SCENARIO) -> dict[str, object]:
    """Simulate, estimate with both phase references, plot; return the summary."""
    scenario = load_scenario(scenario_path).replace("simulation", duration=float(duration))
    if seed is not None:
        scenario = scenario.replace("simulation", seed=int(seed))
    plant = Plant(scenario)
    fs = plant.sample_rate
    chunk = plant.step(int(round(duration * fs)))
    delay = plant.readout_delay
    out, rel, rel_std, end, middle = _convergence(chunk.z, chunk.spin_frequency, fs, plant.sensor_direction,
                                                  delay, "middle")
    # Where the phase is referenced, with the fit at the long-baseline frequency (default)
    # or at each batch's Eq. 27 estimate (the paper's literal step 1), from the FFT
    # acquisition and from a start 0.2 Hz off (0.2/T_batch, within the cycle-count limit).
    variants = {}
    for offset in (0.0, 0.2):
        for fit in ("long_baseline", "batch"):
            for reference in ("middle", "start"):
                initial = scenario.spin.frequency + offset if offset else None
                *_, res = _convergence(chunk.z, chunk.spin_frequency, fs, plant.sensor_direction, delay,
                                       reference, fit, initial)
                variants[f"offset={offset:g}Hz,fit={fit},reference={reference}"] = res
    _, rel_s, *_ = _convergence(chunk.z, chunk.spin_frequency, fs, plant.sensor_direction, delay, "start",
                                "batch", scenario.spin.frequency + 0.2)
    summary = {
        "scenario": str(scenario_path),
        "sensors": plant.n_sensors,
        "duration_s": duration,
        "spin_frequency_hz": scenario.spin.frequency,
        **middle,
        "variants": variants,
    }
    out_dir = Path(output)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.5, 6.5), sharex=True)
    ax1.plot(end, out.spin_frequency, ".-", label="estimate (batch LS, Eq. 27)")
    ax1.axhline(scenario.spin.frequency, color="k", lw=0.8, label="truth")
    ax1.set_ylabel("spin frequency [Hz]")
    ax1.set_title("a) spin frequency estimate")
    ax1.legend()
    ax2.semilogy(end, np.abs(rel), ".-", label="actual |error| (middle reference)")
    ax2.semilogy(end, rel_std, "--", label="estimated error")
    ax2.semilogy(end, np.abs(rel_s), ":", alpha=0.7, label="start reference, fit at Eq. 27 f̂, 0.2 Hz start error")
    ax2.axhline(1e-6, color="k", lw=0.8, ls=":")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("relative error")
    ax2.set_title("b) estimated and actual spin frequency error")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "fig4.png", dpi=110)
    if show:
        plt.show()
    plt.close(fig)
    summary["plot"] = str(out_dir / "fig4.png")
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--output", default="out/paper_fig4")
    args = parser.parse_args(argv)
    try:
        s = run(duration=args.duration, seed=args.seed, output=args.output)
    except ValueError as exc:
        print(f"paper_fig4: error: {exc}", file=sys.stderr)
        return 2
    rms = s["spin_rel_error_rms_10_20s"]
    print(f"six sensors, {s['duration_s']:g} s: |f̂−f|/f at 20 s = {s['spin_rel_error_20s']:.2e} "
          f"(RMS 10–20 s {rms if rms is None else format(rms, '.2e')}); actual/estimated error = "
          f"{s['error_tracking_ratio']:.2f}")
    print("phase reference and fit frequency (|f̂−f|/f at 20 s, RMS 10–20 s):")
    for name, v in s["variants"].items():
        rms = v["spin_rel_error_rms_10_20s"]
        print(f"  {name:48s} {v['spin_rel_error_20s']:.1e}  {rms if rms is None else format(rms, '.1e')}")
    print(f"plot: {s['plot']}")
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
