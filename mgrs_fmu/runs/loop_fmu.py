"""The drag-free loop as four FMUs (``mgrs dragfree --fmu``): the spacecraft, plant,
estimator and controller FMUs built from a drag-free file, their system file, and the loop
run in the harness or in libcosim and summarised as :func:`mgrs_fmu.runs.loop.run_dragfree`
summarises the library loop.

A communication step moves one sample, or a block of samples (by default the control
period's): with blocks of N samples the spacecraft moves N samples under the thrust held
over them and outputs them as ``p_block``/``attitude_block``, the plant computes them
(``z_block``) and the estimator takes them in one call, the library loop's calls; the
controller steps once per control period. ``samples``/``input_samples`` tell a consumer
whether its input block is new (an engine with one step of delay per connection delivers
the first block a step later).

Staged (``fmu_step="staged"``): the blocks of N samples as above, but each block's period
N/fs is four communication steps, one for each FMU in the ring's order: the spacecraft
moves the block in the first step, the plant computes it in the step after the block has
reached it, the estimator likewise, and the controller (``offset`` = period − step)
updates in the last step, so that its command is out when the next period starts. Every
value is produced in a step before the one that reads it, so a master that hands the
outputs on at the end of a step (libcosim) and one that hands them on within it (the
harness) run the library loop's calls on the library loop's values, with its latency and
no other: the system file's step (N/(4 fs)) and the controller's ``offset`` state the
arrangement, and the figures are the library loop's.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from estimators.dropouts import DropoutSchedule
from models.plant import Plant

from .loop import _control_chunk, _estimator_options, _finish, _summarise, check_duration, loop_design
from .loop_config import DragFreeConfig

__all__ = ["FMU_STEPS", "STAGES", "SYSTEM_NAMES", "build_dragfree_system", "default_fmu_step", "fmu_block_samples",
           "run_dragfree_fmu"]

#: the components of the loop's system, in the order they are stepped
SYSTEM_NAMES = ("spacecraft", "plant", "estimator", "controller")
#: the FMU loop's communication steps: a block of samples (the control period by default), one
#: sample, or a block's period in one step per FMU (staged)
FMU_STEPS = ("block", "sample", "staged")
#: communication steps per block period in the staged loop: one per FMU of the ring
STAGES = len(SYSTEM_NAMES)
_AXES = "xyz"


def default_fmu_step(engine: str) -> str:
    """The communication steps :func:`run_dragfree_fmu` takes with ``engine`` unless told:
    ``"staged"`` in libcosim (the library loop's latency; blocks of a period a step would add
    a step per connection), ``"block"`` in the harness (the library loop's calls in one step
    each)."""
    return "staged" if engine == "libcosim" else "block"


def fmu_block_samples(cfg: DragFreeConfig, fmu_step: str = "block", block_samples: int | None = None) -> int:
    """The samples one communication step of the FMU loop moves [1].

    Parameters
    ----------
    cfg : DragFreeConfig
        The loop.
    fmu_step : str
        ``"block"``: ``block_samples`` samples a step, handed between the FMUs as blocks
        (default: the control period's samples); ``"sample"``: one sample a step (1 ms at
        1 kHz), the FMUs' single-sample variables; ``"staged"``: blocks as with
        ``"block"``, each block's period in :data:`STAGES` steps (see the module notes).
    block_samples : int, optional
        With ``"block"`` or ``"staged"``: the block [1], a divisor of the control period's samples.

    Raises
    ------
    ValueError
        ``fmu_step`` not one of :data:`FMU_STEPS`; ``block_samples`` given with
        ``"sample"`` (other than 1) or not a divisor of the control period's samples.
    """
    if fmu_step not in FMU_STEPS:
        raise ValueError(f"fmu_step: expected one of {', '.join(map(repr, FMU_STEPS))}, got {fmu_step!r}")
    fs = cfg.scenario.sensors.sample_rate
    chunk = _control_chunk(cfg, fs)
    if fmu_step == "sample":
        if block_samples not in (None, 1):
            raise ValueError(f"block_samples: expected 1 (or none) with fmu_step 'sample', got {block_samples!r}")
        return 1
    if block_samples is None:
        return chunk
    if (isinstance(block_samples, bool) or not isinstance(block_samples, int) or block_samples < 1
            or chunk % block_samples):
        divisors = [d for d in range(1, chunk + 1) if chunk % d == 0]
        shown = ", ".join(map(str, divisors if len(divisors) <= 12 else divisors[:6] + ["..."] + divisors[-3:]))
        raise ValueError(f"block_samples: expected a divisor of the control period's {chunk} samples "
                         f"({1 / cfg.control_rate:g} s at {fs:g} Hz: {shown}), got {block_samples!r}")
    return block_samples


def _build_fmus(cfg: DragFreeConfig, directory: Path, block: int) -> None:
    """The loop's four FMUs, ``block`` samples a step, into ``directory``."""
    from ..fmi.export.builder import (
        build_controller_fmu,
        build_estimator_fmu,
        build_plant_fmu,
        build_spacecraft_fmu,
    )

    scenario = cfg.scenario
    fs = scenario.sensors.sample_rate
    _, loop = loop_design(cfg)
    build_spacecraft_fmu(directory / "MgrsSpacecraft.fmu", cfg.spacecraft, sample_rate=fs,
                         seed=scenario.simulation.seed + 1000, block_samples=block)
    build_plant_fmu(directory / "MgrsPlant.fmu", scenario, block_samples=block)
    build_estimator_fmu(directory / "MgrsEstimator.fmu", scenario, method=_estimator_options(cfg)[0],
                        output_rate=cfg.output_rate, block_duration=cfg.block_duration, attenuation=cfg.attenuation,
                        dropouts=str(DropoutSchedule(cfg.dropouts)), block_samples=block, attitude=cfg.attitude)
    # the controller steps on new estimates only: through a dropout it holds its command
    build_controller_fmu(directory / "MgrsController.fmu", loop.to_controller(), hold_without_new_input=True)


