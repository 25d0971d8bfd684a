#!/usr/bin/env python3
"""Command line of :mod:`lammps_plugin.postprocess.snapshots` (its docstring says what it does).

    python analysis/snapshots.py RUN_FOLDER... [--help]
"""
import sys

from lammps_plugin.postprocess.snapshots import main

if __name__ == "__main__":
    sys.exit(main())
