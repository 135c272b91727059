"""The Kalman filter's attitude stage over attitude jitter, noise seeds and test-mass shapes.

    python scenarios/attitude.py [--duration 300] [--seeds 3] [--seed 101] [--shapes paper,seed4,rough]
        [--jitter 0,30,300] [--settle 60] [--polhode off] [--jobs 1] [--output out/attitude]

For each shape (:data:`SHAPES`: ``scenarios/paper.toml`` as it is, and variants of its
``[testmass]``; ``seedN`` is the paper's with ``shape_seed = N``) and attitude jitter level
(one-sided ASD [µrad/√Hz] per housing axis, corner 1 Hz), the plant is built once and run for
``--duration`` with each noise seed (:meth:`models.plant.Plant.reseeded`); the Kalman filter
(:func:`estimators.factory.make_estimator`) runs over the same data with the attitude stage
``"auto"`` and ``"off"``. Scored after ``--settle`` seconds (the stage learns its latitude
template from the first ~10 s of blocks):

* MC: the ASD of p̂ − p (p through the estimate's own output filter) over the floor
  3 pm/√Hz·√diag(S†S†ᵀ) (the scenario's ``noise_asd``), per decade 0.01–0.1 and 0.1–1 Hz
  and axis (target: within 10% at jitter up to 300 µrad/√Hz, 20% above).
* Tilt (auto): the error of the estimate's ``attitude`` against the plant's attitude (through
  the same output filter, at the row times plus the readout delay: the plant applies the
  attitude to each sample's lines as they leave the anti-alias filter, so it is not delayed),
  along the axes of its Cramér–Rao bound (:func:`models.systematics.scenario_tilt_bound`,
  principal axes across the spin, best read first); its ASD over 0.01–1 Hz (power mean of
  the two decades) against the bound (target: within 2×), and the scale, the regression of
  the estimate on the truth per axis (target: within 2% of 1).
* Spin: |f̂ − f|/f at 20 and 100 s, and its RMS over the seeds over the Cramér–Rao bound of
  the plant's harmonics in its white sensor noise, with the housing's rotation about the spin
  axis as the common phase noise it is (:class:`estimators.crlb.PhaseNoiseBound`; target:
  within 2×).
* NEES of p (rows one output filter apart, 95% band), and the real-time factor of each
  estimator (run length over the wall time of its ``step`` and ``finish``; target: auto at
  least half of off's on the same data).

Each cell is the mean over the seeds with their standard deviation (the spin over its bound:
the RMS); a cell of the ``auto`` rows that misses its target at jitter > 0 is marked ``!``.
At no jitter ``auto`` must leave the estimates of ``off``: the table says whether they are
equal bit for bit. Noise seeds from 101 by default, not those the stage was developed on;
``--polhode`` sets both runs' polhode stage (``auto`` also reports whether it took the
jitter for a polhode); ``--jobs`` runs the levels in worker processes. Writes
``jitter_<level>urad.png`` per level (a row per shape: the MC error ASD of both modes
against the floor, and the tilt error ASD against its bound); prints the tables, then the
JSON object last.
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

from estimators import POLHODE_MODES
from estimators.base import Estimates
from estimators.crlb import HarmonicInformation, PhaseNoiseBound
from estimators.factory import make_estimator
from estimators.metrics import asd_log, asd_ratio_by_decade, filtered_truth, mc_noise_floor_asd, nees, nees_band
from mgrs_fmu.cli.scripts import reporting
from models.plant import Plant
from models.scenario import Scenario
from models.scenario_toml import load_scenario
from models.systematics import TiltBound, scenario_tilt_bound

SCENARIO = ROOT / "scenarios" / "paper.toml"
SHAPES = {  # name -> [testmass] keys changed from the paper's
    "paper": {},
    "seed4": {"shape_seed": 4},
    "rough": {"shape_seed": 5, "mc_offset_rms": 100e-9, "shape_amplitude": 60e-9},
}
MODES = ("auto", "off")
DECADES = ((0.01, 0.1), (0.1, 1.0))  # MC bands [Hz]
TILT_BAND = (0.01, 1.0)  # [Hz]
CHECKPOINTS = (20.0, 100.0)  # [s]
CORNER = 1.0  # jitter corner [Hz]
TARGETS = {"mc": 1.1, "mc_large": 1.2, "large_jitter": 300e-6, "tilt": 2.0, "scale": 0.02, "spin_crlb": 2.0,
           "rtf": 0.5}


# ------------------------------------------------------------------ shapes and plants
def shape_keys(name: str) -> dict[str, float]:
    """The ``[testmass]`` keys of shape ``name`` (:data:`SHAPES`, or ``seedN``)."""
    if name in SHAPES:
        return dict(SHAPES[name])
    if name.startswith("seed") and name[4:].isdigit():
        return {"shape_seed": int(name[4:])}
    raise ValueError(f"shapes: expected names from {', '.join(SHAPES)} or seedN, got {name!r}")


def level_scenario(base: Scenario, shape: str, jitter: float, duration: float) -> Scenario:
    """``base`` with this shape and jitter [rad/√Hz] (corner :data:`CORNER`) for ``duration`` [s]."""
    sc = base.replace("testmass", **shape_keys(shape)) if shape_keys(shape) else base
    sc = sc.replace("attitude", jitter_asd=float(jitter), jitter_corner=CORNER if jitter > 0 else 0.0)
    return sc.replace("simulation", duration=float(duration))


def spin_bound(plant: Plant, rotation: np.ndarray | None):
    """The Cramér–Rao bound on the spin frequency (``.bound(T)`` [Hz]) of the plant's harmonics
    n >= 1 below Nyquist − 1 Hz in its white sensor noise; with ``rotation`` (n,) [rad], the
    housing's rotation about the spin axis, as a common phase noise."""
    amp, n, j = plant.readout.line_amplitudes()
    fs = plant.sample_rate
    sigma = plant.scenario.sensors.noise_asd * math.sqrt(0.5 * fs)
    use = (j == 0) & (n >= 1) & (np.abs(plant.motion.line_frequencies(n, j)) < 0.5 * fs - 1.0)
    a = amp[:, use]
    harmonic = np.broadcast_to(n, use.shape)[use]
    information = float(np.sum((harmonic * a) ** 2)) / (2.0 * sigma**2)
    info = HarmonicInformation(a, np.full(a.shape, sigma), information, fs)
    return info if rotation is None else PhaseNoiseBound(info, rotation)


