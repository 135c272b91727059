"""MC position and spin estimated over a sweep of undamped (and slowly damped) polhodes.

    python scenarios/polhode_sweep.py [--quick] [--polhode auto|on|off] [--seed N] [--grid]
        [--shape-seeds 2,3] [--noise-seeds 101,102] [--jobs 2] [--output out/polhode]

``scenarios/polhode.toml`` (``scenarios/paper.toml`` with the full sensor model, 12
sensors, a symmetric test mass k3 = 0 and the design rule met: f_s = 10.9 Hz, so the
polhode frequency f_p ≈ k1 f_s > 1 Hz). The sensors then see lines at −n f_s + j f_p.
For each case (k1, θ_p), shape seed and noise seed, both estimators run over the same
data (:func:`estimators.factory.make_estimator` with ``polhode=MODE``):

* MC: the ASD of p̂ − p (p through the method's output filter) per decade, 0.1 mHz (or
  20/T) to 1 Hz, over the floor 3 pm/√Hz·√diag((SᵀS)⁻¹); power-averaged over the runs
  of a case, the largest decade of the three axes reported (targets: kf ≤ 1.1, ls ≤ 1.2).
  NEES of p (3 dof, rows one filter length apart) with its 95% band.
* Spin (kf): |f̂ − f| over the Cramér–Rao bound at 20 / 100 / 1000 s, RMS over the runs
  (target ≤ 2), and the NEES of the stated σ with its 95% band. The bound is that of the
  plant's own lines in its white sensor noise (:func:`line_bound`: every line −n f_s +
  j f_p with f_s and f_p unknown, amplitudes and phases unknown); the harmonics-only
  bound (j = 0 lines, the bound of ``kalman_spin.py``) is given beside it.
* Spin (ls): |f̂ − f|/f at 20 s, largest over the runs (target < 1e-6).
* Cases: θ_p = 0 (control), 1e-4, 1e-3, 1e-2 rad at k1 = 0.1, and k1 = 0.127, 0.2, 0.3 at
  θ_p = 1e-2 (``--grid``: every pair), 1100 s each.
* With the estimators' polhode mode: ``polhode_detected`` and the error of the last
  ``polhode_frequency`` over its stated σ.

Damped: θ_p = θ_0 e^{−γt} from θ_0 = 1e-4 with γθ_0 = 0.6 µrad/s (the paper's limit,
Sec. V.B) and 10x slower (``spin.polhode_damping_rate`` is γ [1/s]), streamed over 3000 s
and 12000 s, until the lines are below the noise; p̂ − p of each method in 12 windows of W
seconds: the RMS where the largest polhode line (a(t) ≈ a(0)θ_p(t)/θ_0) stands ≥ 10x, 1–10x
and < 1x above the noise in a 1/W-wide bin (a vs S√(2/W)), and the largest step between the
means of consecutive windows over the step the floor gives, σ_Δ = S_p/√W (S_p the MC floor).

The plant is built once per (k1, θ_p, shape seed); each noise seed runs on a copy with
that seed's streams (:meth:`models.plant.Plant.reseeded`). Seeds: shapes 2, 3 and noise
101, 102 by default (``--seed S``: shapes from S, noise from 100 + S, skipping 1, 7 and 31,
the seeds the estimators were developed on). Writes ``mc_asd_theta_<θ>.png`` per θ_p (of
the k1 = 0.1 cases) and ``damped.png``; prints the table, then the JSON object last.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from estimators import METHODS, POLHODE_MODES
from estimators.base import Estimates
from estimators.factory import make_estimator
from estimators.metrics import asd_log, asd_ratio_by_decade, filtered_truth, mc_noise_floor_asd, nees, nees_band
from mgrs_fmu.cli.scripts import reporting
from mgrs_fmu.runs.plots import save_figure
from models.plant import Plant
from models.scenario import Scenario
from models.scenario_toml import load_scenario

SCENARIO = ROOT / "scenarios" / "polhode.toml"
DEVELOPMENT_SEEDS = frozenset({1, 7, 31})  # the estimators were tuned on these
PAPER_RATE = 0.6e-6  # rad/s: the paper's largest polhode decay rate (Sec. V.B)
CHECKPOINTS = (20.0, 100.0, 1000.0)
TARGETS = {"kf_asd": 1.1, "ls_asd": 1.2, "kf_crlb": 2.0, "ls_rel_20s": 1e-6}
STYLES = {"ls": ("tab:blue", ":"), "kf": ("tab:red", "-")}  # each method's colour and line in the plots

# θ_p cases at the first k1 (θ_p = 0: the control), k1 cases at the largest θ_p, run length [s], seeds
# per case, damped runs (θ_0, lengths at 0.6 and 0.06 µrad/s at θ_0, windows per run).
MODES = {
    "full": {"thetas": (0.0, 1e-4, 1e-3, 1e-2), "k1s": (0.1, 0.127, 0.2, 0.3), "duration": 1100.0,
             "shape_seeds": 2, "noise_seeds": 2,
             "damped": {"theta0": 1e-4, "durations": (3000.0, 12000.0), "windows": 12}},
    "quick": {"thetas": (1e-4, 1e-2), "k1s": (0.1,), "duration": 1100.0, "shape_seeds": 1, "noise_seeds": 2,
              "damped": {"theta0": 1e-4, "durations": (3000.0,), "windows": 12}},
}


# ------------------------------------------------------------------ plants and seeds
def seeds_from(base: int, count: int) -> list[int]:
    """``count`` seeds from ``base`` up, skipping the estimators' development seeds."""
    out, s = [], int(base)
    while len(out) < count:
        if s not in DEVELOPMENT_SEEDS:
            out.append(s)
        s += 1
    return out


