"""The FMUs in block mode (``block_samples`` = N > 1: N samples a communication step, handed
over as block variables) and the drag-free loop of four FMUs stepped per control period:
real FMUs built by the exporter, run through fmpy (the harness) and libcosim."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _fmus import SCENARIO
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from mgrs_fmu.fmi.export.builder import (
    build_estimator_fmu,
    build_passthrough_fmu,
    build_plant_fmu,
    build_spacecraft_fmu,
)
from mgrs_fmu.fmi.host.check import check_fmu
from mgrs_fmu.fmi.host.master import FmuComponent, FmuError
from models.plant import Plant
from models.scenario_toml import load_scenario

N = 50  # samples per block in the plant tests
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("blocks")
    (d / "sc.toml").write_text(SCENARIO)
    return d, load_scenario(d / "sc.toml")


@pytest.fixture(scope="module")
def block_plants(small):
    d, scenario = small
    return {v: build_plant_fmu(d / f"plant{v}.fmu", scenario, block_samples=N, fmi_version=v) for v in (2, 3)}


def _inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return 1e-9 * rng.normal(size=(n, 3)), 1e-6 * rng.normal(size=(n, 3))


def _block_names(stem: str) -> list[str]:
    return [f"{stem}.{a}[{j}]" for a in "xyz" for j in range(1, N + 1)]


def _run_block_plant(path, p, att, *, parameters=None):
    """z of the block plant FMU fed (n, 3) p and attitude by blocks of N; one row a sample."""
    plant = FmuComponent(path, "plant", parameters)
    k = sum(1 for v in plant.variables if v.startswith("z["))
    inputs = plant.real_references(_block_names("p_block") + _block_names("attitude_block"))
    outputs = plant.real_references([f"z_block[{j},{i}]" for j in range(1, N + 1) for i in range(1, k + 1)])
    plant.enter_initialization(0.0)
    plant.exit_initialization()
    rows = []
    for b in range(p.shape[0] // N):
        part = slice(b * N, (b + 1) * N)
        plant.set_reals(inputs, [*p[part].T.ravel(), *att[part].T.ravel()])
        plant.step(b * N / 1000.0, N / 1000.0)
        rows.append(np.array(plant.get_reals(outputs)).reshape(N, k))
    assert plant.get("samples") == p.shape[0]
    plant.terminate()
    return np.concatenate(rows)


def test_the_block_plant_gives_the_library_and_the_sample_plants_numbers(small, block_plants):
    d, scenario = small
    p, att = _inputs(2 * N)
    lib = Plant(scenario, attitude_input=True).step(2 * N, p=p, attitude=att).z  # in one call
    for version, path in block_plants.items():
        np.testing.assert_array_equal(_run_block_plant(path, p, att), lib, err_msg=f"FMI {version}")
    # the plant FMU of one sample a step, fed the same inputs sample by sample
    one = FmuComponent(build_plant_fmu(d / "plant1.fmu", scenario), "plant1")
    inputs = one.real_references([f"p.{a}" for a in "xyz"] + [f"attitude.{a}" for a in "xyz"])
    outputs = one.real_references([f"z[{k}]" for k in range(1, 7)])
    one.enter_initialization(0.0)
    one.set_reals(inputs, [*p[0], *att[0]])
    one.exit_initialization()
    rows = [one.get_reals(outputs)]
    for i in range(1, 2 * N):
        one.set_reals(inputs, [*p[i], *att[i]])
        one.step((i - 1) / 1000.0, 1e-3)
        rows.append(one.get_reals(outputs))
    one.terminate()
    np.testing.assert_array_equal(np.array(rows), lib)


def test_block_fmus_validate_and_declare_their_blocks(small):
    # small blocks: fmpy's validation takes a time that grows faster than the variables
    d, scenario = small
    n = 4
    built = {}
    for v in (2, 3):
        built["plant", v] = build_plant_fmu(d / f"vplant{v}.fmu", scenario, block_samples=n, fmi_version=v)
        built["spacecraft", v] = build_spacecraft_fmu(d / f"vsc{v}.fmu", block_samples=n, fmi_version=v)
        built["estimator", v] = build_estimator_fmu(d / f"vest{v}.fmu", scenario, block_samples=n, fmi_version=v)
    for (kind, v), path in built.items():
        problems, _ = check_fmu(path, duration=0.02)  # validates and runs it at block_samples / sample_rate
        assert problems == [], (kind, v)
        md = read_model_description(str(path))
        names = {x.name: x for x in md.modelVariables}
        assert names["block_samples"].causality == "parameter" and int(names["block_samples"].start) == n
        assert float(md.defaultExperiment.stepSize) == n / 1000.0
        if v == 3:  # the FMI 3.0 FMU has the FMI 2.0 one's variables and value references, and time
            md2 = read_model_description(str(built[kind, 2]))
            assert [(x.name, x.valueReference) for x in md2.modelVariables] == \
                   [(x.name, x.valueReference) for x in md.modelVariables if x.name != "time"]
    plant = {x.name: x for x in read_model_description(str(built["plant", 2])).modelVariables}
    assert plant["z_block[4,6]"].unit == "m" and plant["p_block.z[4]"].causality == "input"
    assert plant["input_samples"].type == "Integer" and int(plant["input_samples"].start) == -1
    assert "p.x" not in plant and "z[6]" in plant  # z[k]: the block's last sample


def test_block_plant_state_is_saved_and_restored(block_plants):
    p, att = _inputs(3 * N, seed=1)
    plant = FmuComponent(block_plants[2], "plant")
    inputs = plant.real_references(_block_names("p_block") + _block_names("attitude_block"))
    outputs = plant.real_references([f"z_block[{j},{k}]" for j in range(1, N + 1) for k in range(1, 7)])
    plant.enter_initialization(0.0)
    plant.exit_initialization()

    def block(b):
        part = slice(b * N, (b + 1) * N)
        plant.set_reals(inputs, [*p[part].T.ravel(), *att[part].T.ravel()])
        plant.step(b * N / 1000.0, N / 1000.0)
        return plant.get_reals(outputs)

    block(0)
    saved = plant.fmu.getFMUstate()
    first = [block(1), block(2)]
    plant.fmu.setFMUstate(saved)
    assert [block(1), block(2)] == first
    plant.terminate()


def test_block_refusals_name_the_field_and_the_expected_value(small, block_plants):
    from mgrs_fmu.runs.loop import load_dragfree
    from mgrs_fmu.runs.loop_fmu import fmu_block_samples

    cfg = load_dragfree(ROOT / "scenarios" / "dragfree.toml")
    assert fmu_block_samples(cfg) == 100 and fmu_block_samples(cfg, "sample") == 1
    assert fmu_block_samples(cfg, "block", 25) == 25
    with pytest.raises(ValueError, match=r"block_samples: expected a divisor of the control period's 100 samples "
                                         r"\(0\.1 s at 1000 Hz: 1, 2, 4, 5, 10, 20, 25, 50, 100\), got 30"):
        fmu_block_samples(cfg, "block", 30)
    with pytest.raises(ValueError, match=r"fmu_step: expected one of 'block', 'sample', 'staged', got 'ms'"):
        fmu_block_samples(cfg, "ms")
    with pytest.raises(ValueError, match=r"block_samples: expected 1 \(or none\) with fmu_step 'sample', got 100"):
        fmu_block_samples(cfg, "sample", 100)
    with pytest.raises(ValueError, match=r"block_samples: expected an integer >= 1"):
        build_plant_fmu(small[0] / "bad.fmu", small[1], block_samples=0)
    # a communication step that does not divide block_samples / sample_rate
    plant = FmuComponent(block_plants[2], "plant")
    plant.enter_initialization(0.0)
    plant.exit_initialization()
    with pytest.raises(FmuError, match=r"communication step 0\.003 s refused: this plant steps a block of 50 "
                                       r"samples \(block_samples\) a period, period = 0\.05 s, and a step must "
                                       r"divide it"):
        plant.step(0.0, 0.003)
    # a block whose count skips one
    plant.set("input_samples", 2 * N)
    with pytest.raises(FmuError, match=r"input_samples: expected 0 \(no new block\) or 50 \(the next block of 50 "
                                       r"samples\), got 100"):
        plant.step(0.0, N / 1000.0)
    plant.terminate()
    # block_samples set to another value than the build's
    other = FmuComponent(block_plants[2], "other", {"block_samples": 10})
    other.enter_initialization(0.0)
    with pytest.raises(FmuError, match=r"block_samples: expected the build's 50 \(the FMU's block variables are "
                                       r"declared for it\), got 10"):
        other.exit_initialization()
    other.terminate()


def test_the_pass_through_fmu_copies_its_input(tmp_path):
    from mgrs_fmu.runs.bench_loop import trivial_fmu_wall

    path = build_passthrough_fmu(tmp_path / "p.fmu", period=0.1, width=2)
    assert validate_fmu(str(path)) == []
    fmu = FmuComponent(path, "p")
    fmu.enter_initialization(0.0)
    fmu.exit_initialization()
    fmu.set_reals(fmu.real_references(["u[1]", "u[2]"]), [1.5, -2.0])
    fmu.step(0.0, 0.1)
    assert fmu.get_reals(fmu.real_references(["y[1]", "y[2]"])) == [1.5, -2.0]
    fmu.terminate()
    for host in ("harness", "libcosim"):
        assert trivial_fmu_wall(host, 3, 0.1, 20, tmp_path) > 0
    with pytest.raises(ValueError, match=r"host: expected one of 'harness', 'python', 'libcosim', got 'c'"):
        trivial_fmu_wall("c", 1, 0.1, 1, tmp_path)
    from mgrs_fmu.runs.bench_loop import bench_loop

    with pytest.raises(ValueError, match=r"^repeats: expected an integer >= 1, got 0$"):
        bench_loop(duration=1.0, repeats=0)


@pytest.mark.slow
def test_the_loop_in_blocks_is_the_library_loop(tmp_path):
    # Harness, blocks of one control period: the FMUs make the library loop's calls in its
    # order, so p at every sample, the thrust and every estimate published after the
    # acquisition (whose burst of rows the estimator FMU publishes as its last row) equal
    # the library's bit for bit, and so do the summary's residual and thrust figures. A
    # dropout is held the same way (its rows are not published: the measurement-error
    # figures, from the rows, are the library's without a dropout, as mgrs bench loop checks). libcosim (one step of delay per connection) gets the
    # spacecraft's first block a step late at the plant and the plant's at the estimator:
    # the blocks' sample counts say so, and the first estimate, before any thrust, is the
    # library's bit for bit too.
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree
    from mgrs_fmu.runs.loop_fmu import build_dragfree_system, run_dragfree_fmu

    cfg = load_dragfree(ROOT / "scenarios" / "dragfree.toml")
    cfg.duration, cfg.settle = 9.0, 4.0
    cfg.dropouts = [(6.0, 1.0)]
    lib = run_dragfree(cfg, traces=True)
    system = build_dragfree_system(cfg, tmp_path, fmu_step="block")
    fmu = run_dragfree_fmu(cfg, system=system, traces=True)
    assert fmu["fmu_step"] == "block" and fmu["block_samples"] == 100
    a, b = lib["traces"], fmu["traces"]
    for key in ("t_p", "p", "t_control", "thrust"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # every row published after the acquisition is the library's; the library keeps the rows
    # of the dropout, which the estimator FMU does not publish
    late = b["t_hat"] > 3.5
    kept = np.isin(a["t_hat"], b["t_hat"][late])
    np.testing.assert_array_equal(a["t_hat"][kept], b["t_hat"][late])
    np.testing.assert_array_equal(a["p_hat"][kept], b["p_hat"][late])
    assert np.count_nonzero(~kept & (a["t_hat"] > 3.5)) == 10  # 1 s of rows at 10 Hz
    for key in ("residual_rms_m", "residual_asd_max_1_30mHz_m_rthz", "thrust_min_n", "thrust_max_n", "dropouts"):
        assert fmu[key] == lib[key], key
    held = (a["t_control"] > 6.05) & (a["t_control"] < 6.95)
    assert held.sum() >= 8 and np.all(b["thrust"][held] == b["thrust"][held][0])

    cosim = run_dragfree_fmu(cfg, engine="libcosim", system=system, traces=True)["traces"]
    first = np.flatnonzero(np.any(a["thrust"] != 0, axis=1))[0]  # the library's first command
    quiet = a["t_p"] < a["t_control"][first]  # no thrust yet, in both
    np.testing.assert_array_equal(cosim["p"][quiet], a["p"][quiet])
    assert cosim["t_hat"][0] == a["t_hat"][a["t_hat"] <= cosim["t_hat"][0]][-1]
    np.testing.assert_array_equal(cosim["p_hat"][0], a["p_hat"][a["t_hat"] <= cosim["t_hat"][0]][-1])
    assert np.all(np.isfinite(cosim["p"])) and np.abs(cosim["p"]).max() < 10 * np.abs(a["p"]).max()
