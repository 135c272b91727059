"""``mgrs dragfree FILE --robustness``: the designed loop's margins over the file's box.

The loop is designed as :func:`mgrs_fmu.runs.loop.loop_design` designs it for the file; its
controller is then held fixed while the mass, the parasitic stiffness and the latency move
over the ``[robustness]`` box (:mod:`models.dragfree_robustness`). The summary gives the
nominal and the worst margins with the point of each, the corners of the box, and a Bode
family of the loop at the nominal point and the corners (``robustness.png``).

:func:`run_monte_carlo` closes the loop itself for plants drawn uniformly in the box
(:func:`models.dragfree_robustness.draw_plants`): each run is :func:`.loop.run_dragfree` with
the controller designed for the file's spacecraft and latency, flying the drawn spacecraft
(mass, stiffness) and handed the estimator's rows with the drawn latency (the design's by the
drawn factor, plus the box's added latency). Every run keeps the file's noise seeds, so the
runs differ by the plant alone; the draws come from their own seed. It reports each run's
residual RMS and p̂ − p RMS per axis and the worst of each with its point.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from models.dragfree import loop_transfer
from models.dragfree_robustness import draw_plants, margins_over_box
from models.spacecraft import linear_plant

from .loop import check_duration, loop_design, loop_response, run_dragfree
from .loop_config import DragFreeConfig

__all__ = ["format_monte_carlo", "format_robustness", "run_monte_carlo", "run_robustness"]

_POINT = ("mass_factor", "stiffness", "latency")


def _point(row: dict) -> dict[str, float]:
    return {key: float(row[key]) for key in _POINT}


def run_robustness(cfg: DragFreeConfig, *, output: str | Path | None = None) -> dict[str, Any]:
    """The margins of the file's loop over its box; with ``output``, the plot there too."""
    latency, loop = loop_design(cfg)
    box = cfg.robustness
    found = margins_over_box(loop, cfg.spacecraft, box)
    ends = {"mass_factor": box.mass_factor, "stiffness": box.stiffness,
            "latency": tuple(latency * f + box.added_latency for f in box.latency_factor)}
    corners = [row for row in found.rows if all(row[key] in ends[key] for key in _POINT)]
    summary: dict[str, Any] = {
        "estimator": cfg.estimator, "latency_s": latency, "crossover_hz": cfg.crossover,
        "box": {"mass_factor": list(box.mass_factor), "stiffness": list(box.stiffness),
                "latency_factor": list(box.latency_factor), "added_latency_s": box.added_latency,
                "points": box.points},
        "grid_points": len(found.rows), "unstable_points": len(found.unstable),
        "nominal_gain_margin_db": found.nominal["gain_margin_db"],
        "nominal_phase_margin_deg": found.nominal["phase_margin_deg"],
        "worst_gain_margin_db": found.worst_gain["gain_margin_db"],
        "worst_gain_margin_point": _point(found.worst_gain),
        "worst_phase_margin_deg": found.worst_phase["phase_margin_deg"],
        "worst_phase_margin_point": _point(found.worst_phase),
        "corners": corners,
    }
    if output is not None:
        summary["plot"] = _plot(Path(output), cfg, loop, [found.nominal, *corners])
    return summary