def case_scenario(base: Scenario, *, k1: float, theta: float, shape_seed: int, noise_seed: int,
                  duration: float, damping_rate: float = 0.0, l_max: int | None = None) -> Scenario:
    """``base`` with this test mass, polhode angle [rad], damping γ [1/s] and seeds."""
    tm = {"k1": float(k1), "k3": 0.0, "shape_seed": int(shape_seed), **({} if l_max is None else {"l_max": int(l_max)})}
    sc = base.replace("testmass", **tm).replace("sensors", model="full")
    sc = sc.replace("spin", polhode_angle=float(theta), polhode_damping_rate=float(damping_rate))
    return sc.replace("simulation", seed=int(noise_seed), duration=float(duration))


def line_bound(plant: Plant, durations, *, harmonics_only: bool = False) -> np.ndarray:
    """Cramér–Rao bound on f_s from the plant's lines in its white sensor noise [Hz].

    Every line −n f_s + j f_p of peak amplitude a_k on sensor k brings the frequency
    information c·a_k²/(2σ²) with c = (2π)² N(N²−1)/(12 fs²) (Kay I, Sec. 3.11, as
    :func:`estimators.crlb.spin_frequency_crlb`), along the gradient (−n, j) of its
    frequency in (f_s, f_p). With f_p unknown, var f̂_s ≥ 1/(c (J_ss − J_sp²/J_pp)), J
    summed over lines and sensors; ``harmonics_only`` keeps the j = 0 lines (f_s alone).
    As :func:`estimators.crlb.harmonic_information`, only lines below fs/2 − 1 Hz count
    (the filtered lines the plant keeps above Nyquist alias; the estimators model none).
    """
    amp, n, j = plant.readout.line_amplitudes()
    fs = plant.sample_rate
    sigma = plant.scenario.sensors.noise_asd * math.sqrt(0.5 * fs)
    below = np.abs(plant.motion.line_frequencies(n, j)) < 0.5 * fs - 1.0
    snr = np.sum(amp**2, axis=0) / (2.0 * sigma**2) * below
    if harmonics_only:
        snr = snr * (j == 0)
    j_ss = float(np.sum(snr * n**2))
    j_sp = float(np.sum(snr * -n * j))
    j_pp = float(np.sum(snr * j**2))
    info = j_ss - (j_sp**2 / j_pp if j_pp > 0 else 0.0)
    big_n = np.round(np.asarray(durations, dtype=float) * fs)
    return np.sqrt(12.0 * fs**2 / ((2.0 * math.pi) ** 2 * big_n * (big_n**2 - 1.0) * info))


# ------------------------------------------------------------------ estimators
def _detected(out: Estimates) -> bool | None:
    """Whether the polhode stage found a polhode (None: no stage)."""
    value = out.attributes.get("polhode_detected")
    return None if value is None else bool(value)


def _estimator(plant: Plant, method: str, polhode: str):
    """The estimator ``method`` for ``plant``'s data, with polhode stage ``polhode``."""
    return make_estimator(method, plant.sample_rate, plant.sensor_direction, delay=plant.readout_delay,
                          polhode=polhode)


def _estimate(plant: Plant, method: str, z: np.ndarray, polhode: str) -> Estimates:
    est = _estimator(plant, method, polhode)
    first = est.step(z)
    return Estimates.concatenate([first, est.finish()], first)


def _mc_error(out: Estimates, p: np.ndarray, fs: float, settle: float) -> tuple[np.ndarray, np.ndarray]:
    """p̂ − p (p through the method's output filter) after ``settle`` [s]; its rows' mask."""
    taps = np.atleast_1d(np.asarray(out.attributes.get("output_filter", [1.0]), dtype=float))
    ref = filtered_truth(lambda a, b: p[a:b], p.shape[0], fs, taps, out.time)
    err = out.p - ref
    use = np.all(np.isfinite(err), axis=1) & (out.time > settle)
    return err, use


