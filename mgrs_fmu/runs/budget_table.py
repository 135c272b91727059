"""``mgrs budget FILE.toml``: the Sec. V error budget of the MC measurement (models.budget).

FILE is a scenario TOML (then the budget's environment figures are the defaults of
:class:`models.budget.BudgetInputs`, the attitude jitter taken from the scenario's
``[attitude]`` when it has one), or a budget file::

    plant_scenario = "paper.toml"     # relative to this file

    [budget]                          # models.budget.BudgetInputs fields
    attitude_asd = 30e-6              # rad/√Hz
    attitude_corner = 0.0             # Hz
    angular_rate = 0.2e-6             # rad/s
    expansion_coefficient = 1e-5      # 1/K
    gradient_asd = 1e-5               # K/m/√Hz
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from models.budget import BudgetInputs, attitude_after_stage, attitude_limits, budget_requirements, error_budget
from models.scenario import Scenario
from models.scenario_toml import load_scenario

from .plots import save_figure
from ..io.tomlfiles import named_scenario, read_toml, refuse_unknown

__all__ = ["load_budget", "run_budget", "format_budget"]


def load_budget(path: str | Path) -> tuple[Scenario, BudgetInputs]:
    """The scenario and the environment figures of a budget or scenario file."""
    path = Path(path)
    data = read_toml(path)
    if "plant_scenario" not in data:
        scenario = load_scenario(path)
        att = scenario.attitude
        if att.jitter_asd > 0:
            return scenario, BudgetInputs(attitude_asd=att.jitter_asd, attitude_corner=att.jitter_corner)
        return scenario, BudgetInputs()
    refuse_unknown(data, {"plant_scenario", "budget"}, path)
    scenario = named_scenario(data, path)
    section = data.get("budget", {})
    refuse_unknown(section, (f.name for f in fields(BudgetInputs)), path, "budget")
    return scenario, BudgetInputs(**section)


def run_budget(scenario: Scenario, inputs: BudgetInputs, *, output: str | Path | None = None) -> dict[str, Any]:
    """The budget as a summary (per contribution: the largest ASD in the band per axis
    [m/√Hz] and its description); with ``output``, write ``error_budget.png``."""
    after = attitude_after_stage(scenario)  # the plant's line table, once for both uses
    f, contributions = error_budget(scenario, inputs, after=after)
    lines = budget_requirements()
    total = contributions[-1]
    summary: dict[str, Any] = {
        "band_hz": [float(f[0]), float(f[-1])],
        "inputs": {k.name: getattr(inputs, k.name) for k in fields(BudgetInputs)},
        "contributions": {c.name: {"asd_max_m_rthz": [float(v) for v in c.asd.max(axis=0)],
                                   "description": c.description} for c in contributions},
        "requirement_m_rthz": lines["science requirement"],
        "optical_path_budget_m_rthz": lines["optical-path budget"],
        "total_max_m_rthz": total.band_max(),
        "meets_requirement": bool(total.band_max() <= lines["science requirement"]),
        "within_optical_path_budget": bool(total.band_max() <= lines["optical-path budget"]),
        "attitude_within_10pct_of_floor": attitude_limits(scenario, after=after),
    }
    if output is not None:
        out_dir = Path(output)
        out_dir.mkdir(parents=True, exist_ok=True)
        summary["plot"] = str(_plot(out_dir / "error_budget.png", f, contributions, lines))
    return summary


def _plot(path: Path, f: np.ndarray, contributions, lines) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in contributions:
        worst = c.asd.max(axis=1)
        if c.name == "total":
            ax.loglog(f, worst, color="k", lw=1.5, ls="--", label="total (RSS)")
        elif np.any(worst > 0):
            ax.loglog(f, worst, lw=1.0, ls=":" if "Eq. 18" in c.name else "-", label=c.name)
    for (name, value), colour in zip(lines.items(), ("tab:red", "0.4")):
        ax.axhline(value, color=colour, lw=2.5, alpha=0.5, label=f"{name} {value * 1e12:g} pm/√Hz")
    return save_figure(fig, ax, path, "frequency [Hz]", "MC error ASD, worst axis [m/√Hz]")


def format_budget(s: dict[str, Any]) -> str:
    """The summary as a table, pm/√Hz, worst over the band."""
    lo, hi = s["band_hz"]
    rows = [f"MC error budget, {lo * 1e3:g} mHz - {hi:g} Hz, largest ASD in the band [pm/sqrt(Hz)]",
            f"{'contribution':26s} {'x':>9s} {'y':>9s} {'z':>9s}  description"]
    for name, c in s["contributions"].items():
        x, y, z = (v * 1e12 for v in c["asd_max_m_rthz"])
        rows.append(f"{name:26s} {x:9.3g} {y:9.3g} {z:9.3g}  {c['description']}")
    req, opt = s["requirement_m_rthz"] * 1e12, s["optical_path_budget_m_rthz"] * 1e12
    rows.append(f"total {s['total_max_m_rthz'] * 1e12:.3g} pm/sqrt(Hz): requirement {req:g} "
                f"{'met' if s['meets_requirement'] else 'NOT met'}; optical-path budget {opt:g} "
                f"{'met' if s['within_optical_path_budget'] else 'NOT met'}")
    lim = s["attitude_within_10pct_of_floor"]
    rows.append(f"attitude ASD keeping the MC within 10% of the floor: {lim['without_stage_rad_rthz'] * 1e6:.3g} "
                f"urad/sqrt(Hz) without the attitude stage, {lim['with_stage_rad_rthz'] * 1e6:.3g} with it")
    return "\n".join(rows)
