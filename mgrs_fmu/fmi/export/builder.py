"""One builder for every FMU kind and both FMI versions (``mgrs fmu build``).

An FMU written here holds:

- ``modelDescription.xml``, written from the slave's declaration (:mod:`.description`);
- ``binaries/<platform>/<model>.so``, the native library (:mod:`.c_library`), the same for
  every kind: it loads the Python recorded in ``resources/mgrs_python.txt`` when the host
  has none, so a host needs no environment set (see ``native/mgrs_fmi.c``);
- ``resources/<bundle>/``: the slave runtime, the kind's slave module and copies of the
  modules of ``models`` and ``estimators`` it imports (found from the import statements of
  its slave module and theirs), under a package name unique to their content
  (``mgrs_<kind>_<hash>``; the copies' imports of ``models``/``estimators`` point into it),
  so two FMUs in one process, or a host that imported its own ``models``, cannot swap code;
  ``fmu.json`` beside them holds the kind, the build's settings, the token and the
  site-packages a linked FMU imports third-party packages from (the distributions a
  self-contained one carries);
- the kind's data files in ``resources/`` (the scenario, the controller).

A *self-contained* FMU (``self_contained=True``, what ``mgrs fmu build`` writes) also holds
``resources/python/``: the Python runtime and the packages the kind imports
(:mod:`.standalone`), so it runs on a Linux x86-64 machine with no Python installed. A
*linked* FMU (the default here, the project's own co-simulations) needs the Python it was
built with, at the same path, with the project's third-party packages in the recorded
site-packages (``MGRS_FMU_LIBPYTHON``/``MGRS_FMU_PYTHONHOME`` point it at another copy).
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import json
import platform
import re
import shutil
import site
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from models.plant import Plant, readout_delay, sensor_direction
from models.scenario import Scenario, scenario_from_dict
from models.scenario_toml import load_scenario, scenario_to_toml

from ...io.atomic import atomic_path
from . import c_library, standalone
from .description import model_description
from .slaves import SLAVES

__all__ = ["build_controller_fmu", "build_estimator_fmu", "build_fmu", "build_passthrough_fmu", "build_plant_fmu",
           "build_spacecraft_fmu", "fmu_runtime", "python_record", "self_contained_copy", "CONTROLLER_MODEL", "ESTIMATOR_MODEL", "FMI_VERSIONS", "KINDS",
           "PLANT_MODEL", "SPACECRAFT_MODEL"]

PLANT_MODEL, ESTIMATOR_MODEL, CONTROLLER_MODEL, SPACECRAFT_MODEL = (SLAVES[k][2] for k in
                                                                    ("plant", "estimator", "controller", "spacecraft"))
KINDS = tuple(SLAVES)
FMI_VERSIONS = (2, 3)
_ROOT = Path(__file__).resolve().parents[3]
_EXPORT = Path(__file__).resolve().parent
_VERSION = "0.1.0"
#: the project's packages a bundle carries the modules of (those its kind imports)
_CORE_PACKAGES = ("models", "estimators")
# lines importing the project's core packages, pointed into the bundle
_CORE_IMPORT = re.compile(r"^(\s*)(from|import) (models|estimators)\b", re.M)
#: the runtime found for a bundle in this process (a bundle's name carries its content's hash)
_RUNTIMES: dict[str, standalone.Runtime] = {}


def _imported_modules(text: str, package: str | None) -> set[str]:
    """The modules of the core packages (``"models.plant"``, …) that the Python source
    ``text`` imports anywhere in it (function bodies too); ``package``: the core package the
    source belongs to (for its relative imports), or None."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] in _CORE_PACKAGES)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if package is None or node.level > 1:
                    continue  # the bundle's own modules, or above the core package
                base = package
            else:
                base = node.module.split(".")[0] if node.module else ""
                if base not in _CORE_PACKAGES:
                    continue
            module = f"{base}.{node.module}" if node.level and node.module else (node.module or base)
            if module == base:  # from models import plant: the names are submodules
                found.update(f"{base}.{a.name}" for a in node.names)
            else:
                found.add(module)
    return found