def _score_run(plant: Plant, chunk, out: Estimates, duration: float, settle: float = 20.0) -> dict[str, object]:
    """Figures of one method on one run (MC spectrum kept for the power average)."""
    fs = plant.sample_rate
    err, use = _mc_error(out, chunk.p, fs, settle)
    e = err[use] - err[use].mean(axis=0)
    rate = 1.0 / float(np.median(np.diff(out.time)))
    f, asd, n_avg = asd_log(e, rate, f_min=max(1e-4, 20.0 / duration), f_max=0.5 * rate)
    taps = np.atleast_1d(np.asarray(out.attributes.get("output_filter", [1.0]), dtype=float))
    stride = max(1, math.ceil(taps.size / fs * rate))
    sel = np.flatnonzero(use)[::stride]
    sel = sel[np.all(np.isfinite(out.p_covariance[sel]), axis=(1, 2))]
    ep = nees(err[sel] - err[use].mean(axis=0), out.p_covariance[sel])
    idx = np.clip(np.round((out.time + plant.readout_delay) * fs).astype(int), 0, chunk.z.shape[0] - 1)
    f_true = chunk.spin_frequency[idx]
    spin = {}
    for t in (*CHECKPOINTS, 20.0):
        if t > out.time[-1] + 1.0:
            continue
        i = int(np.argmin(np.abs(out.time - t)))
        spin[t] = (float(out.spin_frequency[i] - f_true[i]), float(out.spin_frequency_std[i]), float(f_true[i]))
    r: dict[str, object] = {"f": f, "asd": asd, "n_avg": n_avg, "nees_p_sum": float(ep.sum()),
                            "nees_p_samples": int(ep.size), "spin": spin, "detected": _detected(out)}
    if "polhode_frequency" in out.extras and chunk.polhode_frequency is not None:
        fp = np.asarray(out.extras["polhode_frequency"], dtype=float)
        sp = np.asarray(out.extras.get("polhode_frequency_std", np.full_like(fp, np.nan)), dtype=float)
        ok = np.flatnonzero(np.isfinite(fp))
        if ok.size:
            i = ok[-1]
            truth = float(chunk.polhode_frequency[idx[i]])
            r["polhode_frequency_error_hz"] = float(fp[i] - truth)
            r["polhode_frequency_std_hz"] = float(sp[i])
        r["polhode_rows_finite"] = float(ok.size / max(1, fp.size))
    return r


def run_case(base: Scenario, *, k1: float, theta: float, shape_seed: int, noise_seeds: list[int],
             duration: float, polhode: str, l_max: int | None = None) -> dict[str, object]:
    """One (k1, θ_p, shape seed): the plant once, each noise seed, both methods."""
    start = time.perf_counter()
    template = Plant(case_scenario(base, k1=k1, theta=theta, shape_seed=shape_seed, noise_seed=noise_seeds[0],
                                   duration=duration, l_max=l_max))
    build = time.perf_counter() - start
    fs = template.sample_rate
    floor = mc_noise_floor_asd(template.sensor_direction, template.scenario.sensors.noise_asd)
    checkpoints = [t for t in CHECKPOINTS if t <= duration]
    bounds = line_bound(template, checkpoints)
    harmonic = line_bound(template, checkpoints, harmonics_only=True)
    amp, _n, j = template.readout.line_amplitudes()
    runs = []
    for s in noise_seeds:
        plant = template.reseeded(s)
        chunk = plant.step(round(duration * fs))
        runs.append({m: _score_run(plant, chunk, _estimate(plant, m, chunk.z, polhode), duration) for m in METHODS})
        del chunk
    side = amp * (j != 0)[None]
    return {"k1": k1, "theta": theta, "shape_seed": shape_seed, "noise_seeds": list(noise_seeds),
            "polhode_frequency_hz": float(template.polhode_rate / (2 * math.pi)), "floor": floor.tolist(),
            "largest_polhode_line_m": float(side.max()), "sidebands": int(template.n_sidebands),
            "checkpoints": checkpoints, "crlb_hz": bounds.tolist(), "crlb_harmonics_hz": harmonic.tolist(),
            "runs": runs, "build_s": build, "wall_s": time.perf_counter() - start}


