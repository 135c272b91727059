"""The staged drag-free loop (``fmu_step="staged"``): four real FMUs, each block's period in
four communication steps, one per FMU in the loop's order, run in libcosim and in the
harness against the library loop; and the controller FMU's ``offset`` that puts its update
in the last step of a period."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgrs_fmu.fmi.host.master import FmuComponent, FmuError

ROOT = Path(__file__).resolve().parents[1]


def test_the_staged_loop_in_libcosim_is_the_library_loop(tmp_path):
    """libcosim hands every value on at the end of a step; staged, every value is out a
    step before the step that reads it, so libcosim and the harness make the library loop's
    calls on its values, through a dropout too: the traces and the figures are the
    library's to the bit (a difference of 0 is what this run measures, so 0 is the
    tolerance; a step of latency more moves p by a fraction of its nm-level excursions)."""
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree, shortest_duration
    from mgrs_fmu.runs.loop_fmu import build_dragfree_system, run_dragfree_fmu

    cfg = load_dragfree(ROOT / "scenarios" / "dragfree.toml")
    cfg.duration = shortest_duration(cfg)
    cfg.dropouts = [(2.0, 0.5)]  # the estimator publishes nothing then; the controller holds
    system = build_dragfree_system(cfg, tmp_path, fmu_step="staged")
    text = system.read_text()
    assert "step = 0.025" in text and "offset = 0.075" in text  # the arrangement the system file states
    lib = run_dragfree(cfg, traces=True)
    held = (lib["traces"]["t_control"] > 2.05) & (lib["traces"]["t_control"] < 2.45)
    assert held.sum() >= 3 and np.all(lib["traces"]["thrust"][held] == lib["traces"]["thrust"][held][0])
    for engine in ("libcosim", "python"):
        s = run_dragfree_fmu(cfg, engine=engine, system=system, traces=True)
        assert (s["engine"], s["fmu_step"], s["steps_per_block"], s["block_samples"]) == (engine, "staged", 4, 100)
        for key in ("t_p", "p", "t_control", "thrust"):
            assert np.array_equal(s["traces"][key], lib["traces"][key]), (engine, key)
        # the rows out are the library's; the record misses the start-up rows that come out in one
        # block (it holds one a block) and the rows the estimator FMU does not publish in the
        # dropout (the library keeps those for p-hat - p), so the measurement-error figures
        # are formed from fewer rows, each the library's
        index = np.searchsorted(lib["traces"]["t_hat"], s["traces"]["t_hat"])
        assert np.array_equal(lib["traces"]["t_hat"][index], s["traces"]["t_hat"]), engine
        assert np.array_equal(lib["traces"]["p_hat"][index], s["traces"]["p_hat"]), engine
        assert lib["traces"]["t_hat"].size - index.size == s["rows_missed_by_record"] + lib["rows_lost"] > 0
        for key in ("residual_rms_m", "thrust_min_n", "thrust_max_n", "dropouts"):
            assert s[key] == lib[key], (engine, key)


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    from mgrs_fmu.fmi.export.builder import build_controller_fmu
    from models.controller import DiscreteController

    # y = u + x, x' = x + u: a controller whose output tells each update apart
    law = DiscreteController(np.eye(1), np.eye(1), np.eye(1), np.eye(1), 0.1)
    return build_controller_fmu(tmp_path_factory.mktemp("ctl") / "c.fmu", law, inputs=[("u", "m")],
                                outputs=[("y", "N")])


def _outputs(fmu, offset: float, step: float, n: int) -> list[float]:
    c = FmuComponent(fmu, "c", {"offset": offset})
    c.enter_initialization(0.0)
    c.exit_initialization()
    u, y = c.real_references(["u"]), c.real_references(["y"])
    out = []
    for i in range(n):
        c.set_reals(u, [1.0])
        c.step(i * step, step)
        out.append(c.get_reals(y)[0])
    c.terminate()
    return out


def test_the_controller_offset_moves_its_updates_to_the_last_step_of_a_period(controller_fmu):
    # four steps a period: without offset the updates come on steps 0, 4, 8; with 0.075 s on 3, 7
    assert _outputs(controller_fmu, 0.0, 0.025, 9) == [1.0] * 4 + [2.0] * 4 + [3.0]
    assert _outputs(controller_fmu, 0.075, 0.025, 9) == [0.0] * 3 + [1.0] * 4 + [2.0] * 2


def test_bad_controller_offsets_are_refused(controller_fmu):
    c = FmuComponent(controller_fmu, "c", {"offset": 0.1})
    c.enter_initialization(0.0)
    with pytest.raises(FmuError, match=r"offset: expected 0 <= offset < period \(0\.1 s\), got 0\.1 s"):
        c.exit_initialization()
    c.terminate()
    c = FmuComponent(controller_fmu, "c", {"offset": 0.03})
    c.enter_initialization(0.0)
    c.exit_initialization()
    with pytest.raises(FmuError, match=r"communication step 0\.025 s refused: the offset 0\.03 s is not a whole "
                                       r"number of steps"):
        c.step(0.0, 0.025)
    c.terminate()
