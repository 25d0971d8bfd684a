#!/usr/bin/env python3
"""Run the test suite: ``python driver/test.py [pytest args]`` (creates .venv on first use; with
no arguments the whole suite, one pytest-xdist worker per core up to 4)."""
from __future__ import annotations

import os
import sys

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

if __name__ == "__main__":
    os.chdir(_bootstrap.ROOT)
    import pytest

    # the whole suite on every core (up to 4; pytest-xdist), whole test files per worker so that
    # each module's fixtures (short real runs) are made once
    workers = min(4, os.cpu_count() or 1)
    default = ["-q", "tests"] + (["-n", str(workers), "--dist", "loadfile"] if workers > 1 else [])
    sys.exit(pytest.main(["-q", *sys.argv[1:]] if len(sys.argv) > 1 else default))