# ------------------------------------------------------------------ one run
def _estimate(plant: Plant, z: np.ndarray, attitude: str, polhode: str) -> tuple[Estimates, float]:
    """The Kalman filter over ``z`` with this attitude stage; its rows and wall time [s]."""
    est = make_estimator("kf", plant.sample_rate, plant.sensor_direction, delay=plant.readout_delay,
                         attitude=attitude, polhode=polhode)
    start = time.perf_counter()
    first = est.step(z)
    out = Estimates.concatenate([first, est.finish()], first)
    return out, time.perf_counter() - start


def _through_filter(out: Estimates, series: np.ndarray, fs: float, shift: float) -> np.ndarray:
    """A truth series (n, C) through the estimate's output filter at its row times + ``shift`` [s]."""
    taps = np.atleast_1d(np.asarray(out.attributes.get("output_filter", [1.0]), dtype=float))
    return filtered_truth(lambda a, b: series[a:b], series.shape[0], fs, taps, out.time + shift)


def _decade_ratios(f: np.ndarray, asd: np.ndarray, floor: float, n_avg: np.ndarray) -> tuple[list, list]:
    """The ASD over ``floor`` in each of :data:`DECADES` (power mean within it) and its 1σ
    statistical uncertainty [1]."""
    rows = [asd_ratio_by_decade(f, asd, floor, n_avg, f_min=lo, f_max=hi)[0] for lo, hi in DECADES]
    return [float(d["ratio"]) for d in rows], [float(d["ratio_std"]) for d in rows]


