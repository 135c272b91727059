"""The plant FMU feeding the estimator FMU, co-simulated, against the library path.

    python scenarios/cosim_fmu.py [--duration 30] [--method kf] [--output out/cosim_fmu]

Builds ``MgrsPlant.fmu`` and ``MgrsEstimator.fmu`` for ``scenarios/paper_six_sensors.toml``
(six sensors, the paper's Fig. 4 configuration) and runs them in the project's fixed-step
master (:mod:`mgrs_fmu.fmi.host.master`, through fmpy) at the 1 ms sample period, z[k] wired to
z[k], p and attitude inputs held at zero. The same samples go through the library
(``Plant.step`` then the estimator) and the last estimates are compared: they agree bit
for bit when the FMUs run the library's code. Prints the spin-frequency error against the
truth, the differences and the FMU path's real-time factor; JSON last.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS  # noqa: E402
from estimators.factory import make_estimator  # noqa: E402
from mgrs_fmu.fmi.export.builder import build_estimator_fmu, build_plant_fmu  # noqa: E402
from mgrs_fmu.fmi.host.master import FmuComponent, Master  # noqa: E402
from models.plant import Plant  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper_six_sensors.toml"
_OUTPUTS = ("p_hat.x", "p_hat.y", "p_hat.z", "spin_frequency", "spin_frequency_std", "estimate_time", "estimates")


def _print_report(s) -> None:
    """Print the figures of :func:`run`."""
    print(f"{s['method']}: {s['fmu_estimates']} estimates through the FMUs, {s['library_estimates']} from the library; "
          f"|f̂ − f|/f = {s['spin_rel_error_fmu']:.3g}; difference to the library: spin "
          f"{s['spin_frequency_difference_hz']:.3g} Hz, p {max(abs(v) for v in s['p_difference_m']):.3g} m "
          f"(bit-identical: {s['bit_identical']}); FMU path {s['real_time_factor_fmu_path']:.1f}x real time")


@reporting(_print_report)
def run(*, duration: float = 30.0, method: str = "kf", output: str | Path = "out/cosim_fmu",
        scenario_path: str | Path = SCENARIO) -> dict[str, object]:
    scenario = load_scenario(scenario_path)
    out_dir = Path(output)
    out_dir.mkdir(parents=True, exist_ok=True)
    plant_fmu = build_plant_fmu(out_dir, scenario)
    estimator_fmu = build_estimator_fmu(out_dir, scenario, method=method)
    k = Plant(scenario).n_sensors
    plant = FmuComponent(plant_fmu, "plant")
    estimator = FmuComponent(estimator_fmu, "estimator", {"method": method})
    wires = [("plant", f"z[{i}]", "estimator", f"z[{i}]") for i in range(1, k + 1)]
    step = 1.0 / scenario.sensors.sample_rate
    start = time.perf_counter()
    cosim = Master([plant, estimator], wires).run(duration, step, record=[("estimator", n) for n in _OUTPUTS]
                                                  + [("plant", "spin_frequency_true")])
    wall = time.perf_counter() - start
    # The library path on the same samples.
    n = int(round(duration / step))
    lib_plant = Plant(scenario, attitude_input=True)
    chunk = lib_plant.step(n + 1, p=np.zeros((n + 1, 3)), attitude=np.zeros((n + 1, 3)))
    delay = lib_plant.readout_delay
    # The estimator FMU takes the samples of its steps, z(t_1) … z(t_n), stamped from t_1.
    lib = make_estimator(method, lib_plant.sample_rate, lib_plant.sensor_direction, delay=delay,
                         start_time=step).step(chunk.z[1 : n + 1])
    last = {name: float(cosim[f"estimator.{name}"][-1]) for name in _OUTPUTS}
    truth = float(chunk.spin_frequency[0])
    summary = {
        "method": method, "duration_s": duration, "sensors": k,
        "fmu_estimates": int(last["estimates"]), "library_estimates": int(lib.time.size),
        "spin_rel_error_fmu": abs(last["spin_frequency"] - truth) / truth,
        "spin_frequency_difference_hz": last["spin_frequency"] - float(lib.spin_frequency[-1]),
        "p_difference_m": [last[f"p_hat.{a}"] - float(lib.p[-1][i]) for i, a in enumerate("xyz")],
        "estimate_time_difference_s": last["estimate_time"] - float(lib.time[-1]),
        "bit_identical": bool(last["spin_frequency"] == lib.spin_frequency[-1]
                              and all(last[f"p_hat.{a}"] == lib.p[-1][i] for i, a in enumerate("xyz"))),
        "real_time_factor_fmu_path": duration / wall,
        "fmus": [str(plant_fmu), str(estimator_fmu)],
    }
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--method", choices=METHODS, default="kf")
    parser.add_argument("--output", default="out/cosim_fmu")
    args = parser.parse_args(argv)
    s = run(duration=args.duration, method=args.method, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
