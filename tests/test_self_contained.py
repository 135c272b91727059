"""Self-contained FMUs (``mgrs_fmu/fmi/export/standalone.py``), as another machine sees them.

Every kind in both FMI versions is built self-contained once. The tests check what the FMUs
link (``ldd`` on every shared object inside), what they carry (the packages the kind
imports, no others), and run them in the C host under ``env -i`` in a mount namespace where
this machine's Pythons, its virtual environments and the checkout are hidden under empty
tmpfs mounts: the plant's outputs must equal the library's bit for bit.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mgrs_fmu.fmi.export import standalone
from mgrs_fmu.fmi.export.builder import (build_controller_fmu, build_estimator_fmu, build_passthrough_fmu,
                                         build_plant_fmu, build_spacecraft_fmu, fmu_runtime)
from mgrs_fmu.fmi.host.c_host import compile_c_host, unzip_fmu
from models.plant import Plant

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("ldd") is None
                                 or (shutil.which("cc") is None and shutil.which("gcc") is None),
                                 reason="self-contained FMUs are built for Linux, with ldd and a C compiler")]

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("plant", "estimator", "controller", "spacecraft", "passthrough")
#: what no kind imports, so no FMU may carry it
NEVER_CARRIED = ("matplotlib", "control", "h5py", "dask", "PIL", "tqdm", "fmpy", "libcosimpy")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Every kind, self-contained, in both versions: the FMU files, unzipped, and the C host."""
    import control

    from models.controller import DiscreteController
    from models.scenario import scenario_from_dict

    root = tmp_path_factory.mktemp("self_contained")
    scenario = scenario_from_dict({"testmass": {"l_max": 60}, "sensors": {"count": 6, "layout": "octahedral"},
                                   "simulation": {"seed": 5}})
    controller = DiscreteController.from_statespace(
        control.ss(np.diag([0.5, 0.2, -0.3]), np.eye(3), np.eye(3), 0.1 * np.eye(3), 0.01))
    files, unzipped = {}, {}
    for version in (2, 3):
        out = root / f"v{version}"
        common = {"fmi_version": version, "self_contained": True}
        files["plant", version] = build_plant_fmu(out, scenario, **common)
        files["estimator", version] = build_estimator_fmu(out, scenario, method="kf", **common)
        files["controller", version] = build_controller_fmu(out, controller, **common)
        files["spacecraft", version] = build_spacecraft_fmu(out, seed=7, **common)
        files["passthrough", version] = build_passthrough_fmu(out, width=3, **common)
    for key, path in files.items():
        unzipped[key] = unzip_fmu(path, root / f"u_{key[0]}{key[1]}")
    return {"files": files, "unzipped": unzipped, "host": compile_c_host(root), "scenario": scenario, "root": root}


def _carried_packages(path: Path) -> set[str]:
    prefix = f"resources/python/{standalone.python_dir()}/site-packages/"
    with zipfile.ZipFile(path) as fmu:
        return {n[len(prefix):].split("/")[0] for n in fmu.namelist() if n.startswith(prefix)}


def test_every_shared_object_needs_only_what_every_linux_has(built):
    """ldd on every .so inside each FMU, with the FMU's own lib/ as the library path (as its
    native library preloads it): each library resolves inside the FMU or is glibc's, libgcc_s
    or libstdc++ (standalone.SYSTEM_LIBRARIES); nothing is 'not found'."""
    for key, (fmu, _) in built["unzipped"].items():
        problems = standalone.needed_outside(fmu.directory, str(fmu.directory / "resources" / "python" / "lib"))
        assert problems == {}, (key, dict(list(problems.items())[:5]))


def test_each_fmu_carries_what_its_kind_imports_and_says_so(built):
    """The packages are those the kind's run imported: numpy everywhere, scipy not in the
    controller or the pass-through (they import only numpy, or nothing), filterpy only in the
    estimator, none of the project's other dependencies anywhere. The FMU's record names its
    runtime, Python and the newest glibc its shared objects name."""
    carried = {key: _carried_packages(path) for key, path in built["files"].items()}
    for (kind, version), names in carried.items():
        tops = {n.split("-")[0].split(".")[0] for n in names}
        assert not tops & set(NEVER_CARRIED), (kind, version, tops & set(NEVER_CARRIED))
        assert ("filterpy" in tops) == (kind == "estimator"), (kind, tops)
        assert ("scipy" in tops) == (kind in ("plant", "estimator", "spacecraft")), (kind, tops)
        if kind == "passthrough":
            assert tops <= {"numpy"}, tops
        else:
            assert "numpy" in tops, (kind, tops)
        info = fmu_runtime(built["files"][kind, version])
        assert info["runtime"] == "self-contained", info
        assert info["python"].startswith(sysconfig.get_python_version() + "."), info
        assert info["glibc"].startswith("2."), info