def _mc_scores(out: Estimates, chunk, fs: float, floor: np.ndarray, settle: float) -> dict[str, object]:
    """The MC error's ratio to the floor (3 axes × decades), its spectrum and the NEES of p."""
    err = out.p - _through_filter(out, chunk.p, fs, 0.0)
    use = np.all(np.isfinite(err), axis=1) & (out.time > settle)
    e = err[use] - err[use].mean(axis=0)
    rate = 1.0 / float(np.median(np.diff(out.time)))
    f, asd, n_avg = asd_log(e, rate, f_min=DECADES[0][0], f_max=0.5 * rate)
    ratios, stds = zip(*(_decade_ratios(f, asd[:, a], floor[a], n_avg) for a in range(3)))
    taps = np.atleast_1d(np.asarray(out.attributes.get("output_filter", [1.0]), dtype=float))
    sel = np.flatnonzero(use)[:: max(1, math.ceil(taps.size / fs * rate))]
    sel = sel[np.all(np.isfinite(out.p_covariance[sel]), axis=(1, 2))]
    ep = nees(err[sel] - err[use].mean(axis=0), out.p_covariance[sel])
    return {"mc": list(ratios), "mc_std": list(stds), "mc_f": f, "mc_asd": asd, "nees_p_sum": float(ep.sum()),
            "nees_p_samples": int(ep.size)}


def _tilt_scores(out: Estimates, chunk, plant: Plant, axes: np.ndarray, bound: np.ndarray,
                 settle: float) -> dict[str, object] | None:
    """The tilt error along the bound's ``axes`` (2, 3): its ASD over 0.01–1 Hz [rad/√Hz] and
    over the bound, its spectrum, and the scale per axis; None without a tilt estimate."""
    tilt = out.extras.get("attitude")
    if tilt is None or not np.any(np.isfinite(tilt)):
        return None
    truth = _through_filter(out, chunk.attitude, plant.sample_rate, plant.readout_delay) @ axes.T
    est = np.asarray(tilt) @ axes.T
    use = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(truth), axis=1) & (out.time > settle)
    err = est[use] - truth[use]
    e = err - err.mean(axis=0)
    rate = 1.0 / float(np.median(np.diff(out.time)))
    f, asd, n_avg = asd_log(e, rate, f_min=TILT_BAND[0], f_max=0.5 * rate)
    ratio = []
    for a in range(2):
        rows = asd_ratio_by_decade(f, asd[:, a], bound[a], n_avg, f_min=TILT_BAND[0], f_max=TILT_BAND[1])
        value = np.array([d["ratio"] for d in rows], dtype=float)
        weight = np.array([d["n_points"] for d in rows], dtype=float) * np.isfinite(value)
        ratio.append(float(np.sqrt(np.nansum(weight * value**2) / weight.sum())) if weight.sum() else math.nan)
    t = truth[use] - truth[use].mean(axis=0)
    x = est[use] - est[use].mean(axis=0)
    scale = [float(x[:, a] @ t[:, a] / (t[:, a] @ t[:, a])) for a in range(2)]
    return {"tilt_ratio": ratio, "tilt_asd": [float(r * b) for r, b in zip(ratio, bound)], "scale": scale,
            "tilt_f": f, "tilt_err_asd": asd, "tilt_truth_asd": asd_log(t, rate, f_min=TILT_BAND[0],
                                                                         f_max=0.5 * rate)[1]}


def _spin_scores(out: Estimates, chunk, plant: Plant, bound) -> dict[str, list[float]]:
    """|f̂ − f|/f at :data:`CHECKPOINTS` and over the bound there."""
    fs = plant.sample_rate
    idx = np.clip(np.round((out.time + plant.readout_delay) * fs).astype(int), 0, chunk.z.shape[0] - 1)
    f_true = chunk.spin_frequency[idx]
    rel, crlb = [], []
    for t in CHECKPOINTS:
        i = int(np.argmin(np.abs(out.time - t)))
        err = abs(float(out.spin_frequency[i] - f_true[i])) if t <= out.time[-1] + 1.0 else math.nan
        rel.append(err / float(f_true[i]))
        crlb.append(err / float(bound.bound(t)))
    return {"spin_rel": rel, "spin_crlb": crlb}


