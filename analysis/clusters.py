#!/usr/bin/env python3
"""Command line of :mod:`lammps_plugin.postprocess.clusters` (its docstring says what it computes).

    python analysis/clusters.py RUN_FOLDER... [--help]
"""
import sys

from lammps_plugin.postprocess.clusters import main

if __name__ == "__main__":
    sys.exit(main())