# ------------------------------------------------------------------ damped polhode
def run_damped(base: Scenario, *, k1: float, theta0: float, rate: float, shape_seed: int, noise_seed: int,
               duration: float, window: float, polhode: str, chunk_seconds: float = 100.0,
               l_max: int | None = None) -> dict[str, object]:
    """θ_p falling from ``theta0`` at ``rate`` [rad/s] at t = 0, streamed; p̂ − p in windows."""
    start = time.perf_counter()
    gamma = rate / theta0
    plant = Plant(case_scenario(base, k1=k1, theta=theta0, shape_seed=shape_seed, noise_seed=noise_seed,
                                duration=duration, damping_rate=gamma, l_max=l_max))
    fs = plant.sample_rate
    amp, _n, j = plant.readout.line_amplitudes()
    line0 = float((amp * (j != 0)[None]).max())  # largest polhode line at θ_0 [m]
    floor = mc_noise_floor_asd(plant.sensor_direction, plant.scenario.sensors.noise_asd)
    results, p, f_spin = _stream(plant, round(duration * fs), round(chunk_seconds * fs), polhode)
    noise = plant.scenario.sensors.noise_asd
    visible = noise * math.sqrt(2.0 / window)  # a line of this peak amplitude equals the noise in a 1/W bin
    edges = np.arange(0.0, duration + 1e-9, window)
    mid = 0.5 * (edges[1:] + edges[:-1])
    theta_mid = theta0 * np.exp(-gamma * mid)
    level = line0 * theta_mid / theta0 / visible
    out: dict[str, object] = {"k1": k1, "theta0": theta0, "rate_rad_s": rate, "damping_rate_1_s": gamma,
                              "duration_s": duration, "window_s": window, "shape_seed": shape_seed,
                              "noise_seed": noise_seed, "largest_polhode_line_m": line0, "floor": floor.tolist(),
                              "line_over_noise_end": float(level[-1]),
                              "window_mid_s": mid.tolist(), "theta_mid": theta_mid.tolist(),
                              "line_over_noise": level.tolist()}
    for m, res in results.items():
        shift = np.clip(np.round((res.time + plant.readout_delay) * fs).astype(int), 0, f_spin.size - 1)
        out[m] = _window_figures(res, p, f_spin[shift], fs, edges, level, floor / math.sqrt(window))
    out["wall_s"] = time.perf_counter() - start
    return out


def _stream(plant: Plant, total: int, step: int, polhode: str) -> tuple[dict[str, Estimates], np.ndarray,
                                                                        np.ndarray]:
    """Both methods over ``total`` samples of ``plant`` in chunks of ``step``: their estimates,
    the true p (total, 3) [m] and spin frequency (total,) [Hz]."""
    ests = {m: _estimator(plant, m, polhode) for m in METHODS}
    parts: dict[str, list[Estimates]] = {m: [] for m in METHODS}
    p = np.empty((total, 3))
    f_spin = np.empty(total)
    done = 0
    while done < total:
        chunk = plant.step(min(step, total - done))
        p[done: done + chunk.p.shape[0]] = chunk.p
        f_spin[done: done + chunk.p.shape[0]] = chunk.spin_frequency
        done += chunk.p.shape[0]
        for m, est in ests.items():
            parts[m].append(est.step(chunk.z))
    results = {}
    for m, est in ests.items():
        parts[m].append(est.finish())
        results[m] = Estimates.concatenate(parts[m], parts[m][0])
    return results, p, f_spin


def _window_figures(res: Estimates, p: np.ndarray, f_true: np.ndarray, fs: float, edges: np.ndarray,
                    level: np.ndarray, sigma_step: np.ndarray) -> dict[str, object]:
    """One method's p̂ − p per window (RMS where the line is visible, fading, below the noise;
    steps between the windows' means over ``sigma_step`` [m]) and its spin error after 20 s;
    ``f_true`` the true spin frequency at the estimator's rows [Hz]."""
    mid = 0.5 * (edges[1:] + edges[:-1])
    err, use = _mc_error(res, p, fs, 20.0)
    e = err - err[use].mean(axis=0)
    which = np.clip(np.searchsorted(edges, res.time, side="right") - 1, 0, mid.size - 1)
    means = np.full((mid.size, 3), np.nan)
    rms = np.full(mid.size, np.nan)
    for w in range(mid.size):
        rows = use & (which == w)
        if rows.sum() >= 2:
            means[w] = e[rows].mean(axis=0)
            rms[w] = float(np.sqrt(np.mean(e[rows] ** 2)))
    steps = np.abs(np.diff(means, axis=0)) / sigma_step
    good = np.all(np.isfinite(steps), axis=1)
    phase_rms = {}
    for name, sel in (("visible", level >= 10), ("fading", (level >= 1) & (level < 10)), ("below", level < 1)):
        sel = sel & np.isfinite(rms)
        phase_rms[name] = float(np.sqrt(np.mean(rms[sel] ** 2))) if sel.any() else None
    late = res.time > 20.0
    rel = np.abs(res.spin_frequency[late] - f_true[late]) / f_true[late]
    row = {"rms_m": phase_rms, "largest_step_sigma": float(steps[good].max()) if good.any() else None,
           "step_rms_sigma": float(np.sqrt(np.mean(steps[good] ** 2))) if good.any() else None,
           "windows": int(mid.size), "window_rms_m": rms.tolist(),
           "spin_rel_error_max_after_20s": float(rel.max()), "spin_rel_error_end": float(rel[-1]),
           "detected": _detected(res)}
    if "polhode_frequency" in res.extras:
        fp = np.asarray(res.extras["polhode_frequency"], dtype=float)
        row["polhode_rows_finite_per_window"] = [
            float(np.mean(np.isfinite(fp[which == w]))) if np.any(which == w) else None for w in range(mid.size)]
    return row