def _core_modules(kind: str) -> list[str]:
    """The modules of ``models`` and ``estimators`` the FMU of ``kind`` imports: those its
    slave module imports, and theirs in turn (an import inside a function counts)."""
    slave = (_EXPORT / "slaves" / f"{SLAVES[kind][0]}.py").read_text()
    todo, seen = sorted(_imported_modules(slave, None)), set()
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        package, _, name = module.partition(".")
        path = _ROOT / package / f"{name}.py"
        if not name or not path.is_file():
            raise RuntimeError(f"the {kind} FMU imports {module}, which is no module of {package}/: the bundle's "
                               f"{package} package is its modules alone (import names from their module)")
        seen.add(module)
        todo.extend(sorted(_imported_modules(path.read_text(), package) - seen))
    return sorted(seen)


def _bundle_files(kind: str) -> dict[str, str]:
    """Bundle-relative path → text of every module the FMU of ``kind`` carries: the slave
    runtime, the kind's slave module and the modules of ``models`` and ``estimators`` it
    imports (:func:`_core_modules`)."""
    files = {"__init__.py": (_EXPORT / "_entry.py").read_text(),
             "slave.py": (_EXPORT / "slave.py").read_text(),
             "runtime.py": (_EXPORT / "runtime.py").read_text(),
             "child.py": (_EXPORT / "child.py").read_text(),
             "slaves/__init__.py": (_EXPORT / "slaves" / "__init__.py").read_text(),
             f"slaves/{SLAVES[kind][0]}.py": (_EXPORT / "slaves" / f"{SLAVES[kind][0]}.py").read_text()}
    for module in _core_modules(kind):
        package, _, name = module.partition(".")
        files[f"{package}/{name}.py"] = (_ROOT / package / f"{name}.py").read_text()
        # A package __init__ that imports its submodules would make each FMU import what only
        # others need: the bundle's imports them by name.
        files[f"{package}/__init__.py"] = f'"""The project\'s ``{package}``, its submodules imported by name."""\n'
    return files


def python_record() -> dict[str, str]:
    """What the native library needs to start this Python: its libpython, home, executable,
    version (written to ``resources/mgrs_python.txt``)."""
    libdir, name = sysconfig.get_config_var("LIBDIR") or "", sysconfig.get_config_var("LDLIBRARY") or ""
    libpython = Path(libdir) / name
    if not (name.endswith(".so") or ".so." in name) or not libpython.is_file():
        instsoname = sysconfig.get_config_var("INSTSONAME") or ""
        libpython = Path(libdir) / instsoname if instsoname else libpython
    return {"libpython": str(libpython), "home": sys.base_prefix, "executable": sys.executable,
            "version": platform.python_version()}


def _site_paths() -> list[str]:
    paths = list(site.getsitepackages())
    if site.ENABLE_USER_SITE and Path(site.getusersitepackages()).is_dir():
        paths.append(site.getusersitepackages())
    return [p for p in dict.fromkeys(paths) if Path(p).is_dir()]


