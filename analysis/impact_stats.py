#!/usr/bin/env python3
"""Command line of :mod:`lammps_plugin.postprocess.impact_stats` (its docstring says what it computes).

    python analysis/impact_stats.py RUN_FOLDER... [--help]
"""
import sys

from lammps_plugin.postprocess.impact_stats import main

if __name__ == "__main__":
    sys.exit(main())