RUNS = {"case": run_case, "damped": run_damped}  # the tasks of :func:`run` by kind


# ------------------------------------------------------------------ summary
def _summarise(case_rows: list[dict]) -> tuple[dict[str, object], dict]:
    """Pool the shape seeds of one (k1, θ_p): the case's row, and each method's mean ASD."""
    first = case_rows[0]
    runs = [r for c in case_rows for r in c["runs"]]
    s: dict[str, object] = {"k1": first["k1"], "theta": first["theta"], "runs": len(runs),
                            "shape_seeds": [c["shape_seed"] for c in case_rows],
                            "noise_seeds": first["noise_seeds"],
                            "polhode_frequency_hz": first["polhode_frequency_hz"],
                            "largest_polhode_line_m": max(c["largest_polhode_line_m"] for c in case_rows),
                            "sidebands": max(c["sidebands"] for c in case_rows)}
    spectra = {}
    for m in METHODS:
        s[m], spectra[m] = _mc_summary([r[m] for r in runs], np.asarray(first["floor"]))
        s[m]["spin"] = _spin_summary(m, case_rows)
        s[m].update(_polhode_summary([r[m] for r in runs]))
    s["pass"] = _passes(s["kf"], s["ls"])
    return s, spectra


def _mc_summary(runs: list[dict], floor: np.ndarray) -> tuple[dict[str, object], tuple]:
    """The MC figures of one method over its runs: the ASD ratio to ``floor`` (power mean of
    the runs, and the worst single run), the NEES of p; and (f, ASD mean over the axes)."""
    f = runs[0]["f"]
    power = np.mean([r["asd"] ** 2 for r in runs], axis=0)
    n_avg = np.sum([r["n_avg"] for r in runs], axis=0)
    asd = np.sqrt(power)
    f_hi = min(1.0, float(f[-1]))
    decades = [asd_ratio_by_decade(f, asd[:, a], floor[a], n_avg, f_min=float(f[0]), f_max=f_hi) for a in range(3)]
    worst_run = max(max(d["ratio"] for d in asd_ratio_by_decade(f, r["asd"][:, a], floor[a], r["n_avg"],
                                                               f_min=float(f[0]), f_max=f_hi))
                    for r in runs for a in range(3))
    ns = sum(r["nees_p_samples"] for r in runs)
    worst = max((d for axis in decades for d in axis), key=lambda d: d["ratio"])
    rel20 = [abs(r["spin"][20.0][0]) / r["spin"][20.0][2] for r in runs if 20.0 in r["spin"]]
    row: dict[str, object] = {
        "asd_ratio_max": float(worst["ratio"]), "asd_ratio_max_std": float(worst["ratio_std"]),
        "asd_ratio_max_band_hz": [float(worst["f_low"]), float(worst["f_high"])],
        "asd_ratio_max_single_run": float(worst_run),
        "decades": [[{k: float(v) for k, v in d.items()} for d in axis] for axis in decades],
        "nees_p": sum(r["nees_p_sum"] for r in runs) / ns, "nees_p_band": list(nees_band(3, ns)),
        "nees_p_runs": [r["nees_p_sum"] / r["nees_p_samples"] for r in runs],
        "spin_rel_error_20s_max": float(max(rel20)) if rel20 else None,
    }
    return row, (f, np.sqrt(power.mean(axis=1)))


def _spin_summary(method: str, case_rows: list[dict]) -> list[dict[str, object]]:
    """The spin figures of ``method`` at each checkpoint: its error over the bound (RMS over
    the runs), the NEES of its stated σ, the largest relative error."""
    spin = []
    for c, t in enumerate(case_rows[0]["checkpoints"]):
        ratios, z2, rel = [], [], []
        for case in case_rows:
            for r in case["runs"]:
                e, sd, f0 = r[method]["spin"][t]
                ratios.append(e / case["crlb_hz"][c])
                z2.append((e / sd) ** 2 if sd > 0 else math.inf)
                rel.append(abs(e) / f0)
        spin.append({"time_s": t, "crlb_ratio_rms": float(np.sqrt(np.mean(np.square(ratios)))),
                     "crlb_hz": float(np.mean([cr["crlb_hz"][c] for cr in case_rows])),
                     "crlb_harmonics_hz": float(np.mean([cr["crlb_harmonics_hz"][c] for cr in case_rows])),
                     "nees_spin": float(np.mean(z2)), "nees_spin_band": list(nees_band(1, len(z2))),
                     "rel_error_max": float(max(rel))})
    return spin


