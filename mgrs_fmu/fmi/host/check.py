"""``mgrs fmu check``: any vendor's FMI 2.0 or 3.0 Co-Simulation FMU validated with fmpy and
simulated briefly, every problem found reported rather than raised."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from .system import whole_steps

__all__ = ["check_fmu"]


def _check_step(md) -> float:
    """The step [s] an FMU is checked at: ``block_samples``/``sample_rate`` (1/``sample_rate``
    without ``block_samples``) when it has that parameter, else its default experiment's
    step, else 1 ms."""
    names = {v.name: v for v in md.modelVariables}
    step = None
    if "sample_rate" in names and names["sample_rate"].start is not None:
        block = names.get("block_samples")
        step = (int(block.start) if block is not None else 1) / float(names["sample_rate"].start)
    elif md.defaultExperiment is not None and md.defaultExperiment.stepSize is not None:
        step = float(md.defaultExperiment.stepSize)
    return step or 1e-3


def _read(path: Path) -> tuple[list[str], object | None, str]:
    """The problems of the archive and model description at ``path``, the description (None
    where it cannot be used) and the summary that goes with the problems."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    if not path.is_file():
        return [f"{path}: no such file"], None, "not checked"
    try:
        problems = [str(p) for p in validate_fmu(str(path))]
        md = read_model_description(str(path), validate=False)
    except Exception as error:  # a broken archive or XML: report it, do not raise
        return [f"{path}: {error}"], None, "not checked"
    if problems:
        return problems, None, f"{path}: model description invalid"
    if md.coSimulation is None:
        return [f"{path}: expected a Co-Simulation FMU, it has no CoSimulation interface"], None, "not checked"
    return [], md, ""


def _outputs_problems(result, steps: int) -> list[str]:
    """What is wrong with the simulated ``result`` of ``steps`` steps: points missing, an
    output not finite."""
    import numpy as np

    problems = []
    expected = steps + 1
    if result.shape[0] < expected:
        problems.append(f"simulation stopped after {result.shape[0]} of {expected} communication points")
    for name in result.dtype.names[1:]:
        if not np.all(np.isfinite(result[name])):
            problems.append(f"output {name} is not finite")
    return problems


def check_fmu(path: str | Path, *, duration: float | None = None) -> tuple[list[str], str]:
    """Validate an FMI 2.0 or 3.0 Co-Simulation FMU with fmpy and simulate it for ``duration`` [s].

    The step is ``block_samples``/``sample_rate`` (1/``sample_rate`` without
    ``block_samples``) when the FMU has that parameter, else its default
    experiment's step, else 1 ms. ``duration`` must be a whole number of steps (a
    ValueError names it otherwise); by default 0.1 s rounded up to whole steps. Returns
    the problems found (empty when none) and a one-line summary.
    """
    from fmpy import extract, simulate_fmu

    path = Path(path)
    problems, md, summary = _read(path)
    if md is None:
        return problems, summary
    step = _check_step(md)
    if duration is None:
        duration = max(1, math.ceil(0.1 / step - 1e-9)) * step
    steps = whole_steps(duration, step, "duration", steps="the FMU's steps")
    messages: list[str] = []

    def logger(*args) -> None:
        text = args[-1]
        messages.append(text.decode(errors="replace") if isinstance(text, bytes) else str(text))

    # Unzipped here, not by simulate_fmu: it removes its own unzipped copy only when the
    # simulation succeeds.
    with tempfile.TemporaryDirectory(prefix="mgrs_check_", ignore_cleanup_errors=True) as unzipped:
        extract(str(path), unzipdir=unzipped)
        try:
            result = simulate_fmu(unzipped, stop_time=duration, step_size=step, output_interval=step, logger=logger,
                                  fmi_call_logger=None)
        except Exception as error:
            return [f"simulation failed: {error}"] + [f"FMU said: {m}" for m in messages], f"{path}: failed"
    problems = _outputs_problems(result, steps)
    outputs = len(result.dtype.names) - 1
    return problems, (f"{path}: valid FMI {md.fmiVersion} co-simulation, {len(md.modelVariables)} variables, "
                      f"{outputs} outputs finite over {result.shape[0]} points at step {step:g} s "
                      f"({steps} steps)")