def build_fmu(kind: str, output: str | Path, config: dict[str, Any], *, resources: dict[str, str] | None = None,
              fmi_version: int = 2, step: float | None = None, self_contained: bool = False) -> Path:
    """Build the FMU of ``kind`` (plant, estimator, controller, spacecraft) into ``output``
    (a directory, or a path ending in ``.fmu``).

    ``config``: the slave's settings (JSON data: start values, layout…); ``resources``: data
    files (name → text) the slave reads from its resource directory; ``step``: the default
    experiment's step [s]; ``self_contained``: carry the Python runtime and the packages the
    kind imports (:mod:`.standalone`), so the FMU runs where no Python is installed; False (a
    *linked* FMU) uses this machine's Python and site-packages. Returns the FMU's path. The
    archive is written to a hidden file beside it and renamed into place, so a failed build
    leaves no half-written FMU.
    """
    if kind not in SLAVES:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    module_name, class_name, model = SLAVES[kind]
    output = Path(output)
    dest = output if output.suffix == ".fmu" else output / f"{model}.fmu"
    resources = dict(resources or {})
    files = _bundle_files(kind)
    config = json.loads(json.dumps(config))  # JSON data only, as the FMU will read it
    digest_source = hashlib.sha256()
    for name in sorted(files):
        digest_source.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest_source.update(json.dumps([kind, config, sorted(resources.items())], sort_keys=True).encode())
    digest = digest_source.hexdigest()[:12]
    bundle = f"mgrs_{kind}_{digest}"
    token = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"mgrs-fmu:{bundle}")) + "}"
    spec = {"kind": module_name, "class": class_name, "model": model, "token": token, "digest": digest,
            "config": config, "site": _site_paths(), "runtime": "linked"}
    library = c_library.library(fmi_version)

    with tempfile.TemporaryDirectory(prefix="mgrs_fmu_") as tmp:
        staging = Path(tmp) / "fmu"
        res = staging / "resources"
        (res / bundle).mkdir(parents=True)
        for name, text in resources.items():
            (res / name).write_text(text)
        cls = getattr(importlib.import_module(f"{__package__}.slaves.{module_name}"), class_name)
        slave = cls(json.loads(json.dumps(config)), res)  # the declaration the FMU will make
        xml = model_description(slave, fmi_version=fmi_version, model_name=model, token=token, version=_VERSION,
                                step=step)
        (staging / "modelDescription.xml").write_bytes(xml if isinstance(xml, bytes) else xml.encode())
        binaries = staging / "binaries" / c_library.binary_dir(fmi_version)
        binaries.mkdir(parents=True)
        shutil.copyfile(library, binaries / f"{model}.so")
        for name, text in sorted(files.items()):
            (res / bundle / name).parent.mkdir(parents=True, exist_ok=True)
            (res / bundle / name).write_text(_CORE_IMPORT.sub(rf"\1\2 {bundle}.\3", text))
        (res / bundle / "fmu.json").write_text(json.dumps(spec, indent=1, sort_keys=True))
        if self_contained:
            record = _carry_runtime(staging, bundle, spec, fmi_version)
        else:
            record = {**python_record(), "runtime": "linked"}
        _finish(staging, record, bundle, dest)
    return dest


def _carry_runtime(staging: Path, bundle: str, spec: dict[str, Any], fmi_version: int) -> dict[str, str]:
    """Put the runtime the bundle imports into the staged FMU (``resources/python``), its
    bundle compiled and its ``fmu.json`` saying so; the record for ``mgrs_python.txt``."""
    res = staging / "resources"
    runtime = _RUNTIMES.get(bundle)  # the same bundle imports the same in both versions
    if runtime is None:
        runtime = _RUNTIMES[bundle] = standalone.collect_runtime(
            standalone.discover(res, bundle, fmi_version),
            exclude=[_ROOT / "models", _ROOT / "estimators", _ROOT / "mgrs_fmu", staging])
    standalone.write_runtime(runtime, res / "python")
    spec.update(site=[], runtime="self-contained", distributions=runtime.distributions, python=standalone.python_dir())
    (res / bundle / "fmu.json").write_text(json.dumps(spec, indent=1, sort_keys=True))
    standalone.compile_tree(res / bundle)
    soname = sysconfig.get_config_var("INSTSONAME")
    return {"runtime": "self-contained", "libpython": f"python/lib/{soname}", "home": "python",
            "executable": f"python/bin/python{sys.version_info.major}.{sys.version_info.minor}",
            "version": platform.python_version(), "preload": ":".join(f"python/{p}" for p in runtime.preload),
            "glibc": runtime.glibc}