def _polhode_summary(runs: list[dict]) -> dict[str, object]:
    """What the polhode stage of one method found over its runs: detections and f_p's error."""
    det = [r["detected"] for r in runs]
    fe = [r["polhode_frequency_error_hz"] / r["polhode_frequency_std_hz"] for r in runs
          if "polhode_frequency_error_hz" in r and r["polhode_frequency_std_hz"] > 0]
    fa = [abs(r["polhode_frequency_error_hz"]) for r in runs if "polhode_frequency_error_hz" in r]
    return {"polhode_detected": None if all(d is None for d in det) else sum(bool(d) for d in det),
            "polhode_frequency_nees": float(np.mean(np.square(fe))) if fe else None,
            "polhode_frequency_z_runs": [float(v) for v in fe],
            "polhode_frequency_error_max_hz": float(max(fa)) if fa else None}


def _passes(kf: dict, ls: dict) -> dict[str, bool]:
    """The targets met by a case's Kalman and batch-LS rows."""
    return {
        "kf_asd": kf["asd_ratio_max"] <= TARGETS["kf_asd"],
        "kf_crlb": all(x["crlb_ratio_rms"] <= TARGETS["kf_crlb"] for x in kf["spin"]),
        "kf_nees_spin": all(x["nees_spin_band"][0] <= x["nees_spin"] <= x["nees_spin_band"][1] for x in kf["spin"]),
        "kf_nees_p": kf["nees_p_band"][0] <= kf["nees_p"] <= kf["nees_p_band"][1],
        "ls_asd": ls["asd_ratio_max"] <= TARGETS["ls_asd"],
        "ls_rel_20s": ls["spin_rel_error_20s_max"] is not None and ls["spin_rel_error_20s_max"] < TARGETS["ls_rel_20s"],
    }


def _plot_theta(path: Path, theta: float, k1: float, spectra, floor: float, runs: int) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m in METHODS:
        f, asd = spectra[m]
        ax.loglog(f, asd, color=STYLES[m][0], lw=0.9, label=f"{m}: p̂ − p (power mean of axes and {runs} runs)")
    ax.axhline(floor, color="0.3", lw=2.5, alpha=0.5, label="sensor-noise floor")
    ax.axhline(1.1 * floor, color="tab:red", ls="--", lw=0.8, label="kf target 1.1 x floor")
    ax.axhline(1.2 * floor, color="tab:blue", ls="--", lw=0.8, label="ls target 1.2 x floor")
    ax.axvspan(1e-4, 1.0, color="0.9", zorder=0)
    ax.set_title(f"undamped polhode θ_p = {theta:g} rad, k1 = {k1:g}, full model, K = 12")
    save_figure(fig, ax, path, "frequency [Hz]", "ASD [m/√Hz]")


def _plot_damped(path: Path, damped: list[dict]) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for d, colour in zip(damped, ("tab:red", "tab:purple", "tab:green")):
        t = np.asarray(d["window_mid_s"])
        rate = f"{d['rate_rad_s'] * 1e6:g} µrad/s"
        for m in METHODS:
            rms = np.asarray(d[m]["window_rms_m"], dtype=float)
            ax.semilogy(t, rms / np.nanmin(rms), STYLES[m][1], color=colour, lw=1.0,
                        label=f"{m}, {rate}: RMS of p̂ − p per window / its least")
        ax.semilogy(t, d["line_over_noise"], "--", color=colour, lw=0.6,
                    label=f"{rate}: largest polhode line / noise in a 1/W bin")
    ax.axhline(1.0, color="0.3", lw=1.5, alpha=0.4)
    ax.set_title("damped polhode: θ_p = θ_0 exp(−γt)")
    save_figure(fig, ax, path, "time [s]", "[1]")


def _fmt(x, spec):
    return "—" if x is None else format(x, spec)


