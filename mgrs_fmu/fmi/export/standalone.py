"""The Python runtime a self-contained FMU carries (``mgrs fmu build``, the default).

A self-contained FMU runs on a Linux x86-64 machine with no Python and no packages: its
``resources/python/`` is a Python home with

- ``lib/libpython3.X.so.1.0``, the build's interpreter, and ``bin/python3.X``;
- ``lib/python3.X/``: the part of the standard library the kind imports (a package it
  imports whole, a single module as its file, the extension modules of ``lib-dynload``);
- ``lib/python3.X/site-packages/``: the third-party packages the kind imports, each cut to
  the subpackages it imports (``scipy/linalg`` whole, ``scipy/io`` not at all), with the
  libraries they link from their ``<name>.libs`` folders and their ``.dist-info``;
- ``lib/``: the system libraries those shared objects link beyond what every Linux has
  (:data:`SYSTEM_LIBRARIES`), e.g. libffi for ``_ctypes``, named by their soname. The
  native library loads them before the interpreter, so the loader finds them by soname.

What the kind imports is found by running it (:mod:`._discover`: instantiate, initialise,
step, save and restore state), not from a list. The runtime's modules are carried as
bytecode alone; the bundle's own code keeps its source beside bytecode compiled with
unchecked hashes, so an unzipped FMU imports without compiling whatever its files' times are.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

from .runtime import record_digest

__all__ = ["Runtime", "SYSTEM_LIBRARIES", "collect_runtime", "discover", "glibc_needed", "needed_outside",
           "compile_tree", "python_dir", "write_runtime"]

#: sonames a self-contained FMU may take from the system: glibc's own libraries, the GCC
#: runtime (libgcc_s, libstdc++) and the kernel's vDSO — what every Linux has
SYSTEM_LIBRARIES = frozenset({
    "linux-vdso.so.1", "ld-linux-x86-64.so.2", "libc.so.6", "libm.so.6", "libpthread.so.0", "libdl.so.2",
    "librt.so.1", "libutil.so.1", "libresolv.so.2", "libcrypt.so.1", "libgcc_s.so.1", "libstdc++.so.6",
})
#: files a copied package tree leaves out: tests, sources, headers, static libraries, caches
_SKIP_DIRS = frozenset({"tests", "test", "__pycache__", "idle_test", "include"})
_SKIP_SUFFIXES = (".pyi", ".pxd", ".pyx", ".h", ".hpp", ".c", ".cpp", ".a", ".pyc", ".typed", ".ini")
_GLIBC = re.compile(rb"GLIBC_(\d+)\.(\d+)(?:\.(\d+))?")


def python_dir() -> str:
    """``lib/python3.X``: where the stdlib and site-packages sit under the home."""
    return f"lib/python{sys.version_info.major}.{sys.version_info.minor}"


@dataclass
class Runtime:
    """What a self-contained FMU carries: ``files`` (path under ``resources/python`` → the
    build machine's file), ``preload`` (carried system libraries, dependencies first, paths
    under ``resources/python``), ``distributions`` (name → version and RECORD digest, for
    the in-process check of a host's packages) and ``glibc`` (the newest glibc symbol
    version the shared objects need)."""

    files: dict[str, Path] = field(default_factory=dict)
    preload: list[str] = field(default_factory=list)
    distributions: dict[str, dict[str, str]] = field(default_factory=dict)
    glibc: str = ""


def discover(resources: Path, bundle: str, fmi_version: int) -> dict:
    """Run the staged bundle in the build's Python (:mod:`._discover`); what it loaded."""
    script = Path(__file__).with_name("_discover.py")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    done = subprocess.run([sys.executable, str(script), str(resources), bundle, str(fmi_version)],
                          capture_output=True, text=True, env=env, cwd=str(resources))
    if done.returncode != 0:
        raise RuntimeError(f"running the FMU's bundle to find its imports failed:\n{done.stderr.strip()[-4000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _tree(directory: Path):
    """Files of a package tree worth carrying (see :data:`_SKIP_DIRS`)."""
    for root, dirs, names in os.walk(directory):
        dirs[:] = sorted(d for d in dirs if d not in _SKIP_DIRS)
        for name in sorted(names):
            if not name.endswith(_SKIP_SUFFIXES):
                yield Path(root) / name


def _ldd(path: Path, library_path: str = "") -> list[tuple[str, str | None]]:
    """(soname, resolved path or None) of every library ``path`` needs, as ldd resolves them.

    A library of a wheel's ``.libs`` folder names its siblings without a run path of its own:
    ldd finds them only through the extension module that loads it. One found beside ``path``
    is taken as resolved there, as it is when the extension loads it."""
    env = {**os.environ, "LD_LIBRARY_PATH": library_path} if library_path else None
    done = subprocess.run(["ldd", str(path)], capture_output=True, text=True, env=env)
    out = []
    for line in done.stdout.splitlines():
        line = line.strip()
        if "=>" in line:
            name, _, rest = line.partition("=>")
            rest = rest.strip()
            resolved = None if rest.startswith("not found") else rest.split(" (")[0].strip() or None
            if resolved is None and (path.parent / name.strip()).is_file():
                resolved = str(path.parent / name.strip())
            out.append((name.strip(), resolved))
        elif line and not line.startswith(("statically", "not a dynamic")):
            name = line.split(" (")[0].strip()
            out.append((Path(name).name, name))
    return out


def needed_outside(root: Path, library_path: str) -> dict[str, list[str]]:
    """For every shared object under ``root``: the libraries it needs that are neither inside
    ``root`` nor in :data:`SYSTEM_LIBRARIES` (or not found at all), as ldd resolves them with
    ``library_path`` as LD_LIBRARY_PATH. Empty when the tree is self-contained."""
    root = root.resolve()
    problems: dict[str, list[str]] = {}
    for path in sorted(root.rglob("*")):
        if not path.is_file() or not (path.name.endswith(".so") or ".so." in path.name):
            continue
        for soname, resolved in _ldd(path, library_path):
            inside = resolved is not None and Path(resolved).resolve().is_relative_to(root)
            if not inside and (resolved is None or soname not in SYSTEM_LIBRARIES):
                problems.setdefault(str(path.relative_to(root)), []).append(f"{soname} => {resolved or 'not found'}")
    return problems


def glibc_needed(paths) -> str:
    """The newest ``GLIBC_x.y`` symbol version named in the files ``paths`` ("" if none)."""
    newest = (0, 0, 0)
    for path in paths:
        data = Path(path).read_bytes()
        if not data.startswith(b"\x7fELF"):
            continue
        for m in _GLIBC.finditer(data):
            newest = max(newest, tuple(int(g or 0) for g in m.groups()))
    return ".".join(str(v) for v in (newest if newest[2] else newest[:2])) if newest > (0, 0, 0) else ""


def _dist_info(dist: importlib.metadata.Distribution) -> Path:
    """The ``.dist-info`` folder of an installed distribution: where its RECORD puts METADATA."""
    for file in dist.files or ():
        if file.name == "METADATA" and file.parent.name.endswith(".dist-info"):
            return Path(file.locate()).resolve().parent
    raise RuntimeError(f"distribution {dist.metadata['Name']}: expected a .dist-info folder listed in its RECORD, "
                       "got none: a self-contained FMU cannot carry its metadata")


def _site_module(add, name: str, path: Path, site: Path, pydir: str) -> str:
    """Carry the site-packages module ``name`` at ``path`` (see the module notes: a top-level
    module as its file, a module of a top package with that package's own files, a module of
    a subpackage with the subpackage whole); return its top-level package."""
    rel = path.relative_to(site)
    if len(rel.parts) == 1:  # a top-level module
        add(f"{pydir}/site-packages/{rel}", path)
    elif len(rel.parts) == 2:  # a module of the top package: its own files, no subpackage
        for f in sorted((site / rel.parts[0]).iterdir()):
            if f.is_file() and not f.name.endswith(_SKIP_SUFFIXES):
                add(f"{pydir}/site-packages/{f.relative_to(site)}", f)
    else:  # a module of a subpackage: the subpackage whole
        for f in _tree(site / rel.parts[0] / rel.parts[1]):
            add(f"{pydir}/site-packages/{f.relative_to(site)}", f)
    return rel.parts[0].split(".")[0] if len(rel.parts) == 1 else rel.parts[0]


def _carry_module(add, name: str, path: Path, sites: list[Path], pydir: str) -> str | None:
    """Carry the module ``name`` at ``path``, from the standard library or a site-packages
    folder; return its top-level package if it is a third-party one."""
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    dynload = stdlib / "lib-dynload"
    if path.is_relative_to(dynload):
        add(f"{pydir}/lib-dynload/{path.name}", path)
    elif path.is_relative_to(stdlib):
        rel = path.relative_to(stdlib)
        if "site-packages" in rel.parts:
            return None
        if len(rel.parts) > 1:  # a module of a stdlib package: the package whole
            for f in _tree(stdlib / rel.parts[0]):
                add(f"{pydir}/{f.relative_to(stdlib)}", f)
        else:
            add(f"{pydir}/{rel}", path)
    else:
        site = next((s for s in sites if path.is_relative_to(s)), None)
        if site is None:
            raise RuntimeError(f"module {name} ({path}) is neither in the standard library nor in a "
                               "site-packages directory: a self-contained FMU cannot carry it")
        return _site_module(add, name, path, site, pydir)
    return None


def _carry_distributions(runtime: Runtime, add, tops: set[str], pydir: str) -> None:
    """The ``.dist-info`` of the distributions of the packages carried, and their versions
    and RECORD digests, for version checks."""
    by_top = importlib.metadata.packages_distributions()
    for top in sorted(tops):
        for dist_name in by_top.get(top, []):
            dist = importlib.metadata.distribution(dist_name)
            base = _dist_info(dist)
            for f in _tree(base):
                add(f"{pydir}/site-packages/{base.name}/{f.relative_to(base)}", f)
            runtime.distributions[dist.metadata["Name"]] = {"version": dist.version, "record": record_digest(dist),
                                                            "top": sorted(t for t, d in by_top.items() if dist_name in d)}


def collect_runtime(found: dict, *, exclude: list[Path]) -> Runtime:
    """The files, preloads and distributions of the runtime for what :func:`discover` found;
    modules under ``exclude`` (the checkout, the staged FMU) are the bundle's, not carried."""
    sites = sorted({Path(p).resolve() for p in sys.path if p and Path(p).name in ("site-packages", "dist-packages")
                    and Path(p).is_dir()}, key=lambda p: -len(str(p)))
    exclude = [p.resolve() for p in exclude]
    pydir = python_dir()
    runtime = Runtime()
    tops: set[str] = set()

    def add(target: str, source: Path) -> None:
        runtime.files.setdefault(target, source)

    for name, file in sorted(found["modules"].items()):
        path = Path(file)
        if any(path.is_relative_to(p) for p in exclude) or name.startswith("__editable__") or name == "_distutils_hack":
            continue
        top = _carry_module(add, name, path, sites, pydir)
        if top is not None:
            tops.add(top)
    _carry_distributions(runtime, add, tops, pydir)
    # libpython, and the interpreter for a child process
    libdir = Path(sysconfig.get_config_var("LIBDIR"))
    soname = sysconfig.get_config_var("INSTSONAME")
    add(f"lib/{soname}", (libdir / soname).resolve())
    exe = Path(sys.base_prefix) / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    if exe.is_file():
        add(f"bin/{exe.name}", exe.resolve())
    _close_libraries(runtime, sites)
    runtime.glibc = glibc_needed(runtime.files.values())
    return runtime


def _close_libraries(runtime: Runtime, sites: list[Path]) -> None:
    """Add what the carried shared objects link: a ``.libs`` library of a site-packages
    folder at its place, a system library outside :data:`SYSTEM_LIBRARIES` into ``lib/``."""
    carried: dict[str, Path] = {}
    pending = [p for p in runtime.files.values() if p.name.endswith(".so") or ".so." in p.name]
    seen: set[Path] = set()
    while pending:
        path = pending.pop()
        if path in seen:
            continue
        seen.add(path)
        for soname, resolved in _ldd(path):
            if soname in SYSTEM_LIBRARIES or resolved is None and soname in SYSTEM_LIBRARIES:
                continue
            if resolved is None:
                raise RuntimeError(f"{path} needs {soname}, which is not found on this machine")
            real = Path(resolved).resolve()
            site = next((s for s in sites if real.is_relative_to(s)), None)
            if site is not None:
                target = f"{python_dir()}/site-packages/{real.relative_to(site)}"
            elif real.name.startswith("libpython"):
                continue
            else:
                target = f"lib/{soname}"
                carried[soname] = real
            if target not in runtime.files:
                runtime.files[target] = real
                pending.append(real)
    # dependencies first: a carried library is loaded after those it links
    order: list[str] = []

    def visit(soname: str, trail: tuple[str, ...] = ()) -> None:
        if soname in order or soname in trail:
            return
        for dep, _ in _ldd(carried[soname]):
            if dep in carried:
                visit(dep, trail + (soname,))
        order.append(soname)

    for soname in sorted(carried):
        visit(soname)
    runtime.preload = [f"lib/{s}" for s in order]


def write_runtime(runtime: Runtime, home: Path) -> None:
    """Copy ``runtime`` into ``home`` (``resources/python``): its Python modules as bytecode
    only (``X.pyc`` in the module's place, which Python imports without a source; a module
    whose source does not compile keeps its source), its shared objects stripped."""
    strip = shutil.which("strip")
    shared = []
    for target, source in runtime.files.items():
        dest = home / target
        dest.parent.mkdir(parents=True, exist_ok=True)
        if dest.suffix == ".py" and _bytecode(source, dest.with_suffix(".pyc")):
            continue
        shutil.copyfile(source, dest)
        if os.access(source, os.X_OK):
            dest.chmod(0o755)
        if dest.name.endswith(".so") or ".so." in dest.name:
            shared.append(str(dest))
    # The symbol tables and debug sections no loader reads (most of libpython's size): binutils'
    # strip, as distributions strip their shared libraries; the code is not changed. A file
    # that patchelf rewrote (the wheels' .libs) can come out of strip with segments the loader
    # refuses: such a file is kept as it was.
    for path in shared if strip else []:
        stripped = f"{path}.stripped"
        done = subprocess.run([strip, "--strip-unneeded", "-o", stripped, path], capture_output=True)
        if done.returncode == 0 and _loadable(Path(stripped)):
            os.replace(stripped, path)
        else:
            Path(stripped).unlink(missing_ok=True)


def _loadable(path: Path) -> bool:
    """Whether every PT_LOAD segment of the 64-bit ELF file at ``path`` has its file offset
    congruent to its address modulo its alignment (what the loader demands)."""
    import struct

    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2:
        return False
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(phnum):
        kind, _, offset, vaddr, _, filesz, _, align = struct.unpack_from("<IIQQQQQQ", data, phoff + i * phentsize)
        if kind == 1 and (align > 1 and offset % align != vaddr % align or offset + filesz > len(data)):
            return False
    return True


def _bytecode(source: Path, out: Path) -> bool:
    """Write ``source``'s bytecode to ``out``: the build's own pyc when it is current for the
    source, else compiled afresh. False when the source does not compile."""
    import py_compile

    cached = Path(importlib.util.cache_from_source(str(source)))
    try:
        pyc = cached.read_bytes()
        st = source.stat()
        current = (pyc[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(pyc[4:8], "little") == 0
                   and int.from_bytes(pyc[8:12], "little") == int(st.st_mtime) & 0xFFFFFFFF
                   and int.from_bytes(pyc[12:16], "little") == st.st_size & 0xFFFFFFFF)
    except OSError:
        current = False
    if current:
        out.write_bytes(pyc)
        return True
    try:
        py_compile.compile(str(source), cfile=str(out), dfile=source.name, doraise=True,
                           invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
    except py_compile.PyCompileError:
        return False
    return True


def compile_tree(directory: Path) -> None:
    """Unchecked-hash bytecode for every ``.py`` under ``directory`` (the FMU's bundle)."""
    import py_compile

    for cache in list(directory.rglob("__pycache__")):
        shutil.rmtree(cache)
    for path in sorted(directory.rglob("*.py")):
        out = path.parent / "__pycache__" / f"{path.stem}.{sys.implementation.cache_tag}.pyc"
        out.parent.mkdir(exist_ok=True)
        py_compile.compile(str(path), cfile=str(out), dfile=path.name, doraise=True,
                           invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