def _score(plant: Plant, chunk, out: Estimates, wall: float, tilt_bound, spin, settle: float,
           floor: np.ndarray) -> dict[str, object]:
    """Every figure of one estimate."""
    r = _mc_scores(out, chunk, plant.sample_rate, floor, settle)
    r.update(_spin_scores(out, chunk, plant, spin))
    tilt = _tilt_scores(out, chunk, plant, tilt_bound.axes, tilt_bound.asd, settle)
    r["tilt"] = tilt
    r["rtf"] = chunk.z.shape[0] / plant.sample_rate / wall
    detected = out.attributes.get("polhode_detected")
    r["polhode_detected"] = None if detected is None else bool(detected)
    return r


def run_level(base: Scenario, *, shape: str, jitter: float, seeds: list[int], duration: float, settle: float,
              polhode: str, tilt_bound: TiltBound | None = None) -> dict[str, object]:
    """One (shape, jitter [rad/√Hz]): the plant once, each noise seed, both attitude modes;
    ``tilt_bound`` the shape's (:func:`models.systematics.scenario_tilt_bound`, computed if None)."""
    start = time.perf_counter()
    scenario = level_scenario(base, shape, jitter, duration)
    template = Plant(scenario, seed=seeds[0])
    tilt_bound = tilt_bound or scenario_tilt_bound(scenario)
    floor = mc_noise_floor_asd(template.sensor_direction, scenario.sensors.noise_asd)
    axis = np.asarray(scenario.spin.axis, dtype=float) / np.linalg.norm(scenario.spin.axis)
    runs = []
    for s in seeds:
        plant = template.reseeded(s)
        chunk = plant.step(round(duration * plant.sample_rate))
        spin = spin_bound(plant, chunk.attitude @ axis if jitter > 0 else None)
        outs = {m: _estimate(plant, chunk.z, m, polhode) for m in MODES}
        row = {m: _score(plant, chunk, o, w, tilt_bound, spin, settle, floor) for m, (o, w) in outs.items()}
        row["auto_equals_off"] = all(np.array_equal(getattr(outs["auto"][0], k), getattr(outs["off"][0], k))
                                     for k in ("time", "p", "p_covariance", "spin_frequency"))
        runs.append(row)
        del chunk, outs
    return {"shape": shape, "jitter": jitter, "seeds": list(seeds), "floor": floor.tolist(),
            "testmass": {k: getattr(scenario.testmass, k) for k in ("shape_seed", "mc_offset_rms", "shape_amplitude")},
            "tilt_bound": tilt_bound.asd.tolist(), "tilt_axes": tilt_bound.axes.tolist(), "runs": runs,
            "wall_s": time.perf_counter() - start}


# ------------------------------------------------------------------ summary
def _stats(values) -> list[float]:
    """Mean and standard deviation (ddof 1; NaN for one value) over the seeds, per cell."""
    v = np.asarray(values, dtype=float)
    sd = v.std(axis=0, ddof=1) if v.shape[0] > 1 else np.full(v.shape[1:], np.nan)
    return [v.mean(axis=0).tolist(), sd.tolist()]


def _mode_summary(runs: list[dict]) -> dict[str, object]:
    """A mode's figures over its seeds (mean, sd) and the targets it misses."""
    s: dict[str, object] = {k: _stats([r[k] for r in runs]) for k in ("mc", "spin_rel", "rtf")}
    crlb = np.sqrt(np.mean(np.square([r["spin_crlb"] for r in runs]), axis=0))  # RMS over the seeds
    s["spin_crlb"] = [crlb.tolist(), np.full(crlb.shape, np.nan).tolist()]
    s["mc_statistical"] = (np.sqrt(np.mean(np.square([r["mc_std"] for r in runs]), axis=0)) / math.sqrt(len(runs))
                           ).tolist()  # 1σ of the mean from the spectra's own averages
    ns = sum(r["nees_p_samples"] for r in runs)
    s["nees_p"] = sum(r["nees_p_sum"] for r in runs) / max(1, ns)
    s["nees_p_band"] = list(nees_band(3, max(1, ns)))
    tilts = [r["tilt"] for r in runs]
    s["tilt"] = None if any(t is None for t in tilts) else {k: _stats([t[k] for t in tilts])
                                                            for k in ("tilt_asd", "tilt_ratio", "scale")}
    detected = [r["polhode_detected"] for r in runs]
    s["polhode_detected"] = None if all(d is None for d in detected) else sum(bool(d) for d in detected)
    return s