def _print_report(s) -> None:
    """Print the table of :func:`run`."""
    print(f"polhode mode: {s['polhode_mode']}; f_s = {s['spin_frequency_hz']:g} Hz; duration {s['duration_s']:g} s; "
          f"shape seeds {s['shape_seeds']}, noise seeds {s['noise_seeds']}; wall {s['wall_s']:.0f} s")
    cps = [f"{t:g}" for t in CHECKPOINTS]
    print(f"{'k1':>6} {'θ_p':>7} {'f_p Hz':>7} {'line m':>8} | {'kf ASD':>6} {'CRLB ' + '/'.join(cps):>20} "
          f"{'NEESf ' + '/'.join(cps):>22} {'NEESp':>12} | {'ls ASD':>6} {'ls rel 20s':>10} | pass")
    for c in s["cases"]:
        kf, ls = c["kf"], c["ls"]
        crlb = "/".join(f"{x['crlb_ratio_rms']:.3g}" for x in kf["spin"])
        nf = "/".join(f"{x['nees_spin']:.3g}" for x in kf["spin"])
        band = kf["nees_p_band"]
        failed = [k for k, v in c["pass"].items() if not v]
        print(f"{c['k1']:>6g} {c['theta']:>7.0e} {c['polhode_frequency_hz']:>7.4f} {c['largest_polhode_line_m']:>8.2e} | "
              f"{kf['asd_ratio_max']:>6.3f} {crlb:>20} {nf:>22} {kf['nees_p']:>5.3g}({band[0]:.2f}-{band[1]:.2f}) | "
              f"{ls['asd_ratio_max']:>6.3f} {_fmt(ls['spin_rel_error_20s_max'], '.2e'):>10} | "
              f"{'all' if not failed else 'FAIL ' + ','.join(failed)}")
        lo = "; ".join(f"{m} worst decade {c[m]['asd_ratio_max_band_hz'][0]:.2g}-{c[m]['asd_ratio_max_band_hz'][1]:.2g} Hz "
                       f"{c[m]['asd_ratio_max']:.3f}±{c[m]['asd_ratio_max_std']:.3f} (one run: "
                       f"{c[m]['asd_ratio_max_single_run']:.3f})" for m in METHODS)
        print(f"{'':>32}{lo}; bound at 20 s {kf['spin'][0]['crlb_hz']:.3g} Hz "
              f"(harmonics only {kf['spin'][0]['crlb_harmonics_hz']:.3g})")
        if kf["polhode_detected"] is not None:
            print(f"{'':>32}polhode detected kf {kf['polhode_detected']}/{c['runs']}, ls {ls['polhode_detected']}/"
                  f"{c['runs']}; f_p error max kf {_fmt(kf['polhode_frequency_error_max_hz'], '.2e')} Hz "
                  f"(NEES {_fmt(kf['polhode_frequency_nees'], '.2f')})")
    nees_band_spin = s["cases"][0]["kf"]["spin"][0]["nees_spin_band"] if s["cases"] else [math.nan] * 2
    print(f"(targets: kf ASD <= 1.1, CRLB <= 2, NEES spin in {nees_band_spin[0]:.2f}-{nees_band_spin[1]:.2f}; "
          f"ls ASD <= 1.2, rel. error < 1e-6)")
    for d in s["damped"]:
        print(f"damped θ_0 {d['theta0']:g} at {d['rate_rad_s'] * 1e6:g} µrad/s (γ {d['damping_rate_1_s']:.2g}/s), "
              f"{d['duration_s']:g} s, W = {d['window_s']:g} s, line/noise {d['line_over_noise'][0]:.3g} -> "
              f"{d['line_over_noise_end']:.3g}:")
        for m in METHODS:
            r = d[m]["rms_m"]
            print(f"   {m}: RMS visible/fading/below {_fmt(r['visible'], '.3g')}/{_fmt(r['fading'], '.3g')}/"
                  f"{_fmt(r['below'], '.3g')} m; largest window step {_fmt(d[m]['largest_step_sigma'], '.2f')} σ_Δ "
                  f"(RMS {_fmt(d[m]['step_rms_sigma'], '.2f')}, {d[m]['windows'] - 1} steps); spin rel. error max "
                  f"{d[m]['spin_rel_error_max_after_20s']:.2e}")