def self_contained_copy(path: str | Path, output: str | Path) -> Path:
    """A self-contained copy, at ``output``, of the linked FMU at ``path`` (one this exporter
    built with this Python version): the same model description, binary, bundle and
    resources, with the runtime its bundle imports (what ``mgrs cosim --export-ssp`` puts
    in an SSP that is to travel). An FMU that is self-contained already is copied as it is.
    Returns ``output``; a ValueError names an FMU that is not one of ours."""
    path, output = Path(path), Path(output)
    try:
        with zipfile.ZipFile(path) as fmu:
            text = fmu.read("resources/mgrs_python.txt").decode()
            xml = fmu.read("modelDescription.xml")
    except (OSError, KeyError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path}: expected an FMU built by mgrs fmu build ({error})") from None
    record = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
    output.parent.mkdir(parents=True, exist_ok=True)
    if record.get("runtime") == "self-contained":
        if output.resolve() != path.resolve():
            shutil.copyfile(path, output)
        return output
    built_for = ".".join(record.get("version", "").split(".")[:2])
    if built_for != f"{sys.version_info.major}.{sys.version_info.minor}":
        raise ValueError(f"{path}: built for Python {built_for or '?'}; its self-contained copy is made by that "
                         f"Python's mgrs (this is {platform.python_version()})")
    fmi_version = 3 if b'fmiVersion="3' in xml else 2
    with tempfile.TemporaryDirectory(prefix="mgrs_fmu_") as tmp:
        staging = Path(tmp) / "fmu"
        with zipfile.ZipFile(path) as fmu:
            fmu.extractall(staging)
        for binary in (staging / "binaries").rglob("*.so"):
            binary.chmod(0o755)
        bundle = record["bundle"]
        spec = json.loads((staging / "resources" / bundle / "fmu.json").read_text())
        _finish(staging, _carry_runtime(staging, bundle, spec, fmi_version), bundle, output)
    return output


def _finish(staging: Path, record: dict[str, str], bundle: str, dest: Path) -> None:
    """Write the staged FMU's ``mgrs_python.txt`` from ``record`` and zip it to ``dest``,
    atomically (:func:`mgrs_fmu.io.atomic.atomic_path`): a failed build leaves no half-written FMU."""
    (staging / "resources" / "mgrs_python.txt").write_text(
        "".join(f"{k}={v}\n" for k, v in {**record, "bundle": bundle}.items()))
    dest.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest) as part:
        _zip_tree(staging, part)


def fmu_runtime(path: str | Path) -> dict[str, str]:
    """What the FMU at ``path`` runs on (its ``resources/mgrs_python.txt``): ``runtime``
    (self-contained or linked), ``python`` (its version), ``glibc`` (the oldest glibc a
    self-contained FMU runs with) or ``python_home`` (the Python a linked FMU needs)."""
    with zipfile.ZipFile(path) as fmu:
        text = fmu.read("resources/mgrs_python.txt").decode()
    record = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
    info = {"runtime": record.get("runtime", "linked"), "python": record.get("version", "")}
    if info["runtime"] == "self-contained":
        info["glibc"] = record.get("glibc", "")
    else:
        info["python_home"] = record.get("home", "")
    return info


def _zip_tree(root: Path, archive: Path) -> None:
    """Zip the files under ``root`` (sorted, executables keeping their mode) into ``archive``."""
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as fmu:
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            name = path.relative_to(root).as_posix()
            if "__pycache__/" in name and not name.endswith(f".{sys.implementation.cache_tag}.pyc"):
                continue
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if path.stat().st_mode & 0o111 else 0o644) << 16
            with path.open("rb") as f:
                fmu.writestr(info, f.read())


def _block_samples(block_samples: int) -> int:
    """``block_samples`` as an int >= 1 (ValueError naming it otherwise)."""
    if isinstance(block_samples, bool) or not isinstance(block_samples, int) or block_samples < 1:
        raise ValueError(f"block_samples: expected an integer >= 1 (samples per communication step), "
                         f"got {block_samples!r}")
    return block_samples