def _hidden() -> list[str]:
    """What another machine does not have: every Python prefix (this one's, its base, pyenv's
    versions, the system's), every virtual environment and the checkout."""
    hide = {sys.prefix, sys.base_prefix, str(ROOT)}
    pyenv = Path(sys.base_prefix).parent
    if pyenv.name == "versions":
        hide.add(str(pyenv.parent))
    for pattern in ("/usr/lib/python3*", "/usr/local/lib/python3*", "/usr/lib/x86_64-linux-gnu/libpython3*",
                    "/opt/*/lib/python3*"):
        hide.update(str(p) for p in Path("/").glob(pattern.lstrip("/")))
    env = os.environ.get("VIRTUAL_ENV")
    if env:
        hide.add(env)
    hide = sorted({str(Path(p).resolve()) for p in hide if Path(p).exists()})  # a link's target is what is hidden
    return [p for p in hide if not any(Path(p).is_relative_to(q) and p != q for q in hide)]  # outermost only


def _namespace_run(built, fmus, steps: int, *, quiet: bool = False,
                   environment: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The C host on ``fmus`` under env -i in a private mount namespace with _hidden() covered
    (an empty tmpfs over a directory, /dev/null over a file); pytest skips where the process
    may not create one."""
    probe = subprocess.run(["unshare", "-m", "--propagation", "private", "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"this process may not create a mount namespace (unshare -m: {probe.stderr.strip()})")
    lines = ["set -e"]
    for path in _hidden():
        kind = "-t tmpfs none" if Path(path).is_dir() else "--bind /dev/null"
        lines.append(f"mount {kind} '{path}'")
    kept = " ".join([f"{k}={os.environ[k]}" for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if k in os.environ]
                    + [f"{k}={v}" for k, v in (environment or {}).items()])
    command = " ".join([str(built["host"]), "-q" if quiet else "", "0.001", str(steps)]
                       + [f"'{f.spec()}'" for f in fmus])
    lines.append(f"exec env -i {kept} {command}")
    script = built["root"] / "another_machine.sh"
    script.write_text("\n".join(lines) + "\n")
    return subprocess.run(["unshare", "-m", "--propagation", "private", "sh", str(script)], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.parametrize("version", [2, 3])
def test_the_plant_runs_on_another_machine_bit_for_bit(built, version):
    """No Python, no site-packages, no checkout, an empty environment: the plant's 1001 outputs
    (inputs held at 0) equal Plant.step's to the last bit (printed with 17 digits)."""
    fmu, vr = built["unzipped"]["plant", version]
    fmu.outputs = [vr[f"z[{k + 1}]"] for k in range(6)]
    done = _namespace_run(built, [fmu], 1000)
    assert done.returncode == 0 and done.stdout.splitlines()[-1] == "freed", done.stderr[-3000:]
    rows = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()[:-1]])
    lib = Plant(built["scenario"], attitude_input=True).step(1001, p=np.zeros((1001, 3)), attitude=np.zeros((1001, 3)))
    assert np.array_equal(rows, lib.z)


@pytest.mark.parametrize("out_of_process", [False, True], ids=["in_process", "out_of_process"])
def test_every_kind_runs_on_another_machine_in_one_process(built, out_of_process):
    """All ten FMUs in one C host process under the same hiding: the first starts the Python it
    carries, the others join it and take what it lacks (filterpy, the estimator's stdlib
    modules) from their own runtime; or, with MGRS_FMU_OUT_OF_PROCESS=1, each instance is
    served by its FMU's own Python in a child process. Every instantiation succeeds, every
    output is finite, FMI 2.0 and 3.0 give the same numbers, and the process exits after
    every FMI call."""
    outputs = {"plant": ["z[1]"], "estimator": ["p_hat.x", "spin_frequency"], "controller": ["thrust.x"],
               "spacecraft": ["p.x"], "passthrough": ["y[1]"]}
    fmus = []
    for version in (2, 3):
        for kind, names in outputs.items():
            fmu, vr = built["unzipped"][kind, version]
            fmu.outputs = [vr[n] for n in names]
            fmus.append(fmu)
    done = _namespace_run(built, fmus, 1200, quiet=True,
                          environment={"MGRS_FMU_OUT_OF_PROCESS": "1"} if out_of_process else None)
    assert done.returncode == 0 and done.stdout.splitlines()[-1] == "freed", done.stderr[-3000:]
    last = [float(x) for x in done.stdout.splitlines()[-2].split()]
    half = len(last) // 2
    assert last[:half] == last[half:] and all(np.isfinite(last))


