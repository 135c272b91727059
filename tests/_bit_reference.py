"""The outputs whose bits speed work must not change, and the record of them.

Each case runs a piece of the project for a fixed seed (plant, estimators, the drag-free loop)
and returns its output arrays. ``python tests/_bit_reference.py`` records them in
``tests/data/bit_reference.json`` (a SHA-256 per array, with the machine they were computed
on) and ``tests/data/bit_reference.npz`` (every 25th row, for another machine);
``tests/test_bit_reference.py`` recomputes them. Record anew only when an output is meant to
change (``python tests/_bit_reference.py CASE …`` records those cases alone), and say so in
the commit; the record keeps the commit each case was recorded at.

Bits are promised on one machine only: the machine key is what decides them here (the CPU's
vendor, family, model, stepping and feature flags, the C library, Python, NumPy, SciPy and
its BLAS build with the kernel it chose, the OpenBLAS settings, FINUFFT). Where any of these
differs from the record's, only the round-off bounds are checked.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"
JSON = DATA / "bit_reference.json"
NPZ = DATA / "bit_reference.npz"
ROW_STRIDE = 25


def _cpu() -> dict[str, str]:
    """The processor as /proc/cpuinfo names it: vendor, family, model, stepping and a digest
    of its feature flags (the vector units NumPy, OpenBLAS, libm and FINUFFT dispatch on).
    The marketing name alone does not tell two processors apart: an "AMD EPYC" of family 25
    (AVX2) and one of family 26 (AVX-512) give different bits."""
    fields = {"model name": "cpu", "vendor_id": "vendor", "cpu family": "family", "model": "model",
              "stepping": "stepping", "flags": "flags"}
    found: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            name = fields.get(key.strip())
            if name and name not in found:
                found[name] = value.strip()
            if not line.strip() and found:
                break  # the first processor's block
    except OSError:
        pass
    if "flags" in found:
        found["flags"] = hashlib.sha256(" ".join(sorted(found["flags"].split())).encode()).hexdigest()[:16]
    return {"cpu": found.pop("cpu", platform.processor()), **found}


def machine_key() -> dict[str, str]:
    """What the bits of a run depend on, as far as this process can tell: the processor and
    its features, the C library, Python, NumPy, SciPy and FINUFFT, the BLAS build with the
    kernel it chose and the OpenBLAS settings of the environment."""
    import os

    import finufft
    import scipy
    import scipy.linalg  # noqa: F401  (its BLAS loaded too, so the key does not depend on what ran before)
    from threadpoolctl import threadpool_info

    blas = [f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}" for i in threadpool_info()
            if i.get("user_api") == "blas"]
    openblas = {k: v for k, v in sorted(os.environ.items()) if k.startswith("OPENBLAS_")}
    return {**_cpu(), "machine": platform.machine(), "libc": " ".join(platform.libc_ver()),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "blas": "; ".join(sorted(blas)), "openblas_env": " ".join(f"{k}={v}" for k, v in openblas.items()),
            "finufft": getattr(finufft, "__version__", "?")}


def _plant(model: str, **spin) -> dict[str, np.ndarray]:
    from models.plant import Plant
    from models.scenario import scenario_from_dict

    sc = scenario_from_dict({
        "testmass": {"l_max": 1000 if model == "simplified" else 200, "k1": 0.1},
        "spin": {"frequency": 10.0, **spin},
        "sensors": {"layout": "icosahedral", "count": 12, "model": model},
        "simulation": {"seed": 7},
    })
    plant = Plant(sc)
    first = plant.step(2500)
    rest = plant.step(2500)
    return {"z": np.concatenate([first.z, rest.z])}


def _estimates(method: str) -> dict[str, np.ndarray]:
    from estimators.factory import make_estimator
    from models.plant import Plant
    from models.scenario import scenario_from_dict

    sc = scenario_from_dict({"testmass": {"l_max": 200}, "spin": {"frequency": 10.0037},
                             "sensors": {"layout": "icosahedral", "count": 12}, "simulation": {"seed": 11}})
    plant = Plant(sc)
    z = plant.step(30_000).z
    est = make_estimator(method, plant.sample_rate, plant.sensor_direction)
    out = [est.step(z[i: i + 7000]) for i in range(0, z.shape[0], 7000)]
    out.append(est.finish())
    rows = [o for o in out if len(o)]
    return {name: np.concatenate([getattr(o, name) for o in rows])
            for name in ("time", "p", "p_covariance", "spin_frequency", "spin_frequency_std")}


def _loop() -> dict[str, np.ndarray]:
    from mgrs_fmu.runs.loop import load_dragfree, run_dragfree

    cfg = load_dragfree(Path(__file__).parents[1] / "scenarios" / "dragfree.toml")
    cfg.duration = 20.0
    traces = run_dragfree(cfg, traces=True)["traces"]
    return {name: np.asarray(traces[name], dtype=float) for name in ("p", "p_hat", "thrust")}


CASES: dict[str, Callable[[], dict[str, np.ndarray]]] = {
    "plant_simplified": lambda: _plant("simplified"),
    "plant_full": lambda: _plant("full", polhode_angle=0.01),
    "plant_full_damped": lambda: _plant("full", polhode_angle=0.01, polhode_damping_rate=6e-5),
    "estimate_ls": lambda: _estimates("ls"),
    "estimate_kf": lambda: _estimates("kf"),
    "dragfree_loop": _loop,
}


def digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a, dtype=float)
    return hashlib.sha256(repr(a.shape).encode() + a.tobytes()).hexdigest()


def record(names: list[str] | None = None) -> None:
    """Record every case, or only ``names`` (the others kept as recorded, on the same machine)."""
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False,
                            cwd=Path(__file__).parents[1]).stdout.strip()
    digests, rows, commits = {}, {}, {}
    if names:
        before = json.loads(JSON.read_text())
        if before["machine"] != machine_key():
            raise SystemExit("the record was made on another machine: record every case")
        digests, commits = before["cases"], before.get("commits", {})
        with np.load(NPZ) as old:
            rows = {k: old[k] for k in old.files}
    for name in names or CASES:
        out = CASES[name]()
        digests[name] = {k: digest(v) for k, v in out.items()}
        rows.update({f"{name}.{k}": np.ascontiguousarray(v[::ROW_STRIDE]) for k, v in out.items()})
        commits[name] = commit
        print(name, {k: v.shape for k, v in out.items()})
    DATA.mkdir(exist_ok=True)
    JSON.write_text(json.dumps({"commits": commits, "machine": machine_key(), "cases": digests}, indent=1) + "\n")
    np.savez_compressed(NPZ, **rows)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parents[1]))
    record(sys.argv[1:])