def _plot(out_dir: Path, cfg: DragFreeConfig, loop, rows: list[dict]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    freq = np.logspace(-4, math.log10(0.45 / loop.dt), 300)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, row in enumerate(rows):
        plant = linear_plant(replace(cfg.spacecraft, mass=cfg.spacecraft.mass * row["mass_factor"],
                                     stiffness=row["stiffness"]))
        resp, phase = loop_response(loop_transfer(loop.discrete, plant, loop.dt, row["latency"]), loop.dt, freq)
        style = {"color": "tab:blue", "lw": 1.6} if i == 0 else {"color": "0.6", "lw": 0.7}
        ax1.loglog(freq, np.abs(resp), **style)
        ax2.semilogx(freq, phase, **style)
    ax1.axhline(1.0, color="k", lw=0.6)
    ax2.axhline(-180.0, color="k", lw=0.6)
    ax1.set_ylabel("|L|")
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [Hz]")
    ax1.set_title(f"nominal (blue) and the box's {len(rows) - 1} corners (grey)")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path = out_dir / "robustness.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)


def format_robustness(s: dict[str, Any]) -> str:
    """The summary of :func:`run_robustness` as text lines."""
    box = s["box"]

    def at(point: dict) -> str:
        return (f"mass x{point['mass_factor']:g}, stiffness {point['stiffness']:.3g} 1/s^2, "
                f"latency {point['latency']:.3f} s")

    lines = [f"estimator {s['estimator']}, latency {s['latency_s']:.3f} s, crossover {s['crossover_hz']:g} Hz; "
             f"box: mass x{box['mass_factor'][0]:g}..x{box['mass_factor'][1]:g}, stiffness "
             f"{box['stiffness'][0]:.3g}..{box['stiffness'][1]:.3g} 1/s^2, latency x{box['latency_factor'][0]:g}.."
             f"x{box['latency_factor'][1]:g} + {box['added_latency_s']:g} s ({s['grid_points']} points, "
             f"{s['unstable_points']} unstable)",
             f"nominal: GM {s['nominal_gain_margin_db']:.2f} dB, PM {s['nominal_phase_margin_deg']:.2f} deg",
             f"worst gain margin {s['worst_gain_margin_db']:.2f} dB at {at(s['worst_gain_margin_point'])}",
             f"worst phase margin {s['worst_phase_margin_deg']:.2f} deg at {at(s['worst_phase_margin_point'])}",
             "corners:"]
    for row in s["corners"]:
        lines.append(f"  {at(row)}: GM {row['gain_margin_db']:.2f} dB, PM {row['phase_margin_deg']:.2f} deg"
                     + ("" if row["stable"] else " (unstable)"))
    return "\n".join(lines)


def run_monte_carlo(cfg: DragFreeConfig, runs: int, *, seed: int, duration: float | None = None,
                    on_run=None) -> dict[str, Any]:
    """``runs`` closed loops of ``duration`` [s] (default the file's) for plants drawn in the
    file's box from ``seed`` (see the module notes); ``on_run(i)`` after each. The summary:
    ``runs``, ``seed``, ``duration_s``, ``worst_residual_rms_m`` and
    ``worst_measurement_error_rms_m`` [m] (the largest axis of any run) with the point of
    each, ``saturated_runs`` and ``rows`` (one per run: its point and figures)."""
    latency, _ = loop_design(cfg)
    box = cfg.robustness
    short = replace(cfg, duration=cfg.duration if duration is None else duration)
    check_duration(short)
    rows = []
    for i, drawn in enumerate(draw_plants(box, runs, seed)):
        spacecraft = replace(cfg.spacecraft, mass=cfg.spacecraft.mass * drawn["mass_factor"],
                             stiffness=drawn["stiffness"])
        late = latency * drawn["latency_factor"] + box.added_latency
        s = run_dragfree(short, flown=(spacecraft, late - latency))
        rows.append({"mass_factor": drawn["mass_factor"], "stiffness": drawn["stiffness"], "latency": late,
                     "residual_rms_m": s["residual_rms_m"], "measurement_error_rms_m": s["measurement_error_rms_m"],
                     "residual_asd_max_1_30mHz_m_rthz": s["residual_asd_max_1_30mHz_m_rthz"],
                     "thrust_saturated": s["thrust_saturated"]})
        if on_run is not None:
            on_run(i)
    worst_r = max(rows, key=lambda r: max(r["residual_rms_m"]))
    worst_e = max(rows, key=lambda r: max(r["measurement_error_rms_m"]))
    return {"runs": runs, "seed": seed, "duration_s": short.duration, "latency_s": latency,
            "worst_residual_rms_m": max(worst_r["residual_rms_m"]), "worst_residual_point": _point(worst_r),
            "worst_measurement_error_rms_m": max(worst_e["measurement_error_rms_m"]),
            "worst_measurement_error_point": _point(worst_e),
            "saturated_runs": sum(r["thrust_saturated"] for r in rows), "rows": rows}


def format_monte_carlo(s: dict[str, Any]) -> str:
    """The summary of :func:`run_monte_carlo` as text lines."""

    def at(point: dict) -> str:
        return (f"mass x{point['mass_factor']:.3g}, stiffness {point['stiffness']:.3g} 1/s^2, "
                f"latency {point['latency']:.3f} s")

    return "\n".join([
        f"Monte Carlo: {s['runs']} plants drawn in the box (seed {s['seed']}), {s['duration_s']:g} s each; "
        f"{s['saturated_runs']} saturated",
        f"worst residual RMS {s['worst_residual_rms_m'] * 1e9:.3g} nm at {at(s['worst_residual_point'])}",
        f"worst p_hat - p RMS {s['worst_measurement_error_rms_m'] * 1e12:.3g} pm at "
        f"{at(s['worst_measurement_error_point'])}"])