def _connections(block: int) -> list[tuple[str, str]]:
    """The loop's connections, source and destination, one sample or a block a step."""
    axes = _AXES
    if block == 1:
        handover = ([(f"spacecraft.p.{a}", f"plant.p.{a}") for a in axes]
                    + [(f"spacecraft.attitude.{a}", f"plant.attitude.{a}") for a in axes]
                    + [("plant.z[*]", "estimator.z[*]")])
    else:
        handover = ([(f"spacecraft.p_block.{a}[*]", f"plant.p_block.{a}[*]") for a in axes]
                    + [(f"spacecraft.attitude_block.{a}[*]", f"plant.attitude_block.{a}[*]") for a in axes]
                    + [("spacecraft.samples", "plant.input_samples"), ("plant.z_block[*]", "estimator.z_block[*]"),
                       ("plant.samples", "estimator.input_samples")])
    return (handover
            + [(f"estimator.p_hat.{a}", f"controller.p_hat.{a}") for a in axes]
            + [("estimator.estimates", "controller.input_count")]
            + [(f"controller.thrust.{a}", f"spacecraft.thrust.{a}") for a in axes])


def _system_text(cfg: DragFreeConfig, block: int, stages: int = 1) -> str:
    """The system file of the loop, ``block`` samples a step, or with ``stages`` > 1 a
    block's period in that many steps (see :func:`build_dragfree_system`)."""
    axes = _AXES
    fs = cfg.scenario.sensors.sample_rate
    p_record = ([f'"spacecraft.p.{a}"' for a in axes] if block == 1
                else [f'"spacecraft.p_block.{a}[*]"' for a in axes])
    what = "one sample a step" if block == 1 else f"blocks of {block} samples a step"
    if stages > 1:
        what = (f"blocks of {block} samples, each block's period in {stages} steps: the spacecraft moves the block "
                "in the first, the plant and the estimator take it when it has reached them, the controller "
                "updates in the last (its offset), so that every value is out a step before it is read, in any "
                "master")
    steps_per_period = stages * _control_chunk(cfg, fs) // block
    offset = (steps_per_period - 1) * block / (stages * fs)  # the controller's: the last step of each period
    parameters = {"controller": f"parameters = {{ offset = {offset!r} }}"} if stages > 1 else {}
    lines = [f"# The drag-free loop as four FMUs (mgrs dragfree --fmu), stepped in this order, {what}.",
             f"stop_time = {round(cfg.duration * fs / block) * block / fs!r}", f"step = {block / (stages * fs)!r}",
             "record = [" + ", ".join(p_record + [f'"estimator.p_hat.{a}"' for a in axes]
                                      + ['"estimator.estimate_time"', '"estimator.estimates"']
                                      + [f'"controller.thrust.{a}"' for a in axes]
                                      + ['"spacecraft.saturated_steps"']) + "]", ""]
    for name, fmu in zip(SYSTEM_NAMES, ("MgrsSpacecraft.fmu", "MgrsPlant.fmu", "MgrsEstimator.fmu",
                                        "MgrsController.fmu")):
        lines += ["[[component]]", f'name = "{name}"', f'fmu = "{fmu}"', *parameters.get(name, "").splitlines(), ""]
    for src, dst in _connections(block):
        lines += ["[[connection]]", f'from = "{src}"', f'to = "{dst}"', ""]
    return "\n".join(lines)


