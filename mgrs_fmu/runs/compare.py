"""Compare estimators on one sensor-data file with truth (``mgrs compare``).

Each method runs over the file (:func:`mgrs_fmu.runs.estimate.estimate_file`) and is scored
against the file's ``truth/`` group:

- spin frequency: |f̂ − f|/f at the checkpoints (the estimate nearest each time), and its
  ratio to the Cramér–Rao bound for that much data. The bound uses the file's own
  harmonic amplitudes and the noise at each harmonic (:func:`estimators.metrics.harmonic_information`
  on the first ``bound_span`` seconds, phases from ``truth/spin_phase``), so it holds for
  coloured noise and data from any source; with ``truth/polhode_phase`` the polhode lines
  are fitted too and bring their information (f_p unknown), instead of counting as noise;
  with ``truth/attitude`` and the attribute ``spin_axis`` the housing's rotation about the
  spin axis, which the sensors cannot tell from the spin phase, counts as the phase noise
  it is (:class:`estimators.crlb.PhaseNoiseBound`).
- MC: ASD of p̂ − p per decade over the noise floor √diag((SᵀS)⁻¹)·ASD_sensor (paper
  Eq. 25; the sensor ASD from the attribute ``noise_asd`` when the file states it, else
  the median noise at the harmonics). p is the truth seen through the method's output
  filter (attribute ``output_filter`` of the estimate file: the batch boxcar for ``ls``,
  the FIR low-pass for ``kf``), which is what a noiseless estimate would show; how flat
  that filter is in band is a separate property of the method.
- NEES of p (3 dof) over estimates one filter length apart, and of the spin frequency
  (1 dof) over the estimates after the first checkpoint — the latter are correlated in
  time, so its χ² band is indicative only.
- the real-time factor of the run.

Plots: ``spin_convergence.png`` (relative error, stated σ and the bound against time, like
the paper's Fig. 4) and ``mc_asd.png`` (ASD of the MC error against the floor).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from estimators.crlb import PhaseNoiseBound
from estimators.metrics import (
    asd_log,
    asd_ratio_by_decade,
    filtered_truth,
    harmonic_information,
    mc_noise_floor_asd,
    nees,
    nees_band,
)

from estimators import METHODS

from .estimate import estimate_file
from ..io import read_estimate, read_sensor_data
from .plots import save_figure

__all__ = ["CHECKPOINTS", "compare_file", "format_table"]

CHECKPOINTS = (5.0, 20.0, 100.0)
_AXES = "xyz"


def _truth_reader(path: Path, name: str) -> Callable[[int, int], np.ndarray]:
    def read(start: int, stop: int) -> np.ndarray:
        with h5py.File(path, "r") as f:
            return np.asarray(f["truth"][name][start:stop], dtype=float)
    return read


def _check_truth(path: Path) -> None:
    with h5py.File(path, "r") as f:
        truth = f.get("truth")
        for name in ("p", "spin_frequency", "spin_phase"):
            if truth is None or name not in truth:
                raise ValueError(f"{path}: truth/{name}: expected the truth dataset that compare scores against, "
                                 "got none (files from 'mgrs simulate' have it)")


def _bound_information(path: Path, fs: float, span: float):
    n = int(min(span * fs, read_sensor_data(path, load=False).n_samples))
    with h5py.File(path, "r") as f:
        z = np.asarray(f["z"][:n], dtype=float)
        phase = np.asarray(f["truth"]["spin_phase"][:n], dtype=float)
        f0 = float(np.mean(f["truth"]["spin_frequency"][:n]))
        polhode = f["truth"].get("polhode_phase")
        polhode = None if polhode is None else np.asarray(polhode[:n], dtype=float)
    if polhode is not None and np.ptp(np.unwrap(polhode)) == 0.0:
        polhode = None  # no polhode motion (θ_p = 0): the harmonics alone
    information = harmonic_information(z, np.unwrap(phase), fs, f0, polhode_phase=polhode)
    rotation = _spin_rotation(path)
    return information if rotation is None else PhaseNoiseBound(information, rotation)


def _spin_rotation(path: Path) -> np.ndarray | None:
    """The housing's rotation about the spin axis [rad] (truth/attitude along the file's
    ``spin_axis``), the phase noise the spin's bound counts; None without either."""
    with h5py.File(path, "r") as f:
        attitude = f["truth"].get("attitude")
        axis = f.attrs.get("spin_axis")
        if attitude is None or axis is None:
            return None
        axis = np.asarray(axis, dtype=float).ravel()
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.any(axis):
            return None
        return np.asarray(attitude[:], dtype=float) @ (axis / np.linalg.norm(axis))


