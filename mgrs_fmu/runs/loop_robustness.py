"""``mgrs dragfree FILE --robustness``: the designed loop's margins over the file's box.

The loop is designed as :func:`mgrs_fmu.runs.loop.loop_design` designs it for the file; its
controller is then held fixed while the mass, the parasitic stiffness and the latency move
over the ``[robustness]`` box (:mod:`models.dragfree_robustness`). The summary gives the
nominal and the worst margins with the point of each, the corners of the box, and a Bode
family of the loop at the nominal point and the corners (``robustness.png``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from models.dragfree import loop_transfer
from models.dragfree_robustness import margins_over_box
from models.spacecraft import linear_plant

from .loop import loop_design, loop_response
from .loop_config import DragFreeConfig

__all__ = ["format_robustness", "run_robustness"]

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