def _misses(s: dict, jitter: float, rtf_off: float) -> dict[str, object]:
    """Which targets the auto row of a level misses (jitter > 0): per figure, a mask of cells."""
    mc_target = TARGETS["mc"] if jitter <= TARGETS["large_jitter"] else TARGETS["mc_large"]
    out = {"mc": (np.asarray(s["mc"][0]) > mc_target).tolist(),
           "spin_crlb": (np.asarray(s["spin_crlb"][0]) > TARGETS["spin_crlb"]).tolist(),
           "rtf": bool(s["rtf"][0] < TARGETS["rtf"] * rtf_off),
           "nees_p": not (s["nees_p_band"][0] <= s["nees_p"] <= s["nees_p_band"][1])}
    t = s["tilt"]
    out["tilt_ratio"] = [True, True] if t is None else (np.asarray(t["tilt_ratio"][0]) > TARGETS["tilt"]).tolist()
    out["scale"] = [True, True] if t is None else (np.abs(np.asarray(t["scale"][0]) - 1) > TARGETS["scale"]).tolist()
    return out


def summarise(level: dict) -> tuple[dict[str, object], dict]:
    """A level's row (both modes) and the spectra for its plot (power mean over the seeds)."""
    runs = level["runs"]
    row = {k: level[k] for k in ("shape", "jitter", "seeds", "floor", "testmass", "tilt_bound", "tilt_axes", "wall_s")}
    for m in MODES:
        row[m] = _mode_summary([r[m] for r in runs])
    row["auto_equals_off"] = all(r["auto_equals_off"] for r in runs)
    if level["jitter"] > 0:
        row["misses"] = _misses(row["auto"], level["jitter"], row["off"]["rtf"][0])
    spectra = {m: _power_mean(runs, m, "mc_f", "mc_asd") for m in MODES}
    if all(r["auto"]["tilt"] is not None for r in runs):
        tilts = [{"tilt": r["auto"]["tilt"]} for r in runs]
        spectra["tilt"] = _power_mean(tilts, "tilt", "tilt_f", "tilt_err_asd")
        spectra["truth"] = _power_mean(tilts, "tilt", "tilt_f", "tilt_truth_asd")
    return row, spectra


def _power_mean(runs: list[dict], mode: str, f_key: str, asd_key: str) -> tuple[np.ndarray, np.ndarray]:
    """The power mean over ``runs`` of a spectrum, on the first run's frequencies."""
    f = runs[0][mode][f_key]
    power = [np.column_stack([np.interp(f, r[mode][f_key], r[mode][asd_key][:, a] ** 2)
                              for a in range(r[mode][asd_key].shape[1])]) for r in runs]
    return f, np.sqrt(np.mean(power, axis=0))


# ------------------------------------------------------------------ report
def _cell(stats, index, miss=None, spec=".3g") -> str:
    mean, sd = (float(np.asarray(x, dtype=float)[index]) for x in stats)
    text = "—" if not math.isfinite(mean) else format(mean, spec) + ("" if not math.isfinite(sd) else
                                                                     "±" + format(sd, ".2g"))
    return text + ("!" if miss else "")


def _mc_table(rows: list[dict]) -> None:
    bands = " ".join(f"{lo:g}-{hi:g} Hz x/y/z".center(32) for lo, hi in DECADES)
    print(f"MC error ASD / floor (mean±sd over seeds; ! misses the target)\n{'shape':>8} {'µrad/√Hz':>8} {'mode':>4} "
          f"| {bands}")
    for r in rows:
        for m in MODES:
            none = np.zeros((3, len(DECADES)), bool)
            miss = np.asarray(r.get("misses", {}).get("mc", none)) if m == "auto" else none
            cells = [" ".join(_cell(r[m]["mc"], (a, d), miss[a][d]) for a in range(3)) for d in range(len(DECADES))]
            print(f"{r['shape']:>8} {r['jitter'] * 1e6:>8g} {m:>4} | " + " | ".join(c.center(32) for c in cells))


