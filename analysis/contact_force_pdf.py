#!/usr/bin/env python3
"""Command line of :mod:`lammps_plugin.postprocess.contact_force_pdf` (its docstring says what it does).

    python analysis/contact_force_pdf.py RUN_FOLDER... [--help]
"""
import sys

from lammps_plugin.postprocess.contact_force_pdf import main

if __name__ == "__main__":
    sys.exit(main())