def _scenario(scenario: str | Path | Scenario | None) -> Scenario:
    if scenario is None:
        paper = _ROOT / "scenarios" / "paper.toml"
        return load_scenario(paper) if paper.is_file() else scenario_from_dict({})
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def build_plant_fmu(output: str | Path, scenario: str | Path | Scenario | None = None, *,
                    fmi_version: int = 2, block_samples: int = 1, self_contained: bool = False) -> Path:
    """Build ``MgrsPlant.fmu`` (:mod:`.slaves.plant_slave`) into ``output``.

    ``scenario``: a TOML path or :class:`~models.scenario.Scenario` (default: the paper's
    configuration, ``scenarios/paper.toml`` when present); ``block_samples`` [1]: samples
    per communication step (1: one sample a step; N > 1: block mode, N samples a step
    handed over as block variables). Returns the FMU's path.
    """
    block = _block_samples(block_samples)
    scenario = _scenario(scenario)
    plant = Plant(scenario)  # validates the scenario and gives K
    start = {"spin_frequency": scenario.spin.frequency, "shape_seed": scenario.testmass.shape_seed,
             "noise_asd": scenario.sensors.noise_asd, "seed": scenario.simulation.seed,
             "sample_rate": scenario.sensors.sample_rate}
    config = {"start": start, "n_sensors": plant.n_sensors, **({"block_samples": block} if block > 1 else {})}
    return build_fmu("plant", output, config, resources={"scenario.toml": scenario_to_toml(scenario)},
                     fmi_version=fmi_version, step=block / scenario.sensors.sample_rate, self_contained=self_contained)


def build_estimator_fmu(output: str | Path, scenario: str | Path | Scenario | None = None, *,
                        method: str = "kf", output_rate: float = 10.0, block_duration: float = 1.0,
                        attenuation: float = 100.0, dropouts: str = "", fmi_version: int = 2,
                        block_samples: int = 1, self_contained: bool = False, attitude: str = "off") -> Path:
    """Build ``MgrsEstimator.fmu`` (:mod:`.slaves.estimator_slave`) into ``output``.

    The sensor layout (K, directions) and the start values of ``sample_rate`` and ``delay``
    (the anti-alias group delay) come from ``scenario`` (default: the paper's); ``method``
    (``ls`` or ``kf``), ``output_rate``, ``block_duration`` (the Kalman block or the LS
    batch), ``attenuation`` (the Kalman output filter), ``dropouts`` ("start:length,…" in
    seconds: estimates not published then) and ``attitude`` (the attitude stage: off, on
    or auto) are start values of its parameters;
    ``block_samples`` [1]: samples per communication step (N > 1: a block input, as
    :func:`build_plant_fmu`).
    """
    from estimators.dropouts import DropoutSchedule
    from estimators.choices import ATTITUDE_MODES, METHODS

    block = _block_samples(block_samples)
    if method not in METHODS:
        raise ValueError(f"method: expected {' or '.join(map(repr, METHODS))}, got {method!r}")
    if attitude not in ATTITUDE_MODES:
        raise ValueError(f"attitude: expected {', '.join(map(repr, ATTITUDE_MODES))}, got {attitude!r}")
    DropoutSchedule.parse(str(dropouts))  # refused here rather than at the FMU's initialisation
    scenario = _scenario(scenario)
    start = {"method": method, "sample_rate": scenario.sensors.sample_rate, "output_rate": float(output_rate),
             "delay": readout_delay(scenario), "block_duration": float(block_duration),
             "attenuation": float(attenuation), "dropouts": str(dropouts), "attitude": str(attitude)}
    directions = [[float(c) for c in row] for row in sensor_direction(scenario)]
    config = {"start": start, "directions": directions, **({"block_samples": block} if block > 1 else {})}
    return build_fmu("estimator", output, config, fmi_version=fmi_version,
                     step=block / scenario.sensors.sample_rate, self_contained=self_contained)


