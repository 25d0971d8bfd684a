"""numba's cache of the package's kernels lives in a folder named after the package's sources
(lammps_plugin/numba_cache.py): numba itself notices only a change of the file that defines a
kernel, and a kernel compiled with functions of other files (the compiled callback with the
hold rule) would otherwise keep their old machine code after an update."""
import os
import subprocess
import sys

from lammps_plugin import numba_cache


def test_the_hash_follows_every_source_file(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    h0 = numba_cache.source_hash(pkg)
    (pkg / "sub" / "b.py").write_text("y = 3\n")          # a dependency, not the defining file
    h1 = numba_cache.source_hash(pkg)
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "c.py").write_text("junk\n")    # caches do not count
    assert h0 != h1 == numba_cache.source_hash(pkg)


def _child(env):
    code = ("import lammps_plugin, numba, os, subprocess, sys; from numba.core import config; "
            "print(config.CACHE_DIR); sys.stdout.flush(); "
            "subprocess.run([sys.executable, '-c', 'import lammps_plugin; from numba.core import config; "
            "print(config.CACHE_DIR)'], check=True)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_the_cache_folder_is_named_after_the_sources(tmp_path):
    """In this process, in a fresh one and in that one's child: the same folder; a user's own
    NUMBA_CACHE_DIR is its parent (not nested again in the child)."""
    from numba.core import config

    want = numba_cache.cache_dir()
    assert config.CACHE_DIR == str(want) and want.name == f"numba-{numba_cache.source_hash()}"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "LAMMPS_PLUGIN_NUMBA_PARENT")}
    a, b = _child(env)
    assert a == b == str(numba_cache.PACKAGE / "__pycache__" / want.name)
    a, b = _child(dict(env, NUMBA_CACHE_DIR=str(tmp_path / "mine")))
    assert a == b == str(tmp_path / "mine" / want.name)
