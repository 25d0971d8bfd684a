"""A run killed part way resumes from its checkpoint and ends where an uninterrupted run ends.

The kill happens during the free flight of a charged agglomerate (Coulomb mode), where the
dynamics is smooth; after the impact the dynamics is chaotic and no restart can reproduce
an uninterrupted run to 1e-6 (see the second test for the measurement and the reason)."""
import subprocess
import sys

import numpy as np

from conftest import ROOT, kill_after_checkpoint

ARGS = ["-var", "tmax", "4e-4", "-var", "vim", "0.25", "-var", "gap0", "2e-4", "-var", "charged", "1",
        "-var", "kappa_p", "1", "-var", "dump_every", "8000", "-var", "settle_window", "0", "--no-progress"]


def final_frame(run):
    text = (run / "atoms.dump").read_text().split("ITEM: TIMESTEP")
    frames = {int(f.split()[0]): f for f in text[1:]}
    last = frames[max(frames)]
    rows = last.split("ITEM: ATOMS")[1].strip().splitlines()[1:]
    return max(frames), np.array([[float(v) for v in r.split()] for r in rows]), sorted(frames)


def test_kill_and_resume_gives_the_same_end_state(tmp_path):
    run = [sys.executable, str(ROOT / "driver" / "run.py"), "inputs/impact.lmp", *ARGS]
    ref = tmp_path / "ref"
    subprocess.run(run + ["--out", str(ref), "--checkpoint-every", "0"], check=True, cwd=ROOT,
                   capture_output=True, timeout=600)

    cut = tmp_path / "cut"
    proc = subprocess.Popen(run + ["--out", str(cut), "--checkpoint-every", "5"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_after_checkpoint(proc, cut, 48000)  # once a checkpoint past 30 % exists
    assert not (cut / "summary.json").exists()  # really killed part way

    out = subprocess.run(run + ["--out", str(cut), "--resume"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    step_ref, a_ref, frames_ref = final_frame(ref)
    step_cut, a_cut, frames_cut = final_frame(cut)
    assert step_ref == step_cut == 160000
    assert frames_cut == frames_ref                      # no frame lost or duplicated
    np.testing.assert_array_equal(a_ref[:, 0], a_cut[:, 0])
    x_ref, x_cut = a_ref[:, 2:5], a_cut[:, 2:5]
    assert np.abs(x_cut - x_ref).max() <= 1e-6 * np.abs(x_ref).max()
    np.testing.assert_allclose(a_cut[:, -1], a_ref[:, -1], rtol=0, atol=0)  # charges restored
    # the resumed run's summary and analysis cover the whole run, not the part after the checkpoint
    import json

    from lammps_plugin.postprocess.impact_stats import ImpactStats

    s_ref, s_cut = (json.loads((r / "summary.json").read_text()) for r in (ref, cut))
    assert s_cut["steps"] == s_ref["steps"] == 160000 and s_cut["resumed_from_step"] >= 48000
    assert s_cut["physical_time_s"] == s_ref["physical_time_s"]
    assert abs(s_cut["n_bem_updates"] - s_ref["n_bem_updates"]) <= 3           # setup calls of each session
    assert s_cut["wall_time_s"] > 0.3 * s_ref["wall_time_s"]
    st_ref, st_cut = ImpactStats.from_run(ref).run().row(), ImpactStats.from_run(cut).run().row()
    assert st_cut["t_end_s"] == st_ref["t_end_s"]
    assert abs(st_cut["dU_over_U0"] - st_ref["dU_over_U0"]) <= 1e-6 * max(1.0, abs(st_ref["dU_over_U0"]))


def test_impact_dynamics_is_chaotic(tmp_path):
    """Why a restart cannot match an uninterrupted run to 1e-6 *after* the impact: LAMMPS's
    restart recomputes the velocity-dependent contact forces at setup with full-step
    velocities (the run used half-step ones), an O(dt) perturbation, and the breaking of
    JKR contacts amplifies any perturbation: 1e-18 m in the initial gap grows by > 1e6."""
    from lammps_plugin.runner import INPUTS_DIR, run_deck

    base = {"tmax": 2.4e-4, "vim": 0.25, "gap0": 1e-6, "dump_every": 96000, "settle_window": 0}
    run_deck(INPUTS_DIR / "impact.lmp", base, tmp_path / "a", progress=False)
    run_deck(INPUTS_DIR / "impact.lmp", dict(base, gap0=1e-6 * (1 + 1e-12)), tmp_path / "b", progress=False)
    _, a, _ = final_frame(tmp_path / "a")
    _, b, _ = final_frame(tmp_path / "b")
    assert np.abs(a[:, 2:5] - b[:, 2:5]).max() > 1e6 * 1e-18
