"""Create ``.venv/`` in the repository root and install the project, then re-exec.

Used by ``driver/run.py`` and ``driver/test.py`` so that on a fresh machine
``python3 driver/run.py`` (the main job) and ``python3 driver/test.py`` (the
tests) need nothing else.  The install is redone only when ``pyproject.toml``
changes (a stamp file in the venv holds its hash).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"
PY = VENV / "bin" / "python"
STAMP = VENV / ".installed-pyproject-sha256"


def _hash() -> str:
    return hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()


def in_venv() -> bool:
    return Path(sys.prefix).resolve() == VENV.resolve()


def ensure_venv() -> None:
    """Create and populate the venv if missing or stale."""
    if not PY.exists():
        print(f"[setup] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    if not STAMP.exists() or STAMP.read_text().strip() != _hash():
        print("[setup] installing the project and its dependencies into .venv (first run only)", flush=True)
        subprocess.check_call([str(PY), "-m", "pip", "install", "--upgrade", "--quiet", "pip"])
        subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[test]"])
        STAMP.write_text(_hash())


def reexec_in_venv() -> None:
    """Ensure the venv, then replace this process by the same script under its python."""
    if in_venv() and STAMP.exists() and STAMP.read_text().strip() == _hash():
        return
    ready = PY.exists() and STAMP.exists() and STAMP.read_text().strip() == _hash()
    if not ready:
        sys.path.insert(0, str(ROOT))
        from lammps_plugin.parallel import launched_rank, launched_size   # standard library only

        if launched_size() > 1:    # P processes would build one venv at once
            if launched_rank() == 0:
                print(f"error: .venv is not set up (or pyproject.toml changed) and this is an MPI launch of "
                      f"{launched_size()} ranks; set it up once in one process: python3 driver/run.py "
                      "--plugin-path", file=sys.stderr)
            sys.exit(2)
    ensure_venv()
    os.execv(str(PY), [str(PY), *sys.argv])