def build_dragfree_system(cfg: DragFreeConfig, directory: str | Path, *, fmu_step: str = "sample",
                          block_samples: int | None = None) -> Path:
    """Build the four FMUs of the loop (spacecraft, plant, estimator, controller) into
    ``directory`` and write ``dragfree_system.toml``, the system file for ``mgrs cosim``
    and :func:`run_dragfree_fmu`; return its path.

    ``fmu_step`` and ``block_samples`` as :func:`fmu_block_samples` takes them (default here:
    ``"sample"``, one sample a step). With blocks of N samples the step is N/fs for all four
    FMUs, staged N/(4 fs) with the controller's ``offset`` set (see the module notes). The
    system records p at every sample (``spacecraft.p_block.*``) and the others once a step.
    """
    block = fmu_block_samples(cfg, fmu_step, block_samples)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _build_fmus(cfg, directory, block)
    path = directory / "dragfree_system.toml"
    path.write_text(_system_text(cfg, block, STAGES if fmu_step == "staged" else 1))
    return path


def _run_system(system, engine: str, duration: float, every: int, on_progress, timing,
                first: int = 1) -> dict[str, np.ndarray]:
    """The records of ``system`` run for ``duration`` [s] with ``engine``, every
    ``every``-th communication point (libcosim: from the ``first``-th on; the harness records
    the start as well)."""
    def tick(steps: int) -> None:
        if on_progress is not None:
            on_progress(steps * system.step)

    if engine == "python":
        from ..fmi.host.master import FmuComponent, Master

        parts = [FmuComponent(c["fmu"], c["name"], c["parameters"]) for c in system.components]
        return Master(parts, system.connections).run(duration, system.step, record=system.record,
                                                     record_every=every, on_progress=tick, timing=timing)
    from ..fmi.host.libcosim import LibcosimFmu, run_libcosim

    parts = [LibcosimFmu(c["fmu"], c["name"], c["parameters"]) for c in system.components]
    return run_libcosim(parts, system.connections, duration, system.step, record=system.record,
                        record_every=every, record_first=first, on_progress=tick, timing=timing)


