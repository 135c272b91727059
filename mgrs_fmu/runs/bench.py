"""Speed benchmarks (``mgrs bench …``): real-time factors on one core, as dicts of figures
(the command prints them as text, or as one JSON line with ``--json``), each beside its
ratio to a floor measured in the same process on the same core (:mod:`._floor`).

Timed figures belong here, not in the test suite. Each benchmark builds its plant once
(the precomputation is reported apart), warms up, then times a fixed stretch of data.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from models.plant import Plant
from models.scenario import Scenario, scenario_from_dict

__all__ = ["bench_fmu", "bench_plant"]


# θ_p falls at 0.6 µrad/s from 0.01 rad: the paper's limit on the polhode decay rate (Sec. V.B).
_DAMPING_RATE = 0.6e-6 / 0.01  # [1/s]


def _plant_scenario(model: str, damped: bool = False) -> Scenario:
    """K = 12, fs = 1 kHz, spin 10 Hz, l_max = 1000 (the figures of the README); full: θ_p = 0.01, k1 = 0.1;
    damped: θ_p decaying at the paper's limit rate (0.6 µrad/s)."""
    spin: dict[str, float] = {"frequency": 10.0}
    if model == "full":
        spin["polhode_angle"] = 0.01
    if damped:
        spin["polhode_damping_rate"] = _DAMPING_RATE
    return scenario_from_dict({
        "testmass": {"l_max": 1000, "k1": 0.1},
        "spin": spin,
        "sensors": {"layout": "icosahedral", "count": 12, "model": model, "sample_rate": 1000.0},
    })


def _time_plant(model: str, duration: float, chunk: float, damped: bool = False) -> dict[str, float]:
    """Real-time factor of ``Plant.step`` after a warm-up chunk. Damped: the warm-up computes
    the first block's lines; their cost recurs once per block, and is added to the timed
    stretch in proportion to its length (``block_update_seconds`` per ``block_seconds``)."""
    t0 = time.perf_counter()
    plant = Plant(_plant_scenario(model, damped))
    setup = time.perf_counter() - t0
    n_chunk = int(round(chunk * plant.sample_rate))
    t0 = time.perf_counter()
    plant.step(n_chunk)  # warm-up
    warm = time.perf_counter() - t0
    n_chunks = max(1, int(round(duration / chunk)))
    simulated = n_chunks * n_chunk / plant.sample_rate
    floor = _plant_floor(plant, n_chunks * n_chunk)  # just before the timing, on the same core
    t0 = time.perf_counter()
    for _ in range(n_chunks):
        plant.step(n_chunk)
    wall = time.perf_counter() - t0
    out = {
        "real_time_factor": simulated / wall,
        "floor_ratio": wall / floor["seconds"],
        "floor_real_time_factor": simulated / floor["seconds"],
        "floor_gaussian_seconds": floor["gaussian_seconds"],
        "floor_lines_seconds": floor["lines_seconds"],
        "normals_per_sample": floor["normals_per_sample"],
        "setup_seconds": setup,
        "simulated_seconds": simulated,
        "n_harmonics": plant.n_harmonics,
        "n_sidebands": plant.n_sidebands,
    }
    if damped:
        block = plant.readout.body_lines.block / plant.sample_rate
        update = max(0.0, warm - wall / n_chunks)  # the warm-up chunk less an ordinary one
        total = wall + update * simulated / block
        out.update(stepping_real_time_factor=simulated / wall, block_seconds=block, block_update_seconds=update,
                   real_time_factor=simulated / total, floor_ratio=total / floor["seconds"])
    return out


