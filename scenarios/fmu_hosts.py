"""Every FMU kind, both FMI versions, in hosts without anything set by hand: run counts.

    python scenarios/fmu_hosts.py [--runs 50] [--fmpy-runs 20] [--steps 1000] [--output out/fmu_hosts]

Builds the four FMUs (plant, estimator, controller, spacecraft) in FMI 2.0 and 3.0, then:

- runs each alone ``--runs`` times in the C host (``mgrs_fmu.fmi.host.c_host``: no Python of
  its own, the FMU's library opened ``RTLD_NOW | RTLD_LOCAL``) started with an empty
  environment (``env -i``), ``--steps`` steps of 1 ms, and counts the runs that did not exit
  0 after every FMI call returned (a crash at exit shows as a signal after "freed");
- runs each ``--fmpy-runs`` times in a fresh Python process through ``fmpy.simulate_fmu``
  and counts those that did not exit 0.

The estimator's inputs are not connected (zeros), so its run stops before its first batch
(it is built with 2 s batches). Prints one line per FMU and host; JSON last.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mgrs_fmu.fmi.export.builder import (build_controller_fmu, build_estimator_fmu,  # noqa: E402
                                         build_plant_fmu, build_spacecraft_fmu)
from mgrs_fmu.fmi.host.c_host import compile_c_host, run_c_host, unzip_fmu  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402

KINDS = ("plant", "estimator", "controller", "spacecraft")
_FMPY_RUN = """
import sys
from fmpy import simulate_fmu
result = simulate_fmu(sys.argv[1], stop_time=float(sys.argv[2]), step_size=1e-3, output_interval=1e-3)
print(len(result))
"""


def _build(kind: str, version: int, out: Path) -> Path:
    scenario = load_scenario(ROOT / "scenarios" / "paper.toml")
    if kind == "plant":
        return build_plant_fmu(out, scenario, fmi_version=version)
    if kind == "estimator":
        return build_estimator_fmu(out, scenario, method="ls", block_duration=2.0, fmi_version=version)
    if kind == "spacecraft":
        return build_spacecraft_fmu(out, seed=1000, fmi_version=version)
    from mgrs_fmu.runs.loop import load_dragfree, loop_design

    controller = loop_design(load_dragfree(ROOT / "scenarios" / "dragfree.toml"))[1].to_controller()
    return build_controller_fmu(out, controller, fmi_version=version)


def _print_report(s) -> None:
    for row in s["rows"]:
        print(f"{row['host']:10s} FMI {row['version']}.0 {row['kind']:11s} {row['runs'] - row['failed']:3d}/{row['runs']} "
              f"runs clean  (mean {row['mean_run_s']:.2f} s a run){'  ' + row['first_failure'] if row['failed'] else ''}")
    print(json.dumps({k: v for k, v in s.items() if k != "rows"}))


@reporting(_print_report)
def run(*, runs: int = 50, fmpy_runs: int = 20, steps: int = 1000, output: str | Path | None = None) -> dict:
    """Build, run and count (see the module notes); return the rows and totals."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="mgrs_fmu_hosts_") as tmp:
        tmp = Path(tmp)
        host = compile_c_host(tmp)
        for version in (2, 3):
            for kind in KINDS:
                path = _build(kind, version, tmp / f"v{version}")
                fmu, vr = unzip_fmu(path, tmp / f"u_{kind}{version}")
                fmu.outputs = [v for name, v in vr.items() if name in ("z[1]", "p_hat.x", "thrust.x", "p.x")]
                for host_name, count in (("C host", runs), ("fmpy", fmpy_runs)):
                    failed, first, start = 0, "", time.perf_counter()
                    for _ in range(count):
                        if host_name == "C host":
                            done = run_c_host(host, [fmu], 1e-3, steps, quiet=True)
                            ok, code, text = done.returncode == 0 and done.freed, done.returncode, done.stderr
                        else:
                            done = subprocess.run([sys.executable, "-c", _FMPY_RUN, str(path), repr(steps * 1e-3)],
                                                  capture_output=True, text=True, timeout=300)
                            ok, code, text = done.returncode == 0, done.returncode, done.stderr
                        if not ok:
                            failed += 1
                            first = first or f"exit {code}: {text.strip().splitlines()[-1] if text.strip() else ''}"
                    rows.append({"host": host_name, "version": version, "kind": kind, "runs": count,
                                 "failed": failed, "first_failure": first,
                                 "mean_run_s": (time.perf_counter() - start) / max(count, 1)})
    summary = {"rows": rows, "runs_per_fmu_c_host": runs, "runs_per_fmu_fmpy": fmpy_runs, "steps": steps,
               "failed_runs": sum(r["failed"] for r in rows), "total_runs": sum(r["runs"] for r in rows)}
    if output is not None:
        out = Path(output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "fmu_hosts.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=50, help="C-host runs per FMU (default 50)")
    parser.add_argument("--fmpy-runs", type=int, default=20, help="fmpy runs per FMU (default 20)")
    parser.add_argument("--steps", type=int, default=1000, help="steps of 1 ms per run (default 1000)")
    parser.add_argument("--output", type=Path, default=Path("out/fmu_hosts"))
    args = parser.parse_args(argv)
    summary = run(runs=args.runs, fmpy_runs=args.fmpy_runs, steps=args.steps, output=args.output, show=True)
    return 1 if summary["failed_runs"] else 0


if __name__ == "__main__":
    sys.exit(main())