def run_dragfree_fmu(cfg: DragFreeConfig, *, engine: str = "python", output: str | Path | None = None,
                     fmu_dir: str | Path | None = None, record_rate: float = 100.0,
                     traces: bool = False, system: str | Path | None = None, on_progress=None,
                     fmu_step: str | None = None, block_samples: int | None = None,
                     timing: dict[str, float] | None = None) -> dict[str, Any]:
    """The loop as a pure FMU co-simulation: build the four FMUs (into ``fmu_dir``, default
    ``output/fmus`` or a temporary directory; ``fmu_step``, ``block_samples``: as
    :func:`build_dragfree_system` takes them, default here blocks of one control period,
    staged in libcosim: :func:`default_fmu_step`), run them with ``engine`` (``python``: the
    harness, Gauss–Seidel; ``libcosim``: one step of delay per connection; ``system``: a
    system file written before by :func:`build_dragfree_system`, run instead, its steps
    whatever it was built with), and
    summarise as :func:`mgrs_fmu.runs.loop.run_dragfree` does (with ``traces``: the same
    arrays, the thrust at the control rate; ``on_progress(s)`` is called with the simulated
    seconds done).

    One sample a step: p is recorded at ``record_rate`` [Hz]. Blocks: p at every sample,
    the rest once a block. In the harness with blocks of one control period, and staged in
    either engine, the FMUs make the library loop's calls in its order on its values: the
    summary's figures are the library loop's bit for bit (``rows_lost`` and the timing
    aside). Unstaged, libcosim delays every connection by one step: the plant sees the
    spacecraft's block, the estimator the plant's and the controller the estimator's one
    step later, three steps more latency than the library's (3 ms with one sample a step,
    0.3 s with blocks of 0.1 s; smaller blocks bring it closer). ``timing``, a dict,
    receives the engine's timings (``Master.run``, ``run_libcosim``).
    """
    import tempfile

    from ..fmi.host.system import load_system

    if engine not in ("python", "libcosim"):
        raise ValueError(f"engine: expected 'python' or 'libcosim', got {engine!r}")
    check_duration(cfg)
    with tempfile.TemporaryDirectory(prefix="mgrs_dragfree_") as tmp:
        where = Path(fmu_dir) if fmu_dir else (Path(output) / "fmus" if output is not None else Path(tmp))
        system = load_system(system if system is not None else build_dragfree_system(
            cfg, where, fmu_step=fmu_step or default_fmu_step(engine), block_samples=block_samples))
        plant = Plant(cfg.scenario, attitude_input=True)
        fs = plant.sample_rate
        block, stages, every = _record_plan(system, fs, record_rate, cfg.control_rate)
        blocks = block > 1  # one sample a step otherwise
        start = time.perf_counter()
        series = _run_system(system, engine, cfg.duration, every, on_progress, timing, first=stages)
        wall = time.perf_counter() - start
    latency, loop = loop_design(cfg)
    records = _block_records if blocks else _sample_records
    t_p, p_true, t_control, thrusts, clipped, series = records(cfg, series, block, fs, stages)
    count = series["estimator.estimates"]
    new = np.flatnonzero(np.diff(count, prepend=0) > 0)  # points where a new row was out
    t_hat = series["estimator.estimate_time"][new]
    p_hat = np.stack([series[f"estimator.p_hat.{a}"][new] for a in _AXES], axis=1)
    summary = _summarise(cfg, plant, loop, latency, t_p, p_true, t_hat, p_hat, thrusts, clipped, 0, wall)
    summary["engine"] = engine
    summary["fmu_step"] = "staged" if stages > 1 else "block" if blocks else "sample"
    summary["block_samples"] = block if blocks else 1
    summary["steps_per_block"] = stages
    summary["rows_missed_by_record"] = int(count[-1] - new.size)
    return _finish(summary, cfg, loop, output, {"t_p": t_p, "p": p_true, "t_hat": t_hat, "p_hat": p_hat,
                                                "t_control": t_control, "thrust": thrusts} if traces else None)