def _plant_floor(plant: Plant, samples: int) -> dict[str, float]:
    """What ``samples`` samples of this plant cannot cost less than [s]: its Gaussian draws
    and one real multiply-add for the cosine and one for the sine of each spin harmonic
    (the real part of one complex multiply-add per line), sample and sensor term, at this
    core's rates.

    - Draws: the plant's streams take, per sample, K normals for the sensors' white noise
      (2K with the random-walk knee), 3 for the drag-free residual and 3 for the attitude
      jitter when there is one; NumPy's generator (SFC64, as the plant's) into a
      preallocated array.
    - Lines: the N + 1 spin harmonics (n = 0 … N) of each of the Q terms (the shape, and
      its three attitude gradients when attitude enters) and K sensors, as matrix products
      of the shape the simplified model's synthesis has (20 blocks of 1000 samples per
      product), at the BLAS rate of the same thread. The full model's polhode sidebands
      are not counted: their cost is what the full model pays above this floor.

    Left out as cheaper than these: the MC projection (3 multiply-adds per sample and
    sensor), the anti-alias filter of p, the noise scaling and the random-walk sums.
    """
    from ._floor import gaussian_seconds, matmul_seconds

    k = plant.n_sensors
    streams = plant.streams
    normals = k * (2 if streams.noise.knee_frequency > 0 else 1)
    normals += 3 if streams.residual is not None else 0
    normals += 3 if streams.jitter is not None else 0
    q = 4 if plant.attitude_terms else 1
    block, group = 1000, 20
    draws = gaussian_seconds(normals * samples)
    lines = matmul_seconds(group * q * k, 2 * (plant.n_harmonics + 1), block, samples / (block * group))
    return {"seconds": draws + lines, "gaussian_seconds": draws, "lines_seconds": lines,
            "normals_per_sample": normals}


def bench_plant(*, duration: float = 100.0, chunk: float = 10.0) -> dict[str, object]:
    """Plant speed: simplified, full polhode and full damped-polhode model, noise and anti-alias
    filter included.

    Parameters
    ----------
    duration : float
        Simulated time per model [s].
    chunk : float
        Length of each ``Plant.step`` call [s].

    Returns
    -------
    dict
        ``simplified_real_time_factor``, ``full_real_time_factor``,
        ``full_damped_real_time_factor`` (block updates included), each with its
        ``…_floor_ratio`` (wall time over the floor of :func:`_plant_floor`, timed in this
        process on the same core just before the model: 1 = at the floor), the ``cpu`` that
        gave the absolute figures, and per-model details (the floor's real-time factor and
        its parts).
    """
    from ._floor import cpu_model, one_core

    with threadpool_limits(limits=1), one_core() as core:  # one core, as the figures are specified
        simplified = _time_plant("simplified", duration, chunk)
        full = _time_plant("full", duration, chunk)
        damped = _time_plant("full", duration, chunk, damped=True)
    return {
        "benchmark": "plant",
        "sensors": 12,
        "sample_rate_hz": 1000.0,
        "l_max": 1000,
        "simplified_real_time_factor": simplified["real_time_factor"],
        "simplified_floor_ratio": simplified["floor_ratio"],
        "full_real_time_factor": full["real_time_factor"],
        "full_floor_ratio": full["floor_ratio"],
        "full_damped_real_time_factor": damped["real_time_factor"],
        "full_damped_floor_ratio": damped["floor_ratio"],
        "simplified": simplified,
        "full": full,
        "full_damped": damped,
        "threads": 1,
        "core": core,
        "cpu": cpu_model(),
        "machine": platform.machine(),
        "numpy": np.__version__,
    }


#: how ``mgrs bench fmu`` runs the FMUs: linked, self-contained (both in process), or
#: self-contained and served out of process (MGRS_FMU_OUT_OF_PROCESS=1)
FMU_MODES = ("linked", "self-contained", "out-of-process")


