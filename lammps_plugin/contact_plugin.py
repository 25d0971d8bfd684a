"""Build and load the project's compiled LAMMPS plugin (Marshall–Li contact styles).

The C++ sources in ``lammps_plugin/contact/`` (``pair_style marshall``,
``fix wall/marshall``) are compiled against the PyPI wheel's own headers
(``site-packages/lammps/include/lammps``) and MPICH's ``mpi.h`` (``<venv>/include``)
with ``g++ -O3 -march=native -fno-math-errno -fno-trapping-math -shared -fPIC -std=c++17
-DLAMMPS_SMALLBIG``.  The shared
object is cached under ``<venv>/share/marshall_plugin/<hash>/`` where the hash covers the
sources, the compiler command, the LAMMPS version and the CPU model, so it is rebuilt only
when one of them changes.
Building takes ~5 s once; :func:`plugin_path` returns the cached file otherwise.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SOURCE_DIR = Path(__file__).resolve().parent / "contact"
FLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math", "-shared", "-fPIC", "-std=c++17",
         "-DLAMMPS_SMALLBIG", "-DNDEBUG"]
#: the plugin's styles (what ``plugin load`` registers)
STYLES = (("pair", "marshall"), ("fix", "wall/marshall"), ("fix", "MARSHALL/HISTORY"))


class PluginBuildError(RuntimeError):
    """The plugin could not be built (no compiler, no headers, compile error): one line."""


def _sources() -> list[Path]:
    return sorted(SOURCE_DIR.glob("*.cpp")) + sorted(SOURCE_DIR.glob("*.h"))


def _include_dirs() -> list[Path]:
    import lammps

    lmp_inc = Path(lammps.__file__).resolve().parent / "include" / "lammps"
    mpi_inc = Path(sys.prefix) / "include"
    return [lmp_inc, mpi_inc]


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not cxx:
        raise PluginBuildError("no C++ compiler found (g++/c++ not on PATH, CXX not set)")
    return cxx


def _key(cxx: str, incs: list[Path]) -> str:
    import lammps

    h = hashlib.sha256()
    for src in _sources():
        h.update(src.name.encode())
        h.update(src.read_bytes())
    h.update(" ".join([cxx, *FLAGS, *map(str, incs)]).encode())
    h.update(str(getattr(lammps, "__version__", "")).encode())
    h.update(_cpu_model().encode())    # -march=native: a venv moved to another CPU rebuilds
    return h.hexdigest()[:16]


def _cpu_model() -> str:
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags", "Features")):
                return line
    except OSError:
        pass
    return platform.machine() + platform.processor()


def cache_dir() -> Path:
    return Path(sys.prefix) / "share" / "marshall_plugin"


def plugin_path(verbose: bool = False) -> Path:
    """Path of the compiled plugin, building it first if the cache has none for these sources."""
    cxx = _compiler()
    incs = _include_dirs()
    for inc, probe in ((incs[0], "pair.h"), (incs[1], "mpi.h")):
        if not (inc / probe).exists():
            raise PluginBuildError(f"header {probe} not found in {inc} (the lammps[mpi] wheel ships it)")
    out = cache_dir() / _key(cxx, incs) / "marshallplugin.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    if verbose:
        print(f"[setup] building the Marshall-Li contact plugin into {out.parent}", flush=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [cxx, *FLAGS, *[f"-I{i}" for i in incs], *map(str, sorted(SOURCE_DIR.glob("*.cpp"))), "-o", tmp]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        os.unlink(tmp)
        raise PluginBuildError(f"could not run the C++ compiler {cxx}: {exc}") from exc
    if res.returncode != 0:
        os.unlink(tmp)
        first = next((ln for ln in res.stderr.splitlines() if "error" in ln), res.stderr.strip()[:300])
        raise PluginBuildError(f"compiling the contact plugin failed: {first}")
    os.replace(tmp, out)  # atomic: parallel workers never see a half-written file
    return out


def load(lmp, path: Path | None = None) -> None:
    """``plugin load`` the contact styles into the LAMMPS instance ``lmp``.

    LAMMPS keeps one process-wide list of loaded plugins and ignores a second load of
    a style (its message: "must unload existing plugin first"), so a second instance in
    the same process would miss the styles: they are then unloaded from the list and
    loaded again for this instance (the shared object itself stays mapped).
    """
    path = Path(path) if path else plugin_path()
    lmp.command(f"plugin load {path}")
    if not all(lmp.has_style(cat, name) for cat, name in STYLES):
        for cat, name in STYLES:
            lmp.command(f"plugin unload {cat} {name}")
        lmp.command(f"plugin load {path}")
    missing = [f"{c} {n}" for c, n in STYLES if not lmp.has_style(c, n)]
    if missing:
        raise PluginBuildError(f"plugin load {path} did not register {', '.join(missing)}")
