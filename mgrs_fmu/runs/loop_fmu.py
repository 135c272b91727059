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

__all__ = ["FMU_STEPS", "SYSTEM_NAMES", "build_dragfree_system", "fmu_block_samples", "run_dragfree_fmu"]

#: the components of the loop's system, in the order they are stepped
SYSTEM_NAMES = ("spacecraft", "plant", "estimator", "controller")
#: the FMU loop's communication steps: a block of samples (the control period by default) or one sample
FMU_STEPS = ("block", "sample")
_AXES = "xyz"


def fmu_block_samples(cfg: DragFreeConfig, fmu_step: str = "block", block_samples: int | None = None) -> int:
    """The samples one communication step of the FMU loop moves [1].

    Parameters
    ----------
    cfg : DragFreeConfig
        The loop.
    fmu_step : str
        ``"block"``: ``block_samples`` samples a step, handed between the FMUs as blocks
        (default: the control period's samples); ``"sample"``: one sample a step (1 ms at
        1 kHz), the FMUs' single-sample variables.
    block_samples : int, optional
        With ``"block"``: the block [1], a divisor of the control period's samples.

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
                        dropouts=str(DropoutSchedule(cfg.dropouts)), block_samples=block)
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


def _system_text(cfg: DragFreeConfig, block: int) -> str:
    """The system file of the loop, ``block`` samples a step (see :func:`build_dragfree_system`)."""
    axes = _AXES
    fs = cfg.scenario.sensors.sample_rate
    p_record = ([f'"spacecraft.p.{a}"' for a in axes] if block == 1
                else [f'"spacecraft.p_block.{a}[*]"' for a in axes])
    what = "one sample a step" if block == 1 else f"blocks of {block} samples a step"
    lines = [f"# The drag-free loop as four FMUs (mgrs dragfree --fmu), stepped in this order, {what}.",
             f"stop_time = {round(cfg.duration * fs / block) * block / fs!r}", f"step = {block / fs!r}",
             "record = [" + ", ".join(p_record + [f'"estimator.p_hat.{a}"' for a in axes]
                                      + ['"estimator.estimate_time"', '"estimator.estimates"']
                                      + [f'"controller.thrust.{a}"' for a in axes]
                                      + ['"spacecraft.saturated_steps"']) + "]", ""]
    for name, fmu in zip(SYSTEM_NAMES, ("MgrsSpacecraft.fmu", "MgrsPlant.fmu", "MgrsEstimator.fmu",
                                        "MgrsController.fmu")):
        lines += ["[[component]]", f'name = "{name}"', f'fmu = "{fmu}"', ""]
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
    FMUs (see the module notes). The system records p at every sample
    (``spacecraft.p_block.*``) and the others once a step.
    """
    block = fmu_block_samples(cfg, fmu_step, block_samples)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _build_fmus(cfg, directory, block)
    path = directory / "dragfree_system.toml"
    path.write_text(_system_text(cfg, block))
    return path


def _run_system(system, engine: str, duration: float, every: int, on_progress, timing) -> dict[str, np.ndarray]:
    """The records of ``system`` run for ``duration`` [s] with ``engine``, every
    ``every``-th communication point."""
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
                        record_every=every, on_progress=tick, timing=timing)