def _spin_scores(est, truth_f: np.ndarray, bound, checkpoints: Sequence[float]) -> dict[str, Any]:
    rel = (est.spin_frequency - truth_f) / truth_f
    out: dict[str, Any] = {}
    for t in checkpoints:
        key = f"{t:g}s"
        if est.time.size == 0 or t > est.time[-1] + 1.0:
            out[f"spin_rel_error_{key}"] = None
            out[f"crlb_ratio_{key}"] = None
            continue
        i = int(np.argmin(np.abs(est.time - t)))
        b = float(bound.bound(t)) / float(truth_f[i])
        out[f"spin_rel_error_{key}"] = float(abs(rel[i]))
        out[f"crlb_ratio_{key}"] = float(abs(rel[i]) / b)
        out[f"stated_rel_std_{key}"] = float(est.spin_frequency_std[i] / truth_f[i])
    return out


def _row_rate(time: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(time))) if time.size > 1 else math.nan


def compare_file(
    data_path: str | Path,
    *,
    methods: Sequence[str] = METHODS,
    output_dir: str | Path = "out/compare",
    checkpoints: Sequence[float] = CHECKPOINTS,
    bound_span: float = 20.0,
    settle: float = 10.0,
    plots: bool = True,
    on_progress: Callable[[int], None] | None = None,
    polhode: str = "auto",
    attitude: str = "auto",
) -> dict[str, dict[str, Any]]:
    """Run ``methods`` over ``data_path`` and score them (see the module notes); ``polhode``
    and ``attitude`` as :func:`~mgrs_fmu.runs.estimate.estimate_file`.

    Estimate files go to ``output_dir/estimate_<method>.h5``, plots beside them. Returns one
    dict per method, keyed by its name: ``spin_rel_error_<T>s``, ``crlb_ratio_<T>s`` and
    ``stated_rel_std_<T>s`` for each checkpoint T, ``asd_ratio_to_floor`` (per axis, per
    decade: band, ratio, ratio_std), ``asd_ratio_to_floor_max``, ``nees_p`` with its
    band, ``nees_spin``, ``real_time_factor`` and the paths written. ``on_progress(n)`` is
    called as each method's estimator consumes ``n`` more samples.
    """
    data_path = Path(data_path)
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"methods: expected names from {', '.join(METHODS)}, got {m!r}")
    if not methods:
        raise ValueError("methods: expected at least one method, got none")
    meta = read_sensor_data(data_path, load=False)
    _check_truth(data_path)
    out_dir = Path(output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bound = _bound_information(data_path, meta.sample_rate, bound_span)
    floor = _noise_floor(meta, bound)
    truth = _Truth(data_path, meta)
    results: dict[str, dict[str, Any]] = {}
    curves: dict[str, dict[str, np.ndarray]] = {}
    for method in methods:
        path = out_dir / f"estimate_{method}.h5"
        summary = estimate_file(data_path, path, method=method, on_progress=on_progress, polhode=polhode,
                                attitude=attitude)
        est = read_estimate(path)
        f_true = truth.spin_frequency(est.time)
        row = {"method": method, "rows": int(est.time.size), "real_time_factor": summary["real_time_factor"],
               "estimate_file": str(path)}
        row.update(_spin_scores(est, f_true, bound, checkpoints))
        f_asd, asd_err = _mc_scores(row, est, truth, floor, settle)
        late = (est.time >= truth.t0 + min(checkpoints)) & (est.spin_frequency_std > 0)
        if late.any():
            es = nees(est.spin_frequency[late] - f_true[late], est.spin_frequency_std[late] ** 2)
            row["nees_spin"] = float(es.mean())
        results[method] = row
        curves[method] = {"time": est.time - truth.t0, "rel": np.abs(est.spin_frequency - f_true) / f_true,
                          "std": est.spin_frequency_std / f_true, "f": f_asd, "asd": asd_err}
    if plots:
        _plot(out_dir, curves, bound, float(np.mean(f_true)), floor, meta.duration)
        for row in results.values():
            row["plots"] = [str(out_dir / "spin_convergence.png"), str(out_dir / "mc_asd.png")]
    return results


def _noise_floor(meta, bound) -> np.ndarray:
    """The MC noise floor (3,) [m/√Hz] through S†, from the file's ``noise_asd`` when it
    states one, else from the median noise at the harmonics."""
    noise_asd = meta.attrs.get("noise_asd")
    if not (isinstance(noise_asd, (int, float)) and noise_asd > 0):
        noise_asd = float(np.median(bound.noise)) / math.sqrt(0.5 * meta.sample_rate)
    return mc_noise_floor_asd(meta.sensor_direction, noise_asd)


class _Truth:
    """The file's ``truth/``: the spin frequency at estimate times, p through a filter."""

    def __init__(self, path: Path, meta) -> None:
        self.path, self.meta, self.fs = path, meta, meta.sample_rate
        with h5py.File(path, "r") as f:
            self.t0 = float(f["time"][0])
            self.frequency = (np.asarray(f["truth"]["spin_frequency"][...], dtype=float)
                              if meta.n_samples <= 2e7 else None)

    def spin_frequency(self, time: np.ndarray) -> np.ndarray:
        """The true spin frequency [Hz] at the samples nearest ``time`` [s]."""
        idx = np.clip(np.round((time - self.t0) * self.fs).astype(np.int64), 0, self.meta.n_samples - 1)
        if self.frequency is not None:
            return self.frequency[idx]
        with h5py.File(self.path, "r") as f:
            return np.asarray(f["truth"]["spin_frequency"][np.unique(idx)], dtype=float)[
                np.searchsorted(np.unique(idx), idx)]

    def filtered_p(self, taps: np.ndarray, time: np.ndarray) -> np.ndarray:
        """p [m] seen through the filter ``taps`` at ``time`` [s]."""
        return filtered_truth(_truth_reader(self.path, "p"), self.meta.n_samples, self.fs, taps, time,
                              start_time=self.t0)


def _mc_scores(row: dict[str, Any], est, truth: _Truth, floor: np.ndarray, settle: float):
    """Score p̂ against the truth through the method's output filter: the ASD over the floor
    per decade and the NEES of p, into ``row``; return the ASD's frequencies and values
    (None, None with 64 rows or fewer after ``settle``)."""
    fs = truth.fs
    taps = np.atleast_1d(np.asarray(est.attrs.get("output_filter", [1.0]), dtype=float))
    err = est.p - truth.filtered_p(taps, est.time)
    use = np.all(np.isfinite(err), axis=1) & (est.time > truth.t0 + settle)
    rate = _row_rate(est.time)
    decades: dict[str, list] = {}
    worst = math.nan
    f_asd = asd_err = None
    if use.sum() > 64:
        e = err[use] - err[use].mean(axis=0)
        f_asd, asd_err, n_avg = asd_log(e, rate, f_min=1e-4, f_max=0.5 * rate)
        f_hi = min(1.0, 0.5 * rate)
        for a in range(3):
            bands = asd_ratio_by_decade(f_asd, asd_err[:, a], floor[a], n_avg, f_min=f_asd[0], f_max=f_hi)
            decades[_AXES[a]] = [{"band_hz": [float(b["f_low"]), float(b["f_high"])],
                                  "ratio": float(b["ratio"]), "ratio_std": float(b["ratio_std"])}
                                 for b in bands]
        worst = max(d["ratio"] for axis in decades.values() for d in axis)
        stride = max(1, int(math.ceil(taps.size / fs * rate)))
        sel = np.flatnonzero(use)[::stride]
        cov_ok = np.all(np.isfinite(est.p_covariance[sel]), axis=(1, 2))
        sel = sel[cov_ok]
        ep = nees(err[sel] - err[use].mean(axis=0), est.p_covariance[sel])
        row["nees_p"] = float(ep.mean())
        row["nees_p_band"] = list(nees_band(3, ep.size))
        row["nees_p_samples"] = int(ep.size)
    row["asd_ratio_to_floor"] = decades
    row["asd_ratio_to_floor_max"] = None if math.isnan(worst) else float(worst)
    return f_asd, asd_err


def _plot(out_dir: Path, curves, bound, f0: float, floor: np.ndarray, duration: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"ls": "tab:blue", "kf": "tab:red"}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, c in curves.items():
        keep = c["time"] > 0
        colour = colours.get(name)
        ax.loglog(c["time"][keep], c["rel"][keep], color=colour, lw=0.8, label=f"{name}: |f̂ − f|/f")
        ax.loglog(c["time"][keep], c["std"][keep], "--", color=colour, lw=0.8, label=f"{name}: stated σ/f")
    t = np.logspace(0, math.log10(max(duration, 2.0)), 200)
    ax.loglog(t, bound.bound(t) / f0, color="0.3", lw=2.5, alpha=0.5, label="Cramér–Rao bound")
    save_figure(fig, ax, out_dir / "spin_convergence.png", "time [s]", "relative spin-frequency error")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, c in curves.items():
        if c["f"] is None:
            continue
        for a in range(3):
            ax.loglog(c["f"], c["asd"][:, a], lw=0.8, color=colours.get(name), alpha=(1.0, 0.7, 0.45)[a],
                      label=f"{name} {_AXES[a]}")
    for a in range(3):
        ax.axhline(float(floor[a]), color="0.3", lw=2.5, alpha=0.5, label="sensor-noise floor" if a == 0 else None)
    save_figure(fig, ax, out_dir / "mc_asd.png", "frequency [Hz]", "ASD of p̂ − p [m/√Hz]", ncol=2)


def format_table(results: dict[str, dict[str, Any]], checkpoints: Sequence[float] = CHECKPOINTS) -> str:
    """The scores as an aligned text table, one column per method."""
    names = list(results)

    def cell(value: Any, fmt: str) -> str:
        return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, fmt)

    rows: list[tuple[str, ...]] = [("", *names)]
    for t in checkpoints:
        key = f"{t:g}s"
        rows.append((f"|f̂−f|/f at {key}", *(cell(results[n].get(f"spin_rel_error_{key}"), ".3g") for n in names)))
        rows.append((f"  / Cramér–Rao at {key}", *(cell(results[n].get(f"crlb_ratio_{key}"), ".3g") for n in names)))
    def label(band: Sequence[float]) -> str:
        return f"MC ASD/floor {band[0]:.2g}–{band[1]:.2g} Hz"

    decades: dict[str, float] = {}
    for n in names:
        for d in results[n]["asd_ratio_to_floor"].get("x", []):
            decades.setdefault(label(d["band_hz"]), d["band_hz"][0])
    for text in sorted(decades, key=decades.get):
        vals = []
        for n in names:
            per = [next((d["ratio"] for d in results[n]["asd_ratio_to_floor"].get(a, [])
                         if label(d["band_hz"]) == text), None) for a in _AXES]
            vals.append("—" if any(v is None for v in per) else " ".join(f"{v:.2f}" for v in per))
        rows.append((text, *vals))
    rows.append(("NEES p (3 dof)", *(cell(results[n].get("nees_p"), ".2f") for n in names)))
    rows.append(("  95% band", *("—" if "nees_p_band" not in results[n] else
                                 f"{results[n]['nees_p_band'][0]:.2f}–{results[n]['nees_p_band'][1]:.2f}" for n in names)))
    rows.append(("NEES spin (1 dof)", *(cell(results[n].get("nees_spin"), ".2f") for n in names)))
    rows.append(("real-time factor", *(cell(results[n].get("real_time_factor"), ".0f") for n in names)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)).rstrip()
                     for r in rows)