def bench_fmu(*, duration: float = 10.0, mode: str = "linked") -> dict[str, object]:
    """Plant FMU through fmpy at a 1 ms communication step, K = 12 (the paper scenario), and
    the same in the C host, each beside its floor; the FMUs built and run as ``mode`` says
    (:data:`FMU_MODES`; the floor the same way).

    The master sets the six inputs, steps and reads the K + 1 outputs every step
    (FMU2Slave, one core); the C host steps and reads the outputs. The library reference
    runs the same samples one at a time (``Plant.sample_stepper``, what the FMU wraps) and
    in 10 s chunks (``Plant.step``), the shortest of three runs each. The floor is a trivial slave through the same host,
    just before, on the same core: ``MgrsPassThrough`` (the same exporter, native library
    and runtime) with K + 1 inputs and outputs, six inputs set, one step that copies them
    and the K + 1 outputs read every step — the FMI calls and values the plant FMU costs
    without its model. Set-up (build, instantiation, initialisation) is not timed.

    Returns
    -------
    dict
        ``real_time_factor`` and ``floor_ratio`` (wall time over the pass-through's in fmpy:
        1 = at the floor), ``c_host_real_time_factor`` and ``c_host_floor_ratio`` (the same
        in the C host; None without a C compiler), ``floor_real_time_factor`` (the
        pass-through's in fmpy), per-step times, the ratios to the library and the ``cpu``
        and ``core`` of the run.
    """
    import tempfile

    from models.scenario_toml import load_scenario

    from ._floor import one_core

    if mode not in FMU_MODES:
        raise ValueError(f"mode: expected one of {', '.join(FMU_MODES)}, got {mode!r}")
    root = Path(__file__).resolve().parents[2]
    paper = root / "scenarios" / "paper.toml"
    scenario = load_scenario(paper) if paper.is_file() else scenario_from_dict({})
    step = 1.0 / float(scenario.sensors.sample_rate)
    n = int(round(duration / step))
    with tempfile.TemporaryDirectory(prefix="mgrs_bench_fmu_") as tmp, threadpool_limits(limits=1), \
            one_core() as core:
        walls = _fmu_walls(Path(tmp), scenario, step, n, mode)
        walls.update(zip(("one", "chunk"), _library_walls(scenario, n)))
    return _fmu_figures(walls, mode, scenario.sensors.count, step, n, core)


def _fmu_walls(tmp: Path, scenario: Scenario, step: float, n: int, mode: str) -> dict[str, float | None]:
    """Wall times [s] of ``n`` steps of the plant FMU (``fmu``, its set-up ``setup``) and of
    the pass-through floor (``floor``) through fmpy, and the same in the C host (``c_host``,
    ``c_floor``; None without a C compiler), the FMUs built and run as ``mode`` says."""
    from ..fmi.export.builder import build_passthrough_fmu, build_plant_fmu

    built = {"self_contained": mode != "linked"}
    remote = {"MGRS_FMU_OUT_OF_PROCESS": "1"} if mode == "out-of-process" else {}
    k = scenario.sensors.count
    trivial = str(build_passthrough_fmu(tmp / "trivial", period=step, width=k + 1, **built))
    trivial_io = ([f"u[{i}]" for i in range(1, 7)], [f"y[{i}]" for i in range(1, k + 2)])
    path = str(build_plant_fmu(tmp, scenario, **built))
    plant_io = ([f"p.{a}" for a in "xyz"] + [f"attitude.{a}" for a in "xyz"],
                [f"z[{i}]" for i in range(1, k + 1)] + ["spin_phase"])
    with _environment(remote):
        floor_wall, _ = _fmpy_wall(trivial, tmp / "trivial_unzipped", *trivial_io, step, n)
        fmu_wall, setup = _fmpy_wall(path, tmp / "unzipped", *plant_io, step, n)
    program = _c_host_program(tmp)
    c_floor = None if program is None else _c_host_wall(program, trivial, tmp / "c_trivial", step, n,
                                                         trivial_io[1], remote)
    c_host = None if program is None else _c_host_wall(program, path, tmp / "c_plant", step, n, plant_io[1],
                                                       remote)
    return {"floor": floor_wall, "fmu": fmu_wall, "setup": setup, "c_floor": c_floor, "c_host": c_host}


def _library_walls(scenario: Scenario, n: int) -> tuple[float, float]:
    """The library references [s]: ``n`` samples one at a time (``Plant.sample_stepper``)
    and in one chunk (``Plant.step``), the shortest of three runs each (the least disturbed),
    each from a fresh plant."""
    p = np.zeros(3)
    one_wall = chunk_wall = math.inf
    for _ in range(3):
        stepper = Plant(scenario, attitude_input=True).sample_stepper()
        t0 = time.perf_counter()
        for _ in range(n):
            stepper.step(p, p)
        one_wall = min(one_wall, time.perf_counter() - t0)
        plant = Plant(scenario)
        t0 = time.perf_counter()
        plant.step(n)
        chunk_wall = min(chunk_wall, time.perf_counter() - t0)
    return one_wall, chunk_wall


