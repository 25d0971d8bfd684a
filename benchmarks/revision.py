"""Another revision's package beside this one, for benchmarks that time both side by side."""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def import_revision(rev: str, where: Path, *modules: str):
    """REV's lammps_plugin package, extracted by ``git archive`` into ``where`` as ``lp_rev``;
    returns its ``modules`` (dotted names inside the package), imported.  ValueError (one line)
    if REV is not a revision of this repository."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "lammps_plugin"], capture_output=True)
    if tar.returncode != 0:
        raise ValueError(f"--against: {rev!r} is not a revision of {ROOT} ({tar.stderr.decode().strip()})")
    subprocess.run(["tar", "-x", "-C", str(where)], input=tar.stdout, check=True)
    shutil.move(str(where / "lammps_plugin"), str(where / "lp_rev"))
    sys.path.insert(0, str(where))
    return tuple(importlib.import_module(f"lp_rev.{m}") for m in modules)
