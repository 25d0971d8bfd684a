#!/usr/bin/env python3
"""Run the test suite: ``python driver/test.py [pytest args]`` (creates .venv on first use)."""
from __future__ import annotations

import os
import sys

import _bootstrap  # noqa: E402

_bootstrap.reexec_in_venv()

if __name__ == "__main__":
    os.chdir(_bootstrap.ROOT)
    import pytest

    sys.exit(pytest.main(["-q", *sys.argv[1:]] if len(sys.argv) > 1 else ["-q", "tests"]))
