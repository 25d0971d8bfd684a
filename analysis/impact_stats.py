#!/usr/bin/env python3
"""Command line of :mod:`lammps_plugin.postprocess.impact_stats` (its docstring says what it computes).

    python3 analysis/impact_stats.py RUN_FOLDER... [--help]

Like driver/run.py it runs with any python3: on first use it creates .venv/ in the repository
root, installs there and re-executes itself under it (driver/_bootstrap.py).  A mistake ends in
one `error:` line and exit status 2; `--debug` shows the traceback.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "driver"))
import _bootstrap  # noqa: E402

sys.path.pop(0)
_bootstrap.reexec_in_venv()

from lammps_plugin.postprocess.impact_stats import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