def _fmu_figures(walls: dict[str, float | None], mode: str, k: int, step: float, n: int,
                 core: object) -> dict[str, object]:
    """The figures of :func:`bench_fmu` from its wall times."""
    from ._floor import cpu_model

    fmu_wall, floor_wall, c_host, c_floor = walls["fmu"], walls["floor"], walls["c_host"], walls["c_floor"]
    return {
        "benchmark": "fmu",
        "mode": mode,
        "sensors": k,
        "communication_step_s": step,
        "steps": n,
        "real_time_factor": n * step / fmu_wall,
        "floor_ratio": fmu_wall / floor_wall,
        "floor_real_time_factor": n * step / floor_wall,
        "fmu_us_per_step": 1e6 * fmu_wall / n,
        "floor_us_per_step": 1e6 * floor_wall / n,
        "library_us_per_sample_one_at_a_time": 1e6 * walls["one"] / n,
        "overhead_ratio_vs_library": fmu_wall / walls["one"],
        "overhead_ratio_vs_library_chunked": fmu_wall / walls["chunk"],
        "fmu_setup_s": walls["setup"],
        "c_host_real_time_factor": None if c_host is None else n * step / c_host,
        "c_host_floor_ratio": None if c_host is None else c_host / c_floor,
        "c_host_floor_real_time_factor": None if c_floor is None else n * step / c_floor,
        "c_host_us_per_step": None if c_host is None else 1e6 * c_host / n,
        "threads": 1,
        "cpu": cpu_model(),
        "core": core,
    }


def _fmpy_wall(path: str, unzip_dir: Path, inputs: list[str], outputs: list[str], step: float,
               n: int) -> tuple[float, float]:
    """Wall time [s] of ``n`` steps of the FMU at ``path`` through fmpy's FMU2Slave (zeros
    set to ``inputs``, a step, ``outputs`` read, each step), and its set-up time [s]
    (instantiation and initialisation)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from ..fmi.host.master import fmi2_callbacks

    callbacks = fmi2_callbacks(lambda *args: None)
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, unzipdir=unzip_dir),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ins, outs = [vr[name] for name in inputs], [vr[name] for name in outputs]
    t0 = time.perf_counter()
    fmu.instantiate(callbacks=callbacks)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    setup = time.perf_counter() - t0
    zeros = [0.0] * len(ins)
    t0 = time.perf_counter()
    for i in range(n):
        fmu.setReal(ins, zeros)
        fmu.doStep(currentCommunicationPoint=i * step, communicationStepSize=step)
        fmu.getReal(outs)
    wall = time.perf_counter() - t0
    fmu.terminate()
    fmu.freeInstance()
    return wall, setup


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """This process's environment with ``values`` set for the block (an FMU reads
    MGRS_FMU_OUT_OF_PROCESS at instantiation)."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _c_host_program(tmp: Path) -> Path | None:
    """The C host (``mgrs_fmu.fmi.host.c_host``) compiled into ``tmp``, or None without a C
    compiler."""
    import shutil

    from ..fmi.host.c_host import compile_c_host

    if shutil.which("cc") is None and shutil.which("gcc") is None:
        return None
    return compile_c_host(tmp)


def _c_host_wall(program: Path, path: str, tmp: Path, step: float, n: int, outputs: list[str],
                 environment: dict[str, str] | None = None) -> float:
    """Wall time [s] of ``n`` steps of the FMU at ``path`` (unzipped into ``tmp``) in the C
    host ``program`` (no Python of its own, started with an empty environment, one BLAS
    thread and ``environment``; ``outputs`` read after every step, the inputs held)."""
    from ..fmi.host.c_host import run_c_host, unzip_fmu

    fmu, vr = unzip_fmu(path, tmp / "fmu")
    fmu.outputs = [vr[name] for name in outputs]
    run = run_c_host(program, [fmu], step, n, quiet=True,
                     environment={"OPENBLAS_NUM_THREADS": "1", **(environment or {})})
    if run.returncode != 0 or run.step_wall is None:
        raise RuntimeError(f"the C host failed (exit {run.returncode}): {run.stderr[-500:]}")
    return run.step_wall
