"""The drag-free loop's margins over a box of plants and latencies (models.dragfree_robustness,
``mgrs dragfree --robustness``)."""

import json
from pathlib import Path

import numpy as np
import pytest

from mgrs_fmu.cli import main
from mgrs_fmu.runs.loop import load_dragfree, loop_design
from models.dragfree_robustness import RobustnessBox, box_from_table, draw_plants, margins_over_box

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def designed():
    cfg = load_dragfree(SCENARIOS / "dragfree.toml")
    return cfg, loop_design(cfg)[1]


def _file(tmp_path: Path, robustness: str = "", name: str = "df.toml") -> Path:
    """dragfree.toml with its plant scenario's absolute path and a [robustness] table."""
    text = (SCENARIOS / "dragfree.toml").read_text().replace('plant_scenario = "paper.toml"',
                                                              f'plant_scenario = "{SCENARIOS / "paper.toml"}"')
    path = tmp_path / name
    path.write_text(text + ("\n[robustness]\n" + robustness if robustness else ""))
    return path


def test_the_grid_holds_the_design_point_and_the_designs_own_mass_cases(designed):
    """The box's grid has every combination of its values, the nominal among them, and at the
    design point and at mass x0.5 and x1.5 (stiffness and latency as designed) the margins are
    exactly those the design reports: one computation, the same loop."""
    cfg, loop = designed
    found = margins_over_box(loop, cfg.spacecraft, RobustnessBox())
    assert len(found.rows) == 5 * 6 * 5  # the nominal stiffness -1e-6 is not on the 5-point grid: one more value
    assert found.nominal == {"mass_factor": 1.0, "stiffness": -1e-6, "latency": loop.delay, **loop.margins["nominal"]}
    for factor in (0.5, 1.5):
        row = next(r for r in found.rows if r["mass_factor"] == factor and r["stiffness"] == -1e-6
                   and r["latency"] == loop.delay)
        assert {k: row[k] for k in loop.margins["nominal"]} == loop.margins[f"mass_x{factor:g}"]
    assert found.worst_gain["gain_margin_db"] == min(r["gain_margin_db"] for r in found.rows)
    assert found.worst_phase["phase_margin_deg"] == min(r["phase_margin_deg"] for r in found.rows)
    assert found.worst_gain["gain_margin_db"] <= found.nominal["gain_margin_db"]


def test_more_latency_costs_phase_and_a_master_adds_its_own(designed):
    """At the design mass and stiffness the phase margin falls as the latency grows, and a
    master's added latency moves every point's latency by that much."""
    cfg, loop = designed
    box = RobustnessBox(mass_factor=(1.0, 1.0), stiffness=(-1e-6, -1e-6), latency_factor=(0.5, 1.5), points=3)
    rows = margins_over_box(loop, cfg.spacecraft, box).rows
    assert [r["latency"] for r in rows] == [0.5 * loop.delay, loop.delay, 1.5 * loop.delay]
    pm = [r["phase_margin_deg"] for r in rows]
    assert pm[0] > pm[1] > pm[2]
    shifted = margins_over_box(loop, cfg.spacecraft, RobustnessBox(**{**box.__dict__, "added_latency": 0.1})).rows
    assert [r["latency"] for r in shifted] == pytest.approx([r["latency"] + 0.1 for r in rows], rel=0, abs=1e-15)
    assert all(s["phase_margin_deg"] < r["phase_margin_deg"] for s, r in zip(shifted, rows))


@pytest.mark.parametrize(("table", "message"), [
    ({"mass_factor": [1.5, 0.5]}, "robustness.mass_factor: expected [low, high] with 0 < low <= high, got [1.5, 0.5]"),
    ({"mass_factor": [0.0, 1.5]}, "robustness.mass_factor: expected [low, high] with 0 < low <= high"),
    ({"stiffness": [-4e-6]}, "robustness.stiffness: expected [low, high] with low <= high, got [-4e-06]"),
    ({"latency_factor": [-0.1, 1.0]}, "robustness.latency_factor: expected [low, high] with 0 <= low <= high"),
    ({"latency_factor": ["a", 1.0]}, "robustness.latency_factor: expected [low, high]"),
    ({"added_latency": -1.0}, "robustness.added_latency: expected a number >= 0 s, got -1.0"),
    ({"points": 1}, "robustness.points: expected an integer >= 2, got 1"),
    ({"mass": [0.5, 1.5]}, "robustness.mass: unknown key; expected one of added_latency, latency_factor"),
])
def test_a_bad_box_is_refused_naming_its_key(table, message):
    with pytest.raises(ValueError) as error:
        box_from_table(table)
    assert str(error.value).startswith(message)