def run_dragfree_fmu(cfg: DragFreeConfig, *, engine: str = "python", output: str | Path | None = None,
                     fmu_dir: str | Path | None = None, record_rate: float = 100.0,
                     traces: bool = False, system: str | Path | None = None, on_progress=None,
                     fmu_step: str = "block", block_samples: int | None = None,
                     timing: dict[str, float] | None = None) -> dict[str, Any]:
    """The loop as a pure FMU co-simulation: build the four FMUs (into ``fmu_dir``, default
    ``output/fmus`` or a temporary directory; ``fmu_step``, ``block_samples``: as
    :func:`build_dragfree_system` takes them, default here blocks of one control period),
    run them with ``engine`` (``python``: the harness, Gauss–Seidel; ``libcosim``: one step
    of delay per connection; ``system``: a system file written before by
    :func:`build_dragfree_system`, run instead, its step whatever it was built with), and
    summarise as :func:`mgrs_fmu.runs.loop.run_dragfree` does (with ``traces``: the same
    arrays, the thrust at the control rate; ``on_progress(s)`` is called with the simulated
    seconds done).

    One sample a step: p is recorded at ``record_rate`` [Hz]. Blocks: p at every sample,
    the rest once a step. In the harness with blocks of one control period the FMUs make
    the library loop's calls in its order: the summary's figures are the library loop's bit
    for bit (``rows_lost`` and the timing aside). libcosim delays every connection by one
    step: the plant sees the spacecraft's block, the estimator the plant's and the
    controller the estimator's one step later, three steps more latency than the library's
    (3 ms with one sample a step, 0.3 s with blocks of 0.1 s; smaller blocks bring it
    closer). ``timing``, a dict, receives the engine's timings (``Master.run``, ``run_libcosim``).
    """
    import tempfile

    from ..fmi.host.system import load_system

    if engine not in ("python", "libcosim"):
        raise ValueError(f"engine: expected 'python' or 'libcosim', got {engine!r}")
    check_duration(cfg)
    with tempfile.TemporaryDirectory(prefix="mgrs_dragfree_") as tmp:
        where = Path(fmu_dir) if fmu_dir else (Path(output) / "fmus" if output is not None else Path(tmp))
        system = load_system(system if system is not None else build_dragfree_system(
            cfg, where, fmu_step=fmu_step, block_samples=block_samples))
        plant = Plant(cfg.scenario, attitude_input=True)
        fs = plant.sample_rate
        block = round(system.step * fs)
        blocks = any(c == "spacecraft" and v.startswith("p_block.") for c, v in system.record)
        every = 1 if blocks else max(1, int(round(fs / record_rate)))
        if every * cfg.control_rate > fs:
            raise ValueError(f"record_rate: expected at least the control rate {cfg.control_rate:g} Hz, got {record_rate!r}")
        start = time.perf_counter()
        series = _run_system(system, engine, cfg.duration, every, on_progress, timing)
        wall = time.perf_counter() - start
    latency, loop = loop_design(cfg)
    records = _block_records if blocks else _sample_records
    t_p, p_true, t_control, thrusts, clipped, series = records(cfg, series, block, fs)
    count = series["estimator.estimates"]
    new = np.flatnonzero(np.diff(count, prepend=0) > 0)  # points where a new row was out
    t_hat = series["estimator.estimate_time"][new]
    p_hat = np.stack([series[f"estimator.p_hat.{a}"][new] for a in _AXES], axis=1)
    summary = _summarise(cfg, plant, loop, latency, t_p, p_true, t_hat, p_hat, thrusts, clipped, 0, wall)
    summary["engine"] = engine
    summary["fmu_step"] = "block" if blocks else "sample"
    summary["block_samples"] = block if blocks else 1
    summary["rows_missed_by_record"] = int(count[-1] - new.size)
    return _finish(summary, cfg, loop, output, {"t_p": t_p, "p": p_true, "t_hat": t_hat, "p_hat": p_hat,
                                                "t_control": t_control, "thrust": thrusts} if traces else None)


def _sample_records(cfg: DragFreeConfig, series: dict[str, np.ndarray], block: int, fs: float):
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


def _block_records(cfg: DragFreeConfig, series: dict[str, np.ndarray], block: int, fs: float):
    """From the records of a run in blocks of ``block`` samples (one row a step, the harness's
    first at t = 0 with no block yet): the sample times and p at every sample as
    :func:`mgrs_fmu.runs.loop.run_dragfree` keeps them, the thrust at the control rate as it keeps it (the
    command of the controller step that used the rows of the period ending at t_k: the step
    ending at t_k when it is one period long, the step starting at t_k otherwise), the times
    a clipped command was computed, and the rows of the steps (t > 0)."""
    stepped = series["time"] > 0.5 * block / fs
    rows = {key: values[stepped] for key, values in series.items()}
    t_rec = rows["time"]
    p_true = np.concatenate([np.stack([rows[f"spacecraft.p_block.{a}[{j}]"] for a in "xyz"], axis=-1)
                             [:, None, :] for j in range(1, block + 1)], axis=1).reshape(-1, 3)
    t_p = np.arange(p_true.shape[0]) / fs
    period = 1.0 / cfg.control_rate
    ratio = round(period * fs / block)
    t_control = np.arange(1, round(cfg.duration * cfg.control_rate) + 1) / cfg.control_rate
    at = np.searchsorted(t_rec, t_control + (block / fs if ratio > 1 else 0.0) - 1e-9, side="left")
    t_control, at = t_control[at < t_rec.size], at[at < t_rec.size]
    thrusts = np.stack([rows[f"controller.thrust.{a}"][at] for a in "xyz"], axis=1)
    # a clipped command counts in the step that applies it, one period after it was computed
    applied = np.flatnonzero(np.diff(rows["spacecraft.saturated_steps"], prepend=0) > 0)
    clipped = t_rec[applied] - period
    return t_p, p_true, t_control, thrusts, clipped, rows