def _tilt_table(rows: list[dict]) -> None:
    print("tilt (auto) along the bound's axes a1 (best read), a2; spin |f̂-f|/f and over its bound at "
          f"{'/'.join(f'{t:g}' for t in CHECKPOINTS)} s; NEES p (auto); real-time factor auto/off")
    print(f"{'shape':>8} {'µrad/√Hz':>8} | {'bound a1/a2':>11} {'error a1/a2 µrad/√Hz':>24} {'/bound':>20} "
          f"{'scale':>24} | {'spin rel auto':>20} {'/bound auto':>18} {'off':>18} | {'NEES p':>16} | {'RTF':>12}")
    for r in rows:
        a, miss = r["auto"], r.get("misses", {})
        t = a["tilt"]
        bound = "/".join(f"{b * 1e6:.3g}" for b in r["tilt_bound"])
        if t is None:
            tilt = f"{'—':>24} {'—':>20} {'—':>24}"
        else:
            err = "/".join(f"{m * 1e6:.3g}±{s * 1e6:.2g}" if math.isfinite(s) else f"{m * 1e6:.3g}"
                           for m, s in zip(*t["tilt_asd"]))
            ratio = "/".join(_cell(t["tilt_ratio"], i, miss.get("tilt_ratio", [0, 0])[i]) for i in range(2))
            scale = "/".join(_cell(t["scale"], i, miss.get("scale", [0, 0])[i], ".4f") for i in range(2))
            tilt = f"{err:>24} {ratio:>20} {scale:>24}"
        rel = "/".join(_cell(a["spin_rel"], i, None, ".2g") for i in range(len(CHECKPOINTS)))
        crlb = ["/".join(_cell(r[m]["spin_crlb"], i, m == "auto" and miss.get("spin_crlb", [0, 0])[i], ".3g")
                         for i in range(len(CHECKPOINTS))) for m in MODES]
        band = f"({a['nees_p_band'][0]:.2f}-{a['nees_p_band'][1]:.2f})"
        nees_cell = f"{a['nees_p']:.3g}{'!' if miss.get('nees_p') else ''}{band}"
        rtf = f"{a['rtf'][0]:.0f}{'!' if miss.get('rtf') else ''}/{r['off']['rtf'][0]:.0f}"
        print(f"{r['shape']:>8} {r['jitter'] * 1e6:>8g} | {bound:>11} {tilt} | {rel:>20} {crlb[0]:>18} {crlb[1]:>18} | "
              f"{nees_cell:>16} | {rtf:>12}")


def _print_report(s) -> None:
    """Print the tables of :func:`run`."""
    print(f"K = 12, {s['duration_s']:g} s, scored after {s['settle_s']:g} s; noise seeds {s['seeds']}; "
          f"jitter corner {CORNER:g} Hz; polhode stage {s['polhode']}; wall {s['wall_s']:.0f} s")
    for name in s["shapes"]:
        r = next(x for x in s["levels"] if x["shape"] == name)
        tm = r["testmass"]
        print(f"shape {name}: shape_seed {tm['shape_seed']}, mc_offset_rms {tm['mc_offset_rms'] * 1e9:g} nm, "
              f"shape_amplitude {tm['shape_amplitude'] * 1e9:g} nm; floor "
              f"{'/'.join(f'{x * 1e12:.3g}' for x in r['floor'])} pm/√Hz; tilt bound axes "
              f"{'; '.join(' '.join(f'{c:+.2f}' for c in ax) for ax in r['tilt_axes'])}")
    _mc_table(s["levels"])
    _tilt_table(s["levels"])
    for r in s["levels"]:
        if r["jitter"] == 0:
            print(f"{r['shape']}, no jitter: auto equals off bit for bit: {r['auto_equals_off']}")
        if r["auto"]["polhode_detected"] is not None:
            print(f"{r['shape']}, {r['jitter'] * 1e6:g} µrad/√Hz: polhode detected in "
                  f"{r['auto']['polhode_detected']}/{len(r['seeds'])} runs (auto), {r['off']['polhode_detected']} (off)")
    print(f"(targets: MC <= {TARGETS['mc']:g} x floor per decade up to {TARGETS['large_jitter'] * 1e6:g} µrad/√Hz, "
          f"{TARGETS['mc_large']:g} above; tilt error <= {TARGETS['tilt']:g} x bound; scale within "
          f"{TARGETS['scale']:.0%}; spin <= {TARGETS['spin_crlb']:g} x bound; NEES p in its band; real-time factor "
          f"auto >= {TARGETS['rtf']:g} x off; marked at jitter > 0 only)")