def test_in_this_python_it_runs_in_process_with_the_same_numbers(built):
    """Loaded by fmpy in this process (Python of the same version, the same builds of numpy,
    scipy, finufft): the FMU runs in this interpreter, says so in its log, and gives the
    library's numbers bit for bit."""
    from _fmus import MESSAGES, open_fmu

    md, fmu, vr = open_fmu(built["files"]["plant", 2])
    MESSAGES.clear()
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    refs = [vr[f"z[{k + 1}]"] for k in range(6)]
    rows = [fmu.getReal(refs)]
    for i in range(200):
        fmu.doStep(i * 1e-3, 1e-3)
        rows.append(fmu.getReal(refs))
    fmu.terminate()
    fmu.freeInstance()
    assert any("runs in process, in the running Python" in m for _, m in MESSAGES), MESSAGES[:5]
    lib = Plant(built["scenario"], attitude_input=True).step(201, p=np.zeros((201, 3)), attitude=np.zeros((201, 3)))
    assert np.array_equal(np.array(rows), lib.z)


def _python(minor: str) -> str | None:
    """An interpreter of Python ``minor`` on this machine (pyenv's, or on PATH), or None."""
    versions = Path(sys.base_prefix).parent
    if versions.name == "versions":
        for exe in sorted(versions.glob(f"{minor}.*/bin/python{minor}")):
            return str(exe)
    return shutil.which(f"python{minor}")


@pytest.mark.parametrize("minor", ["3.12", "3.13"])
@pytest.mark.parametrize("version", [2, 3])
def test_a_host_running_another_python_gets_it_out_of_process_bit_for_bit(built, minor, version):
    """A host process that runs Python 3.12 or 3.13 (a few lines of ctypes, no package
    installed there, env -i) loads the self-contained plant: one process holds one CPython,
    so the FMU serves the instance from its own Python in a child process, says so in its
    log, and its 201 outputs equal Plant.step's bit for bit."""
    exe = _python(minor)
    if exe is None:
        pytest.skip(f"no Python {minor} on this machine")
    fmu, vr = built["unzipped"]["plant", version]
    refs = ",".join(str(vr[f"z[{k + 1}]"]) for k in range(6))
    kept = [f"{k}={os.environ[k]}" for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if k in os.environ]
    done = subprocess.run(["env", "-i", *kept, exe, str(Path(__file__).with_name("_ctypes_host.py")), str(version),
                           str(fmu.directory), fmu.model, fmu.token, "0.001", "200", refs],
                          capture_output=True, text=True, timeout=300)
    lines = done.stdout.splitlines()
    log = [line for line in lines if line.startswith("log: ")]
    assert done.returncode == 0, (done.stderr[-2000:], log)
    assert any("runs out of process" in m and f"this process runs Python {minor}" in m for m in log), log
    rows = np.array([[float(x) for x in line.split()] for line in lines if not line.startswith("log: ")])
    lib = Plant(built["scenario"], attitude_input=True).step(201, p=np.zeros((201, 3)), attitude=np.zeros((201, 3)))
    assert np.array_equal(rows, lib.z)


def test_a_linked_fmu_made_self_contained_runs_on_another_machine(built, tmp_path):
    """self_contained_copy (what an exported SSP carries): a linked plant FMU, 230 kB, becomes
    one that carries its runtime; the same model description, and on another machine the
    library's numbers bit for bit. A file that is not one of ours is refused by name."""
    from mgrs_fmu.fmi.export.builder import self_contained_copy

    linked = build_plant_fmu(tmp_path / "linked", built["scenario"])
    copy = self_contained_copy(linked, tmp_path / "copy" / "MgrsPlant.fmu")
    assert fmu_runtime(linked)["runtime"] == "linked" and fmu_runtime(copy)["runtime"] == "self-contained"
    with zipfile.ZipFile(linked) as a, zipfile.ZipFile(copy) as b:
        assert a.read("modelDescription.xml") == b.read("modelDescription.xml")
    fmu, vr = unzip_fmu(copy, tmp_path / "u")
    fmu.outputs = [vr[f"z[{k + 1}]"] for k in range(6)]
    done = _namespace_run(built, [fmu], 300)
    assert done.returncode == 0 and done.stdout.splitlines()[-1] == "freed", done.stderr[-3000:]
    rows = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()[:-1]])
    lib = Plant(built["scenario"], attitude_input=True).step(301, p=np.zeros((301, 3)), attitude=np.zeros((301, 3)))
    assert np.array_equal(rows, lib.z)
    (tmp_path / "not.fmu").write_bytes(b"PK\x05\x06" + bytes(18))
    with pytest.raises(ValueError, match="expected an FMU built by mgrs fmu build"):
        self_contained_copy(tmp_path / "not.fmu", tmp_path / "x.fmu")