def build_controller_fmu(output: str | Path, controller, *, inputs: list[tuple[str, str]] | None = None,
                         outputs: list[tuple[str, str]] | None = None, hold_without_new_input: bool = False,
                         fmi_version: int = 2, self_contained: bool = False) -> Path:
    """Build ``MgrsController.fmu`` (:mod:`.slaves.controller_slave`) around a
    :class:`models.controller.DiscreteController` (or a JSON file of one, or a discrete
    python-control ``StateSpace``).

    Default variables: inputs ``p_hat.x/y/z`` [m], outputs ``thrust.x/y/z`` [N];
    ``hold_without_new_input`` is the start value of that parameter.
    """
    from models.controller import DiscreteController

    if isinstance(controller, (str, Path)):
        controller = DiscreteController.load(controller)
    elif not isinstance(controller, DiscreteController):
        controller = DiscreteController.from_statespace(controller)
    inputs = [list(x) for x in (inputs or [(f"p_hat.{a}", "m") for a in "xyz"])]
    outputs = [list(x) for x in (outputs or [(f"thrust.{a}", "N") for a in "xyz"])]
    if len(inputs) != controller.n_inputs or len(outputs) != controller.n_outputs:
        raise ValueError(f"controller: expected {len(inputs)} inputs and {len(outputs)} outputs, "
                         f"got {controller.n_inputs} and {controller.n_outputs}")
    config = {"inputs": inputs, "outputs": outputs, "period": controller.dt, "hold": bool(hold_without_new_input)}
    return build_fmu("controller", output, config, resources={"controller.json": controller.to_json()},
                     fmi_version=fmi_version, step=controller.dt, self_contained=self_contained)


def build_spacecraft_fmu(output: str | Path, parameters=None, *, sample_rate: float = 1000.0, seed: int = 0,
                         fmi_version: int = 2, block_samples: int = 1, self_contained: bool = False) -> Path:
    """Build ``MgrsSpacecraft.fmu`` (:mod:`.slaves.spacecraft_slave`) into ``output``; start values
    from ``parameters`` (a ``SpacecraftParameters``), ``sample_rate`` [Hz] and ``seed``;
    ``block_samples`` [1]: samples per communication step (N > 1: block outputs, as
    :func:`build_plant_fmu`)."""
    from models.spacecraft import SpacecraftParameters

    block = _block_samples(block_samples)
    prm = parameters or SpacecraftParameters()
    if not (sample_rate > 0):
        raise ValueError(f"sample_rate: expected > 0 Hz, got {sample_rate!r}")
    start = {**asdict(prm), "srp_direction": [float(v) for v in prm.srp_direction], "seed": int(seed),
             "sample_rate": float(sample_rate)}
    config = {"start": start, **({"block_samples": block} if block > 1 else {})}
    return build_fmu("spacecraft", output, config, fmi_version=fmi_version, step=block / sample_rate,
                     self_contained=self_contained)


def build_passthrough_fmu(output: str | Path, *, period: float = 1e-3, width: int = 1, fmi_version: int = 2,
                          self_contained: bool = False) -> Path:
    """Build ``MgrsPassThrough.fmu`` (:mod:`.slaves.passthrough_slave`) into ``output``: a
    step of ``period`` [s] copies the ``width`` inputs ``u[i]`` to the outputs ``y[i]``."""
    if not (isinstance(period, (int, float)) and period > 0):
        raise ValueError(f"period: expected a number > 0 s, got {period!r}")
    if isinstance(width, bool) or not isinstance(width, int) or width < 1:
        raise ValueError(f"width: expected an integer >= 1, got {width!r}")
    return build_fmu("passthrough", output, {"period": float(period), "width": width}, fmi_version=fmi_version,
                     step=float(period), self_contained=self_contained)