# ------------------------------------------------------------------ plots
def _plot_level(path: Path, rows: list[dict], spectra: list[dict]) -> None:
    """One jitter level: per shape, the MC error ASD of both modes against the floor (left) and
    the tilt error ASD against its bound (right)."""
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 4 * len(rows)), squeeze=False)
    colours = ("tab:blue", "tab:orange", "tab:green")
    for (left, right), r, sp in zip(axes, rows, spectra):
        for m, style in zip(MODES, ("-", ":")):
            f, asd = sp[m]
            for a in range(3):
                left.loglog(f, asd[:, a], style, color=colours[a], lw=0.9, label=f"{m}: p̂ − p, {'xyz'[a]}")
        for a in range(3):
            left.axhline(r["floor"][a], color=colours[a], lw=2.5, alpha=0.3)
        left.axhline(TARGETS["mc"] * max(r["floor"]), color="k", ls="--", lw=0.8, label=f"{TARGETS['mc']:g} x floor")
        left.set_title(f"{r['shape']}: MC error, {r['jitter'] * 1e6:g} µrad/√Hz jitter, {len(r['seeds'])} seed(s)")
        _label(left, "ASD [m/√Hz]")
        if "tilt" in sp:
            for a in range(2):
                f, asd = sp["tilt"]
                right.loglog(f, asd[:, a], color=colours[a], lw=0.9, label=f"tilt error, a{a + 1}")
                right.loglog(*(sp["truth"][0], sp["truth"][1][:, a]), color=colours[a], lw=0.6, alpha=0.4,
                             label=f"tilt (truth, filtered), a{a + 1}")
                right.axhline(r["tilt_bound"][a], color=colours[a], lw=2.5, alpha=0.3,
                              label=f"Cramér–Rao bound a{a + 1}")
                right.axhline(TARGETS["tilt"] * r["tilt_bound"][a], color=colours[a], ls="--", lw=0.8)
        else:
            right.text(0.5, 0.5, "no tilt estimate (the stage did not act)", ha="center", transform=right.transAxes)
        right.set_title(f"{r['shape']}: tilt error (auto) against its bound")
        _label(right, "ASD [rad/√Hz]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _label(ax, ylabel: str) -> None:
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(ylabel)
    ax.axvspan(DECADES[0][0], DECADES[-1][1], color="0.92", zorder=0)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, ncol=2)


# ------------------------------------------------------------------ run
def check_options(*, duration: float, settle: float, seeds: int, shapes: list[str], jitter: tuple[float, ...],
                  polhode: str) -> None:
    """Refuse options the run cannot use, naming the option (ValueError)."""
    for name in shapes:
        shape_keys(name)
    if not shapes:
        raise ValueError("shapes: expected at least one shape, got none")
    if not jitter or any(not math.isfinite(j) or j < 0 for j in jitter):
        raise ValueError(f"jitter: expected levels >= 0 µrad/√Hz, got {[j * 1e6 for j in jitter]}")
    if seeds < 1:
        raise ValueError(f"seeds: expected at least 1, got {seeds}")
    if not (math.isfinite(settle) and settle >= 0):
        raise ValueError(f"settle: expected a time >= 0 s, got {settle}")
    if not (math.isfinite(duration) and duration >= settle + 20.0):
        raise ValueError(f"duration: expected at least settle + 20 s = {settle + 20:g} s, got {duration}")
    if polhode not in POLHODE_MODES:
        raise ValueError(f"polhode: expected one of {', '.join(POLHODE_MODES)}, got {polhode!r}")


