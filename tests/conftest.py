"""Shared fixtures: Table I parameters and a helper to run decks into tmp folders."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INPUTS = ROOT / "inputs"

TABLE1 = dict(rp=10e-6, dbl=0.3e-6, rho=2500.0, E=1e10, nu=0.33, e_rest=0.7, gamma=0.010)


@pytest.fixture(scope="session")
def table1():
    return dict(TABLE1)


@pytest.fixture(scope="session")
def particle():
    """(r_pc [m], m [kg]) of a Table I particle (mass from r_p, Sec. II A)."""
    rpc = TABLE1["rp"] + TABLE1["dbl"]
    m = 4.0 / 3.0 * math.pi * TABLE1["rp"] ** 3 * TABLE1["rho"]
    return rpc, m


def kill_after_checkpoint(proc, folder: Path, past_step: int, timeout: float = 300.0) -> None:
    """SIGKILL the driver process ``proc`` once its run folder holds a checkpoint of a step
    >= ``past_step`` (as a crash would: no checkpoint of its own, no summary)."""
    import json
    import os
    import signal
    import time

    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            if json.loads((Path(folder) / "checkpoint.json").read_text())["step"] >= past_step:
                break
        except (OSError, ValueError, KeyError):    # not written yet, or being replaced
            pass
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
