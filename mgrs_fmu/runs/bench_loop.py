"""The drag-free loop's co-simulation speed (``mgrs bench loop``): the four FMUs of
``scenarios/dragfree.toml`` (spacecraft, plant, estimator, controller) in the harness and
in libcosim, against the floor of the FMI machinery those hosts put around every step.

**The floor.** Whatever its model, a step of an FMU of this exporter through a host costs
the host's doStep call (fmpy's ctypes call, or libcosim's C++ slave), the FMU's native
library entering Python, the runtime's mode, step and status rules, and the transfers of
the connected values (one get and one set per connected pair of FMUs in the harness,
libcosim's own copies), and the host's record. An FMU that does nothing in its step but
copy its one input to its one output (``MgrsPassThrough``, built by the same exporter with
the same native library and runtime, :func:`trivial_fmu_wall`) pays all of that and no
model: it is the least a system of that many of these FMUs costs per communication step
through that host. Stepped through the same host, as many FMUs, the same step and as many
steps, connected in a ring as the loop is, its wall time is the floor; the loop's wall over
it (``*_floor_ratio``) says how far the loop is above what the FMI machinery alone would
take: 1 is at the floor, and what lies above is the models' own work (the library loop,
timed here too, does it without FMUs) and the data the loop hands over (blocks of 1200
sensor samples and 600 spacecraft samples a step). Initialisation (instantiation, the
plant's line tables, libcosim's first step, in which it initialises the FMUs) is timed
apart and is in neither figure.

The loop runs in blocks of one control period (0.1 s: 10 FMI steps per simulated second
per FMU, against 1000 at one sample a step) in both hosts, and staged in libcosim as well
(each block's period in four steps, one per FMU: 40 FMI steps per simulated second per FMU,
the library loop's figures; its floor is the pass-through ring at that step).
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

__all__ = ["HOSTS", "bench_loop", "trivial_fmu_wall"]

#: the hosts :func:`trivial_fmu_wall` steps through ("python" is the harness too)
HOSTS = ("harness", "python", "libcosim")
_ROOT = Path(__file__).resolve().parents[2]
#: summary figures compared between the FMU loop and the library loop
_FIGURES = ("residual_rms_m", "residual_asd_max_1_30mHz_m_rthz", "measurement_error_rms_m",
            "measurement_error_asd_m_rthz", "thrust_min_n", "thrust_max_n", "thrust_saturated")


def _check_trivial(host: str, n_fmus: int, step: float, n_steps: int, fmi_version: int) -> None:
    """The arguments of :func:`trivial_fmu_wall` checked, a ValueError naming the first bad one."""
    if host not in HOSTS:
        raise ValueError(f"host: expected one of {', '.join(map(repr, HOSTS))}, got {host!r}")
    for name, value in (("n_fmus", n_fmus), ("n_steps", n_steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not (math.isfinite(step) and step > 0):
        raise ValueError(f"step: expected a number > 0 s, got {step!r}")
    if host == "libcosim" and fmi_version != 2:
        raise ValueError(f"fmi_version: expected 2 with libcosim (it loads no FMI 3.0 FMU), got {fmi_version!r}")


def trivial_fmu_wall(host: str, n_fmus: int, step: float, n_steps: int, tmp_dir: str | Path, *,
                     fmi_version: int = 2) -> float:
    """Wall time [s] of ``n_steps`` communication steps of ``n_fmus`` pass-through FMUs.

    The FMU (``MgrsPassThrough``, :func:`mgrs_fmu.fmi.export.builder.build_passthrough_fmu`:
    the project's exporter, native library and runtime, a step that copies its input
    ``u[1]`` to its output ``y[1]``) is built into ``tmp_dir`` and instantiated ``n_fmus``
    times, connected in a ring (``y[1]`` of each to ``u[1]`` of the next) and run at
    ``step`` [s] with every ``y[1]`` recorded at every step. The time counted is that of
    the steps after initialisation; in libcosim, which initialises the FMUs in its first
    step, that step is run first and not counted.

    Parameters
    ----------
    host : str
        ``"harness"`` (or ``"python"``: :class:`mgrs_fmu.fmi.host.master.Master` through
        fmpy) or ``"libcosim"`` (:func:`mgrs_fmu.fmi.host.libcosim.run_libcosim`).
    n_fmus : int
        Instances [1], >= 1.
    step : float
        Communication step [s], > 0.
    n_steps : int
        Steps timed [1], >= 1.
    tmp_dir : str or Path
        Directory for the FMU (an existing one).
    fmi_version : int
        2 or 3 (keyword-only; libcosim runs FMI 2.0 only).

    Returns
    -------
    float
        Wall time of the ``n_steps`` steps [s].

    Raises
    ------
    ValueError
        An argument out of range, naming it.
    """
    from ..fmi.export.builder import build_passthrough_fmu

    _check_trivial(host, n_fmus, step, n_steps, fmi_version)
    fmu = build_passthrough_fmu(Path(tmp_dir) / f"MgrsPassThrough{fmi_version}.fmu", period=float(step),
                                fmi_version=fmi_version)
    names = [f"pass{i + 1}" for i in range(n_fmus)]
    connections = [(a, "y[1]", b, "u[1]") for a, b in zip(names, names[1:] + names[:1])] if n_fmus > 1 else []
    record = [(name, "y[1]") for name in names]
    timing: dict[str, float] = {}
    if host == "libcosim":
        from ..fmi.host.libcosim import LibcosimFmu, run_libcosim

        run_libcosim([LibcosimFmu(fmu, name) for name in names], connections, (n_steps + 1) * step, step,
                     record=record, record_every=1, timing=timing)
    else:
        from ..fmi.host.master import FmuComponent, Master

        Master([FmuComponent(fmu, name) for name in names], connections).run(n_steps * step, step, record=record,
                                                                              timing=timing)
    return float(timing["steps_s"])


def _same_figures(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a[key] == b[key] for key in _FIGURES)


def bench_loop(*, duration: float = 60.0, repeats: int = 3) -> dict[str, Any]:
    """Time ``duration`` [s] of the four-FMU drag-free loop (``scenarios/dragfree.toml``, its
    default FMU step: blocks of one control period) in the harness and in libcosim, and the
    floor of each host (:func:`trivial_fmu_wall` at the same FMUs × steps); BLAS on one thread.
    Each host's figures and floor are the shortest of ``repeats`` runs.

    Returns
    -------
    dict
        ``harness_real_time_factor``, ``libcosim_real_time_factor`` (simulated over wall
        seconds of the steps), ``harness_floor_ratio``, ``libcosim_floor_ratio`` (the loop's
        wall per step over the pass-through system's), ``*_floor_real_time_factor`` (the
        floor's own speed), ``*_setup_s`` (instantiation and initialisation [s]),
        ``library_real_time_factor`` (:func:`mgrs_fmu.runs.loop.run_dragfree`, the same
        loop without FMUs), ``*_library_slowdown`` (its real-time factor over the host's:
        what the FMUs cost over the models' own work, measured in the same minutes),
        ``harness_equals_library`` / ``libcosim_equals_library``
        (the summary's residual, measurement-error and thrust figures equal bit for bit; in
        libcosim False by design: its step of delay per connection puts three steps, 0.3 s,
        more latency in the loop, see :func:`mgrs_fmu.runs.loop_fmu.run_dragfree_fmu`), the
        same ``libcosim_staged_…`` figures for the staged loop in libcosim (its
        ``libcosim_staged_equals_library`` True: no latency added),
        ``step_s``, ``block_samples``, ``n_fmus``, ``duration_s``.

    Raises
    ------
    ValueError
        ``duration`` not a whole number of control periods, or shorter than the loop's
        figures need (:func:`mgrs_fmu.runs.loop.check_duration`); ``repeats`` below 1.
    """
    from .loop import check_duration, load_dragfree, run_dragfree
    from .loop_fmu import STAGES, build_dragfree_system, fmu_block_samples

    cfg = load_dragfree(_ROOT / "scenarios" / "dragfree.toml")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats: expected an integer >= 1, got {repeats!r}")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration):
        raise ValueError(f"duration: expected a number of seconds, got {duration!r}")
    cfg.duration = float(duration)
    check_duration(cfg)  # the loop's own rule: whole control periods, enough for its figures
    block = fmu_block_samples(cfg)
    fs = cfg.scenario.sensors.sample_rate
    step = block / fs
    n_steps = round(duration / step)
    out: dict[str, Any] = {"duration_s": cfg.duration, "step_s": step, "block_samples": block, "n_fmus": 4}
    with threadpool_limits(limits=1), tempfile.TemporaryDirectory(prefix="mgrs_bench_loop_") as tmp:
        runs = [run_dragfree(cfg) for _ in range(repeats)]
        library = runs[0]
        out["library_real_time_factor"] = max(r["real_time_factor"] for r in runs)
        system = build_dragfree_system(cfg, Path(tmp) / "fmus", fmu_step="block")
        staged = build_dragfree_system(cfg, Path(tmp) / "staged", fmu_step="staged")
        for host, engine, built, stages in (("harness", "python", system, 1), ("libcosim", "libcosim", system, 1),
                                            ("libcosim_staged", "libcosim", staged, STAGES)):
            out.update(_time_host(cfg, host, engine, built, step / stages, n_steps * stages, repeats, tmp, library,
                                  out["library_real_time_factor"]))
    return out


def _time_host(cfg, host: str, engine: str, system, step: float, n_steps: int, repeats: int, tmp: str,
               library: dict[str, Any], library_factor: float) -> dict[str, Any]:
    """The ``{host}_…`` figures of :func:`bench_loop`: the loop's FMUs through ``engine`` and
    the floor through ``host``'s engine at ``step``, the shortest of ``repeats`` runs each
    (the least disturbed)."""
    from .loop_fmu import run_dragfree_fmu

    per_step = floor = setup = wall = math.inf
    for _ in range(repeats):
        timing: dict[str, float] = {}
        start = time.perf_counter()
        summary = run_dragfree_fmu(cfg, engine=engine, system=system, timing=timing)
        wall = min(wall, time.perf_counter() - start)
        steps = int(timing.get("steps_timed", n_steps))
        per_step = min(per_step, timing["steps_s"] / steps)
        setup = min(setup, timing["initialisation_s"])
        floor = min(floor, trivial_fmu_wall(host.split("_")[0], 4, step, steps, tmp) / steps)
    return {f"{host}_wall_s": wall, f"{host}_setup_s": setup, f"{host}_real_time_factor": step / per_step,
            f"{host}_floor_real_time_factor": step / floor, f"{host}_floor_ratio": per_step / floor,
            f"{host}_library_slowdown": library_factor / (step / per_step),
            f"{host}_equals_library": _same_figures(summary, library)}