@reporting(_print_report)
def run(*, duration: float = 300.0, seeds: int = 3, seed: int = 101, shapes: list[str] | None = None,
        jitter: tuple[float, ...] = (0.0, 30e-6, 300e-6), settle: float = 60.0, polhode: str = "off", jobs: int = 1,
        output: str | Path = "out/attitude", scenario_path: str | Path = SCENARIO,
        l_max: int | None = None) -> dict[str, object]:
    """Run every (shape, jitter [rad/√Hz]) level; return the table as a dict (and write the plots)."""
    start = time.perf_counter()
    shapes = list(shapes or ("paper", "seed4", "rough"))
    check_options(duration=duration, settle=settle, seeds=seeds, shapes=shapes, jitter=tuple(jitter), polhode=polhode)
    base = load_scenario(scenario_path)
    if l_max is not None:
        base = base.replace("testmass", l_max=int(l_max))
    noise = list(range(int(seed), int(seed) + int(seeds)))
    bounds = {s: scenario_tilt_bound(level_scenario(base, s, 0.0, duration)) for s in shapes}  # jitter does not enter
    tasks = [{"shape": s, "jitter": float(j), "seeds": noise, "duration": float(duration), "settle": float(settle),
              "polhode": polhode, "tilt_bound": bounds[s]} for s in shapes for j in jitter]
    levels = _run_tasks(base, tasks, jobs)
    rows, spectra = zip(*(summarise(level) for level in levels))
    out_dir = Path(output)
    out_dir.mkdir(parents=True, exist_ok=True)
    plots = []
    for j in jitter:
        pick = [i for i, r in enumerate(rows) if r["jitter"] == float(j)]
        path = out_dir / f"jitter_{j * 1e6:g}urad.png"
        _plot_level(path, [rows[i] for i in pick], [spectra[i] for i in pick])
        plots.append(str(path))
    return {"duration_s": float(duration), "settle_s": float(settle), "seeds": noise, "shapes": shapes,
            "jitter_rad_rthz": [float(j) for j in jitter], "polhode": polhode, "targets": TARGETS,
            "levels": list(rows), "plots": plots, "jobs": jobs, "wall_s": time.perf_counter() - start}


def _run_tasks(base: Scenario, tasks: list[dict], jobs: int) -> list[dict]:
    """Every level's result, in order, in ``jobs`` worker processes; each noted on stderr."""
    results: list[dict] = [{}] * len(tasks)

    def note(i: int) -> None:
        r = results[i]
        print(f"attitude.py: {r['shape']}, {r['jitter'] * 1e6:g} µrad/√Hz done ({r['wall_s']:.0f} s)",
              file=sys.stderr, flush=True)

    if jobs > 1:
        order = sorted(range(len(tasks)), key=lambda i: -tasks[i]["jitter"])  # the stage acting is the costlier
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("fork")) as pool:
            futures = {pool.submit(run_level, base, **tasks[i]): i for i in order}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                note(futures[fut])
    else:
        for i, task in enumerate(tasks):
            results[i] = run_level(base, **task)
            note(i)
    return results


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="run length [s] (default 300)")
    parser.add_argument("--seeds", type=int, default=3, help="noise seeds per level (default 3)")
    parser.add_argument("--seed", type=int, default=101, help="first noise seed (default 101)")
    parser.add_argument("--shapes", default="paper,seed4,rough",
                        help=f"comma-separated shapes: {', '.join(SHAPES)} or seedN (default paper,seed4,rough)")
    parser.add_argument("--jitter", type=_floats, default=(0.0, 30.0, 300.0),
                        help="attitude jitter levels [µrad/√Hz], corner 1 Hz (default 0,30,300)")
    parser.add_argument("--settle", type=float, default=60.0, help="seconds left out of the scores (default 60)")
    parser.add_argument("--polhode", default="off", help=f"the polhode stage: {', '.join(POLHODE_MODES)} (default off)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--output", default="out/attitude")
    args = parser.parse_args(argv)
    options = {"duration": args.duration, "seeds": args.seeds, "seed": args.seed,
               "shapes": [x.strip() for x in args.shapes.split(",") if x.strip()],
               "jitter": tuple(j * 1e-6 for j in args.jitter), "settle": args.settle, "polhode": args.polhode}
    try:
        check_options(**{k: v for k, v in options.items() if k != "seed"})
    except ValueError as exc:
        parser.error(str(exc))
    s = run(**options, jobs=max(1, args.jobs), output=args.output, show=True)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
