"""A slow chunk runs in pieces of ~PIECE_SECONDS (lammps_plugin.runner._chunked_run), so that a run
answers Ctrl-C, shows progress and checkpoints within it: the pieces change nothing in the
trajectory, and a long run checkpoints by wall time (CHECKPOINT_SECONDS) however long its chunks."""
import json
import re

import numpy as np

from lammps_plugin import runner
from lammps_plugin.runner import INPUTS_DIR, run_deck
from test_restart import final_frame

# a charged impact through contact (Coulomb mode, the adaptive rule's compiled held callback): the
# callback's schedule, the held forces, the contacts' history and fix halt all cross the pieces
IMPACT = {"tmax": 2e-5, "vim": 0.25, "gap0": 1e-7, "charged": 1, "kappa_p": 1, "bem_every": 20,
          "bem_adapt": 3e-3, "dump_every": 8000, "settle_window": 0}


def test_pieces_change_nothing(tmp_path, monkeypatch):
    """The 8,000 steps as one `run` command, and as ~50 pieces of varying lengths (not multiples
    of the callback interval): the same positions and velocities to the bit, the same solves."""
    monkeypatch.setattr(runner, "FIRST_PIECE", 10**9)
    monkeypatch.setattr(runner, "PIECE_SECONDS", 1e9)
    whole = run_deck(INPUTS_DIR / "impact.lmp", IMPACT, tmp_path / "whole", progress=False, chunks=1)
    monkeypatch.setattr(runner, "FIRST_PIECE", 37)
    monkeypatch.setattr(runner, "PIECE_SECONDS", 2e-3)
    cut = run_deck(INPUTS_DIR / "impact.lmp", IMPACT, tmp_path / "cut", progress=False, chunks=1)
    runs = (tmp_path / "cut" / "log.lammps").read_text().count("Loop time")
    assert runs >= 10 and (tmp_path / "whole" / "log.lammps").read_text().count("Loop time") == 1
    step_a, a, _ = final_frame(tmp_path / "whole")
    step_b, b, _ = final_frame(tmp_path / "cut")
    assert step_a == step_b == 8000
    assert whole.summary["n_bem_updates"] > 1                 # solves on the way: the impact
    np.testing.assert_array_equal(a, b)
    for key in ("n_bem_updates", "n_bem_skipped", "u_inter_last_J"):
        assert whole.summary[key] == cut.summary[key], key


def test_a_long_run_checkpoints_by_wall_time(tmp_path, monkeypatch):
    """One chunk, checkpoints every 1,000 chunks (never by count), CHECKPOINT_SECONDS 0: a
    checkpoint is written between the pieces all the same (the log's write_restart commands),
    the last at the end; checkpoints off (checkpoint_every 0): none, and the same end state."""
    monkeypatch.setattr(runner, "FIRST_PIECE", 500)
    monkeypatch.setattr(runner, "PIECE_SECONDS", 2e-3)
    monkeypatch.setattr(runner, "CHECKPOINT_SECONDS", 0.0)
    v = dict(IMPACT, tmax=5e-6)
    out = tmp_path / "run"
    run_deck(INPUTS_DIR / "impact.lmp", v, out, progress=False, chunks=1, checkpoint_every=1000)
    ck = json.loads((out / "checkpoint.json").read_text())
    assert ck["step"] == 2000 and (out / ck["restart"]).exists()
    steps = [int(w.split(".")[1]) for w in re.findall(r"^write_restart (checkpoint\.\d+\.restart)",
                                                         (out / "log.lammps").read_text(), re.M)]
    assert len(steps) >= 4 and steps == sorted(steps) and steps[0] == 500 and steps[-1] == 2000
    assert list((out).glob("checkpoint.*.restart")) == [out / ck["restart"]]     # the older ones gone
    run_deck(INPUTS_DIR / "impact.lmp", v, tmp_path / "off", progress=False, chunks=1, checkpoint_every=0)
    assert not list((tmp_path / "off").glob("checkpoint*"))
    # a checkpoint (write_restart re-initializes LAMMPS) leaves the trajectory as it is: which
    # steps get one depends on the wall clock, the run must not
    np.testing.assert_array_equal(final_frame(out)[1], final_frame(tmp_path / "off")[1])
