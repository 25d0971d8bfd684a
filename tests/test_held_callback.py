"""The compiled fix-external callback (lammps_plugin/held_callback.py): it holds the forces
without entering Python, and the run is the one the Python callback gives, to the bit."""
import numpy as np
import pytest

from conftest import INPUTS
from lammps_plugin import coupling
from lammps_plugin.runner import run_deck

STEPS = 4000
DECK = {"kappa_p": 1.0, "sigma1": 5e-5, "sigma2": 5e-5, "d0": 21e-6, "tmax": STEPS * 2.5e-9,
        "bem_every": 1, "bem_adapt": 1e-3}


def _run(tmp_path, monkeypatch, compiled, deck="two_spheres.lmp", over=DECK):
    calls = []
    raw = coupling.Coupling.raw_callback

    def counted(self, *args):
        calls.append(args[1])
        return raw(self, *args)

    monkeypatch.setattr(coupling.Coupling, "raw_callback", counted)
    monkeypatch.setattr(coupling.Coupling, "compiled_hold", compiled)
    res = run_deck(INPUTS / deck, over, tmp_path, progress=False)
    log = (tmp_path / "log.lammps").read_text().splitlines()
    rows = [ln for ln in log if len(ln.split()) == 7 and ln.split()[0].isdigit()]
    return res.summary, rows, len(calls)


def test_compiled_hold_is_the_python_hold(tmp_path, monkeypatch):
    """Two like charges released at rest, callback every step, re-solve at m >= 1e-3: with the
    compiled callback only the solves (and the first call) reach Python; the thermo rows,
    the counts of solves and holds equal those of the all-Python callback exactly."""
    fast, rows_fast, py_fast = _run(tmp_path / "compiled", monkeypatch, True)
    slow, rows_slow, py_slow = _run(tmp_path / "python", monkeypatch, False)
    assert py_slow == STEPS + 1                         # every callback in Python
    assert py_fast == fast["n_bem_updates"] < STEPS / 10
    for k in ("n_bem_updates", "n_bem_skipped"):
        assert fast[k] == slow[k]
    assert fast["n_bem_updates"] + fast["n_bem_skipped"] == STEPS + 1
    assert rows_fast == rows_slow and len(rows_fast) >= 2


def test_compiled_hold_with_a_wall_is_the_python_hold(tmp_path, monkeypatch):
    """The 50-particle agglomerate falling onto a grounded wall (Coulomb mode with images,
    callback every step, bem_adapt 1e-3): the wall's term of the rule is the same compiled
    and in Python -- same solves, same thermo rows."""
    over = {"charged": 1, "kappa_p": 1.0, "wall_kappa": "inf", "gap0": 2e-7, "tmax": STEPS * 2.5e-9,
            "bem_every": 1, "bem_adapt": 1e-3, "thermo_every": 500, "settle_window": 0}
    from lammps_plugin.postprocess.impact_stats import thermo

    fast, _, py_fast = _run(tmp_path / "compiled", monkeypatch, True, "impact.lmp", over)
    slow, _, _ = _run(tmp_path / "python", monkeypatch, False, "impact.lmp", over)
    assert py_fast == fast["n_bem_updates"] < STEPS / 4
    assert fast["n_bem_updates"] == slow["n_bem_updates"] > 10        # the approach re-solves
    a, b = thermo(tmp_path / "compiled"), thermo(tmp_path / "python")
    assert list(a) == list(b) and len(next(iter(a.values()))) >= 5
    for k in a:
        assert np.array_equal(a[k], b[k]), k