def test_mgrs_dragfree_robustness(tmp_path, capsys):
    """``--robustness --json`` gives the worst margins with their points and the corners, and
    writes the Bode family; a bad range in the file is one error line naming the key (exit 2),
    and --robustness with --fmu is refused."""
    cfg = _file(tmp_path, "points = 2\nadded_latency = 0.05\n")
    assert main(["-q", "dragfree", str(cfg), "--robustness", "--json", "-o", str(tmp_path / "out")]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["grid_points"] == 3 * 3 * 3  # two ends and the design value of each
    assert len(s["corners"]) == 8
    worst_gm = min(r["gain_margin_db"] for r in s["corners"])
    assert s["worst_gain_margin_db"] <= worst_gm and s["worst_gain_margin_db"] <= s["nominal_gain_margin_db"]
    assert set(s["worst_phase_margin_point"]) == {"mass_factor", "stiffness", "latency"}
    assert s["box"]["added_latency_s"] == 0.05
    assert (tmp_path / "out" / "robustness.png").stat().st_size > 0
    bad = _file(tmp_path, "stiffness = [1e-6, -4e-6]\n", "bad.toml")
    assert main(["-q", "dragfree", str(bad), "--robustness"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "robustness.stiffness: expected [low, high] with low <= high" in err
    assert "Traceback" not in err
    assert main(["-q", "dragfree", str(cfg), "--robustness", "--fmu"]) == 2
    assert "--robustness: expected without --fmu, and without --duration unless with --monte-carlo" in \
        capsys.readouterr().err


def test_plants_are_drawn_in_the_box_from_their_seed():
    box = RobustnessBox()
    drawn = draw_plants(box, 50, seed=7)
    assert drawn == draw_plants(box, 50, seed=7) and drawn != draw_plants(box, 50, seed=8)
    assert draw_plants(box, 3, seed=7) == drawn[:3]  # more runs extend the same draws
    for key, (low, high) in (("mass_factor", box.mass_factor), ("stiffness", box.stiffness),
                             ("latency_factor", box.latency_factor)):
        values = [d[key] for d in drawn]
        assert low <= min(values) and max(values) <= high
        # 50 uniform draws: each half of the range holds some (a miss has probability 2^-49)
        assert min(values) < 0.5 * (low + high) < max(values)


def test_a_flown_plant_is_flown_and_the_design_one_is_the_loop_itself(designed):
    """run_dragfree(flown=(the design's spacecraft, 0 s)) is the plain loop bit for bit; a
    lighter spacecraft, or the rows handed on later, each change the loop (and the
    controller stays the design's: the margins reported are the nominal ones)."""
    from dataclasses import replace

    from mgrs_fmu.runs.loop import run_dragfree

    cfg = replace(designed[0], duration=12.0)
    plain = run_dragfree(cfg)
    same = run_dragfree(cfg, flown=(cfg.spacecraft, 0.0))
    for key in ("residual_rms_m", "measurement_error_rms_m", "thrust_min_n", "thrust_max_n"):
        assert same[key] == plain[key], key
    light = run_dragfree(cfg, flown=(replace(cfg.spacecraft, mass=0.5 * cfg.spacecraft.mass), 0.0))
    late = run_dragfree(cfg, flown=(cfg.spacecraft, 0.15))
    for other in (light, late):
        assert other["gain_margin_db"] == plain["gain_margin_db"]
        assert all(a != b for a, b in zip(other["thrust_min_n"], plain["thrust_min_n"]))


def test_mgrs_dragfree_monte_carlo(tmp_path, capsys):
    """``--robustness --monte-carlo N``: N closed loops, their worst residual and p_hat - p
    with the point of each (the largest of the rows), the seed honoured; a bad N or the
    option without --robustness is an error naming it (exit 2)."""
    cfg = _file(tmp_path, "points = 2\n")
    args = ["-q", "dragfree", str(cfg), "--robustness", "--monte-carlo", "2", "--duration", "10", "--json",
            "-o", str(tmp_path / "out")]
    assert main(args + ["--seed", "4"]) == 0
    mc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["monte_carlo"]
    assert mc["runs"] == len(mc["rows"]) == 2 and mc["seed"] == 4 and mc["duration_s"] == 10.0
    assert mc["worst_residual_rms_m"] == max(max(r["residual_rms_m"]) for r in mc["rows"])
    assert mc["worst_measurement_error_rms_m"] == max(max(r["measurement_error_rms_m"]) for r in mc["rows"])
    assert set(mc["worst_residual_point"]) == {"mass_factor", "stiffness", "latency"}
    points = [{k: r[k] for k in ("mass_factor", "stiffness")} for r in mc["rows"]]
    drawn = draw_plants(RobustnessBox(points=2), 2, seed=4)
    assert points == [{k: d[k] for k in ("mass_factor", "stiffness")} for d in drawn]
    assert [r["latency"] for r in mc["rows"]] == pytest.approx([0.327 * d["latency_factor"] for d in drawn])
    assert main(args + ["--seed", "5"]) == 0
    other = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["monte_carlo"]
    assert other["rows"][0]["mass_factor"] != mc["rows"][0]["mass_factor"]
    for bad in ("0", "1.5", "x"):
        assert main(["-q", "dragfree", str(cfg), "--robustness", "--monte-carlo", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--monte-carlo" in err and "expected an integer" in err
    assert main(["-q", "dragfree", str(cfg), "--monte-carlo", "2"]) == 2
    assert "--monte-carlo: expected with --robustness" in capsys.readouterr().err
    assert main(["-q", "dragfree", str(cfg), "--robustness", "--seed", "2"]) == 2
    assert "--seed: expected with --robustness --monte-carlo" in capsys.readouterr().err
