"""A long run end to end: simulate, estimate with both methods, interrupt, check the phase.

    python scenarios/long_run.py [--duration 100000] [--scenario scenarios/paper.toml]
                                 [--reference-duration S] [--output out/long_run] [--keep]
                                 [--interrupt-after 8]

Each stage is the command line a user runs, in a process of its own, whose peak resident
memory is read from the operating system when it ends:

1. ``mgrs simulate`` of the scenario for ``--duration`` seconds into ``OUTPUT/data.h5``;
2. ``mgrs estimate --method ls`` and ``--method kf`` of that file;
3. the same three at ``--reference-duration`` (default a tenth of the duration): memory
   that does not grow with the length of the run is the same at both lengths;
4. ``mgrs estimate`` (both methods) and ``mgrs simulate`` stopped with SIGINT, and
   ``mgrs simulate`` killed with SIGKILL, part-way, over existing output files: those must
   be left exactly as they were, and no new file may appear under an output's name (a
   SIGKILL, which no program can catch, leaves its hidden ``.part`` file);
5. the spin phase: ``truth/spin_phase`` of the file against the same phase in exact
   rational arithmetic, at samples spread over the run up to its last (loss of precision in
   the phase accumulation would grow with time); the Kalman filter's ``spin_phase``
   against the truth, its RMS over the first and the last tenth of the run (the filter's
   phase origin is its own, so the circular mean of the difference is taken off).

Prints the figures and, as the last line, a JSON object; writes ``long_run.png`` (the
filter's phase and frequency errors over the run). The data files (about 140 MB per
1000 s at K = 12 and 1 kHz) are deleted at the end unless ``--keep``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS  # noqa: E402
from mgrs_fmu.runs.plots import save_figure  # noqa: E402
from mgrs_fmu.cli.scripts import reporting  # noqa: E402
from models.scenario_toml import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "paper.toml"
_MGRS = [sys.executable, "-m", "mgrs_fmu.cli", "-q"]


def _spawn(args: list[str], *, signal_after: tuple[int, float] | None = None
           ) -> tuple[int, str, str, float, float, bool]:
    """Run ``mgrs ARGS``, optionally sending it (signal, after seconds) if it still runs
    then; its exit status, stdout, stderr, wall time [s], peak resident memory [MB] (from
    wait4 on this child alone) and whether the signal was sent."""
    import tempfile

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        # SIGINT as a terminal sends it, even when this script was started with it ignored
        # (in the background, or under nohup), which its children would inherit.
        proc = subprocess.Popen(_MGRS + args, stdout=out, stderr=err, text=True, cwd=ROOT,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        done, sent = None, False
        if signal_after is not None:
            time.sleep(signal_after[1])
            done = os.wait4(proc.pid, os.WNOHANG)  # (0, 0, _) while it runs
            if done[0] == 0:
                proc.send_signal(signal_after[0])
                done, sent = None, True
        _, status, usage = done if done is not None else os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - start
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read(), err.read(), wall, usage.ru_maxrss / 1024.0, sent


def _stage(args: list[str]) -> dict:
    """Run ``mgrs ARGS --json``; its JSON summary, wall time and peak resident memory."""
    status, out, err, wall, peak, _ = _spawn(args + ["--json"])
    if status != 0:
        raise RuntimeError(f"mgrs {' '.join(args)} exited {status}: {err.strip()}")
    return {"summary": json.loads(out.strip().splitlines()[-1]), "wall_s": wall, "peak_rss_mb": peak}


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _interrupted(args: list[str], output: Path, signum: int, after: float) -> dict:
    """Start ``mgrs ARGS`` over an existing ``output``, send ``signum`` after ``after`` s;
    report its exit status and whether ``output`` is untouched and nothing else appeared."""
    before = _digest(output)
    listing = sorted(p.name for p in output.parent.iterdir())
    status, out, err, wall, _, sent = _spawn(args, signal_after=(signum, after))
    left = sorted(p.name for p in output.parent.iterdir())
    # "wrote …" on stdout: the command had finished its work when the signal came (it may
    # still have been exiting), so the signal interrupted nothing.
    return {"signal": signal.Signals(signum).name, "after_s": after, "ran_s": wall, "exit_status": status,
            "signalled": sent and not out.startswith("wrote "),
            "output_untouched": _digest(output) == before, "new_files": sorted(set(left) - set(listing)),
            "message": err.strip().splitlines()[-1] if err.strip() else ""}


def _exact_phase(index: int, cycles: Fraction, offset: Fraction) -> float:
    """2π·(offset + cycles·index) mod 2π in rational arithmetic, wrapped to [−π, π)."""
    total = offset + cycles * index
    frac = float(total - math.floor(total))
    return (2 * math.pi * frac + math.pi) % (2 * math.pi) - math.pi


def _angle(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


def _rows_of(path: Path, rows: np.ndarray, names: tuple[str, ...], block: int = 10_000_000) -> list[np.ndarray]:
    """``dataset[rows]`` for increasing ``rows``, read a block at a time (an h5py point
    selection of a million rows is slow)."""
    import h5py

    out = [np.empty(rows.size) for _ in names]
    with h5py.File(path, "r") as f:
        for start in range(0, int(rows[-1]) + 1 if rows.size else 0, block):
            sel = (rows >= start) & (rows < start + block)
            if sel.any():
                for o, name in zip(out, names):
                    o[sel] = f[name][start:min(start + block, int(rows[sel][-1]) + 1)][rows[sel] - start]
    return out


def phase_checks(data: Path, estimate_kf: Path, scenario_path: Path, n_points: int = 2001) -> dict:
    """The file's truth phase against exact arithmetic, and the filter's phase against the truth."""
    import h5py

    scenario = load_scenario(scenario_path)
    fs = scenario.sensors.sample_rate
    cycles = Fraction(scenario.spin.frequency / fs)  # the plant's rate per sample, as a float gives it
    offset = Fraction(scenario.spin.initial_phase / (2 * math.pi))
    with h5py.File(data, "r") as f:
        n = f["time"].shape[0]
        idx = np.unique(np.linspace(0, n - 1, n_points).astype(np.int64))
        truth = np.array([f["truth/spin_phase"][int(i)] for i in idx])
    exact = np.array([_exact_phase(int(i), cycles, offset) for i in idx])
    truth_err = np.abs(_angle(truth - exact))
    with h5py.File(estimate_kf, "r") as e:
        t = e["time"][:]
        phase = e["spin_phase"][:]
        freq, freq_std = e["spin_frequency"][:], e["spin_frequency_std"][:]
    rows = np.rint(t * fs).astype(np.int64)
    ok = np.isfinite(phase) & (rows >= 0) & (rows < n)
    t, phase, freq, freq_std, rows = t[ok], phase[ok], freq[ok], freq_std[ok], rows[ok]
    truth_rows, true_freq = _rows_of(data, rows, ("truth/spin_phase", "truth/spin_frequency"))
    diff = _angle(phase - truth_rows)
    diff = _angle(diff - np.angle(np.mean(np.exp(1j * diff))))
    tenth = max(1, diff.size // 10)
    return {
        "truth_phase_max_error_rad": float(truth_err.max()),
        "truth_phase_checked_samples": int(idx.size),
        "truth_phase_last_index": int(idx[-1]),
        "kf_phase_rms_first_tenth_rad": float(np.sqrt(np.mean(diff[:tenth] ** 2))),
        "kf_phase_rms_last_tenth_rad": float(np.sqrt(np.mean(diff[-tenth:] ** 2))),
        "kf_frequency_error_last_hz": float(freq[-1] - true_freq[-1]),
        "kf_frequency_std_last_hz": float(freq_std[-1]),
        "_series": (t, diff, freq - true_freq, freq_std),
    }


def _plot(series, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, diff, ferr, fstd = series
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    # Rows thinned evenly in log time: the first seconds and the last hours both show.
    keep = np.unique(np.searchsorted(t, np.geomspace(max(t[0], 1e-3), t[-1], 20000)).clip(0, t.size - 1))
    a.semilogx(t[keep], diff[keep], lw=0.6, label="Kalman filter (circular mean taken off)")
    a.set_ylabel("spin phase − truth [rad]")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    b.loglog(t[keep], np.abs(ferr[keep]), lw=0.6, label="|f̂ − f|")
    b.loglog(t[keep], fstd[keep], "k--", lw=0.8, label="stated σ")
    save_figure(fig, b, path, "time [s]", "spin frequency error [Hz]")


def _pipeline(scenario: Path, duration: float, out: Path, tag: str) -> dict:
    data = out / f"data_{tag}.h5"
    result = {"duration_s": duration}
    result["simulate"] = _stage(["simulate", str(scenario), "--duration", repr(duration), "--output", str(data)])
    for method in METHODS:
        result[f"estimate_{method}"] = _stage(["estimate", str(data), "--method", method,
                                               "--output", str(out / f"estimate_{method}_{tag}.h5")])
    result["data_file_gb"] = data.stat().st_size / 1e9
    return result


def _print_report(result: dict) -> None:
    for tag in ("reference", "long"):
        r = result[tag]
        print(f"{tag} run, {r['duration_s']:g} s ({r['data_file_gb']:.2f} GB of data):")
        for stage in ("simulate", "estimate_ls", "estimate_kf"):
            s = r[stage]
            print(f"  {stage:12s} wall {s['wall_s']:8.1f} s  peak memory {s['peak_rss_mb']:7.0f} MB")
    for item in result["interrupted"]:
        print(f"  {item['stage']}: {item['signal']} after {item['after_s']:g} s (signalled: {item['signalled']}), exit "
              f"{item['exit_status']}, output untouched={item['output_untouched']}, new files {item['new_files']}")
    ph = result["phase"]
    print(f"truth spin phase vs exact arithmetic: max {ph['truth_phase_max_error_rad']:.2e} rad over "
          f"{ph['truth_phase_checked_samples']} samples to index {ph['truth_phase_last_index']}")
    print(f"Kalman phase error RMS: first tenth {ph['kf_phase_rms_first_tenth_rad']:.3e} rad, "
          f"last tenth {ph['kf_phase_rms_last_tenth_rad']:.3e} rad")
    print(f"Kalman spin frequency at the end: error {ph['kf_frequency_error_last_hz']:.3e} Hz, "
          f"stated sigma {ph['kf_frequency_std_last_hz']:.3e} Hz")
    print(json.dumps(result))


@reporting(_print_report)
def run(*, scenario_path: str | Path = SCENARIO, duration: float = 1e5, reference_duration: float | None = None,
        output: str | Path = "out/long_run", keep: bool = False, interrupt_after: float = 8.0) -> dict:
    """The stages of the module notes; returns their figures."""
    scenario = Path(scenario_path).resolve()
    out = Path(output).resolve()
    out.mkdir(parents=True, exist_ok=True)
    reference_duration = duration / 10 if reference_duration is None else reference_duration
    result = {"scenario": str(scenario)}
    result["reference"] = _pipeline(scenario, reference_duration, out, "reference")
    result["long"] = _pipeline(scenario, duration, out, "long")
    data = out / "data_long.h5"
    # Over existing outputs; the simulations asked for ten times the duration (1e4 s at
    # least), so that they still run when the signal comes.
    long_enough = repr(max(10 * duration, 1e4))
    stages = [
        ("estimate kf", ["estimate", str(data), "--method", "kf"], "estimate_kf_long.h5", signal.SIGINT),
        ("estimate ls", ["estimate", str(data), "--method", "ls"], "estimate_ls_long.h5", signal.SIGINT),
        ("simulate", ["simulate", str(scenario), "--duration", long_enough], "data_reference.h5", signal.SIGINT),
        ("simulate", ["simulate", str(scenario), "--duration", long_enough], "data_reference.h5", signal.SIGKILL),
    ]
    interrupted = [dict(stage=stage, **_interrupted(args + ["--output", str(out / name)], out / name, signum,
                                                     after=interrupt_after))
                   for stage, args, name, signum in stages]
    result["interrupted"] = interrupted
    phase = phase_checks(data, out / "estimate_kf_long.h5", scenario)
    _plot(phase.pop("_series"), out / "long_run.png")
    result["phase"] = phase
    result["plot"] = str(out / "long_run.png")
    if not keep:
        for path in out.glob("data_*.h5"):
            path.unlink()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIO))
    parser.add_argument("--duration", type=float, default=1e5)
    parser.add_argument("--reference-duration", type=float)
    parser.add_argument("--output", default="out/long_run")
    parser.add_argument("--keep", action="store_true", help="keep the data files")
    parser.add_argument("--interrupt-after", type=float, default=8.0,
                        help="seconds before the interrupted runs are signalled (default 8)")
    args = parser.parse_args(argv)
    run(scenario_path=args.scenario, duration=args.duration, reference_duration=args.reference_duration,
        output=args.output, keep=args.keep, interrupt_after=args.interrupt_after, show=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