@reporting(_print_report)
def run(*, quick: bool = False, polhode: str = "auto", seed: int | None = None,
        shape_seeds: list[int] | None = None, noise_seeds: list[int] | None = None, grid: bool = False,
        jobs: int = 1, output: str | Path = "out/polhode", scenario_path: str | Path = SCENARIO,
        duration: float | None = None, damped_durations: tuple[float, ...] | None = None,
        damped_window: float | None = None,
        l_max: int | None = None, thetas: tuple[float, ...] | None = None,
        k1s: tuple[float, ...] | None = None) -> dict[str, object]:
    """Run the cases; return the table as a dict (and write the plots)."""
    start = time.perf_counter()
    mode = MODES["quick" if quick else "full"]
    base = load_scenario(scenario_path)
    shapes = shape_seeds or seeds_from(2 if seed is None else seed, mode["shape_seeds"])
    noises = noise_seeds or seeds_from(101 if seed is None else 100 + seed, mode["noise_seeds"])
    thetas = tuple(thetas or mode["thetas"])
    k1s = tuple(k1s or mode["k1s"])
    duration = float(duration or mode["duration"])
    pairs = ([(k, t) for k in k1s for t in thetas] if grid else
             [(k1s[0], t) for t in thetas] + [(k, thetas[-1]) for k in k1s[1:]])
    dm = mode["damped"]
    damped_durations = tuple(dm["durations"] if damped_durations is None else damped_durations)
    rates = (PAPER_RATE, PAPER_RATE / 10)[: len(damped_durations)]
    common = {"polhode": polhode, "l_max": l_max}
    tasks = [("case", {"k1": k, "theta": t, "shape_seed": s, "noise_seeds": noises, "duration": duration, **common})
             for k, t in pairs for s in shapes]
    tasks += [("damped", {"k1": k1s[0], "theta0": dm["theta0"], "rate": r, "shape_seed": shapes[0],
                          "noise_seed": noises[0], "duration": d, "window": float(damped_window or d / dm["windows"]),
                          **common}) for r, d in zip(rates, damped_durations)]
    results = _run_tasks(base, tasks, jobs, len(noises))
    cases, plots = _case_rows(pairs, tasks, results, Path(output), k1s[0])
    damped = [results[i] for i, (kind, _) in enumerate(tasks) if kind == "damped"]
    if damped:
        path = Path(output) / "damped.png"
        _plot_damped(path, damped)
        plots.append(str(path))
    return {"polhode_mode": polhode, "spin_frequency_hz": float(base.spin.frequency), "duration_s": duration,
            "shape_seeds": shapes, "noise_seeds": noises, "quick": quick, "targets": TARGETS,
            "cases": cases, "damped": damped, "plots": plots, "wall_s": time.perf_counter() - start, "jobs": jobs}


def _run_tasks(base: Scenario, tasks: list[tuple[str, dict]], jobs: int, runs_per_case: int) -> list[dict]:
    """Every task's result, in ``jobs`` worker processes; each noted on stderr when done."""
    # the longest first, so two workers finish together
    order = sorted(range(len(tasks)), key=lambda i: -(tasks[i][1]["duration"] * (4 if tasks[i][0] == "damped" else
                                                                                   runs_per_case)))
    results: list[dict] = [{}] * len(tasks)

    def note(i: int) -> None:
        kind, a = tasks[i]
        what = ", ".join(f"{k} {a[k]:g}" for k in ("k1", "theta", "theta0", "rate", "shape_seed", "duration") if k in a)
        print(f"polhode_sweep.py: {kind} {what} done ({results[i]['wall_s']:.0f} s)", file=sys.stderr, flush=True)

    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("fork")) as pool:
            futures = {pool.submit(RUNS[tasks[i][0]], base, **tasks[i][1]): i for i in order}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                note(futures[fut])
    else:
        for i in order:
            results[i] = RUNS[tasks[i][0]](base, **tasks[i][1])
            note(i)
    return results


def _case_rows(pairs: list[tuple[float, float]], tasks: list[tuple[str, dict]], results: list[dict],
               out_dir: Path, first_k1: float) -> tuple[list[dict], list[str]]:
    """The pooled row of each (k1, θ_p), and the ASD plot of each θ_p at the first k1."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cases, plots = [], []
    for k, t in pairs:
        rows = [results[i] for i, (kind, a) in enumerate(tasks) if kind == "case" and a["k1"] == k and a["theta"] == t]
        summary, spectra = _summarise(rows)
        summary["wall_s"] = float(sum(r["wall_s"] for r in rows))
        summary["build_s"] = float(sum(r["build_s"] for r in rows))
        cases.append(summary)
        if k == first_k1:
            path = out_dir / f"mc_asd_theta_{t:.0e}.png"
            _plot_theta(path, t, k, spectra, float(np.mean(rows[0]["floor"])), summary["runs"])
            plots.append(str(path))
    return cases, plots


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer cases, shorter runs")
    parser.add_argument("--polhode", choices=POLHODE_MODES, default="auto",
                        help="the estimators' polhode mode (default: auto)")
    parser.add_argument("--seed", type=int, help="base of the shape seeds (noise seeds from 100 + SEED)")
    parser.add_argument("--shape-seeds", type=_ints)
    parser.add_argument("--noise-seeds", type=_ints)
    parser.add_argument("--grid", action="store_true", help="every k1 with every θ_p (default: two sweeps)")
    parser.add_argument("--duration", type=float, help="undamped run length [s]")
    parser.add_argument("--damped-durations", type=_floats, help="run lengths [s] at 0.6 and 0.06 µrad/s")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--output", default="out/polhode")
    args = parser.parse_args(argv)
    s = run(quick=args.quick, polhode=args.polhode, seed=args.seed, shape_seeds=args.shape_seeds,
            noise_seeds=args.noise_seeds, grid=args.grid, duration=args.duration,
            damped_durations=args.damped_durations, jobs=args.jobs, output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