def _record_plan(system, fs: float, record_rate: float, control_rate: float) -> tuple[int, int, int]:
    """The samples a block of ``system`` moves and the communication steps of its period
    (more than one: staged), read from its step and its record of p (a block records
    ``spacecraft.p_block.x[1]`` … ``[N]``), and the steps between records: a block's (p at
    every sample), or one sample a step at ``record_rate`` [Hz], at least the control rate."""
    recorded = sum(c == "spacecraft" and v.startswith("p_block.x[") for c, v in system.record)
    block = recorded or round(system.step * fs)
    stages = max(1, round(block / (system.step * fs)))
    every = stages if recorded else max(1, int(round(fs / record_rate)))
    if not recorded and every * control_rate > fs:
        raise ValueError(f"record_rate: expected at least the control rate {control_rate:g} Hz, got {record_rate!r}")
    return block, stages, every


def _sample_records(cfg: DragFreeConfig, series: dict[str, np.ndarray], block: int, fs: float, stages: int = 1):
    """From the records of a run at one sample a step: the record times and p at them, the
    thrust applied over period k (the controller output just after t_k: it updates in the
    step that starts on the period), the times a clipped command was applied (to the record
    interval), and the records."""
    t_p = series["time"]
    p_true = np.stack([series[f"spacecraft.p.{a}"] for a in _AXES], axis=1)
    t_control = np.arange(1, int(round(cfg.duration * cfg.control_rate))) / cfg.control_rate
    after = np.searchsorted(t_p, t_control + 1e-9, side="right")
    t_control = t_control[after < t_p.size]
    after = after[after < t_p.size]
    thrusts = np.stack([series[f"controller.thrust.{a}"][after] for a in _AXES], axis=1)
    steps_clipped = series["spacecraft.saturated_steps"]
    clipped = t_p[np.flatnonzero(np.diff(steps_clipped, prepend=0) > 0)]
    return t_p, p_true, t_control, thrusts, clipped, series


def _block_records(cfg: DragFreeConfig, series: dict[str, np.ndarray], block: int, fs: float, stages: int = 1):
    """From the records of a run in blocks of ``block`` samples (one row a block, at its
    end; the harness's first at t = 0 with no block yet): the sample times and p at every
    sample as :func:`mgrs_fmu.runs.loop.run_dragfree` keeps them, the thrust at the control
    rate as it keeps it (the command of the controller step that used the rows of the period
    ending at t_k: the step ending at t_k when it is one period long or staged, the step
    starting at t_k otherwise), the times a clipped command was computed (staged: at the
    end of the block before the one that applied it), and the rows of the blocks (t > 0)."""
    stepped = series["time"] > 0.5 * block / fs
    rows = {key: values[stepped] for key, values in series.items()}
    t_rec = rows["time"]
    p_true = np.concatenate([np.stack([rows[f"spacecraft.p_block.{a}[{j}]"] for a in "xyz"], axis=-1)
                             [:, None, :] for j in range(1, block + 1)], axis=1).reshape(-1, 3)
    t_p = np.arange(p_true.shape[0]) / fs
    period = 1.0 / cfg.control_rate
    ratio = round(period * fs / block)
    t_control = np.arange(1, round(cfg.duration * cfg.control_rate) + 1) / cfg.control_rate
    at = np.searchsorted(t_rec, t_control + (block / fs if ratio > 1 and stages == 1 else 0.0) - 1e-9, side="left")
    t_control, at = t_control[at < t_rec.size], at[at < t_rec.size]
    thrusts = np.stack([rows[f"controller.thrust.{a}"][at] for a in "xyz"], axis=1)
    # a clipped command counts in the step that applies it, one period after it was computed
    applied = np.flatnonzero(np.diff(rows["spacecraft.saturated_steps"], prepend=0) > 0)
    clipped = t_rec[applied] - (period if stages == 1 else block / fs)
    return t_p, p_true, t_control, thrusts, clipped, rows
