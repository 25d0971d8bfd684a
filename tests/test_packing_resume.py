"""The packing (inputs/agglomerate.lmp) killed in its relaxation stage resumes from its checkpoint
and ends as an uninterrupted packing does: the load is not applied again, the rigid-body motion is
not zeroed again, and the relaxation is smooth enough that the end states agree closely."""
import json
import subprocess
import sys

import numpy as np

from conftest import ROOT, kill_after_checkpoint
from lammps_plugin import agglomerate as A

ARGS = ["inputs/agglomerate.lmp", "-var", "seed", "3", "-var", "out", "agg.data", "--no-progress"]
NPACK = 800_000  # tpack 2e-3 s / dtC 2.5e-9 s


def test_a_packing_killed_while_relaxing_resumes(tmp_path):
    run = [sys.executable, str(ROOT / "driver" / "run.py"), *ARGS]
    ref = tmp_path / "ref"
    subprocess.run(run + ["--out", str(ref), "--checkpoint-every", "0"], check=True, cwd=ROOT,
                   capture_output=True, timeout=600)
    cut = tmp_path / "cut"
    proc = subprocess.Popen(run + ["--out", str(cut), "--checkpoint-every", "1"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_after_checkpoint(proc, cut, NPACK + 1)  # once a checkpoint of the relaxation stage exists
    assert not (cut / "summary.json").exists()  # really killed part way
    out = subprocess.run(run + ["--out", str(cut), "--resume"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    s_ref, s_cut = (json.loads((d / "summary.json").read_text()) for d in (ref, cut))
    assert s_cut["resumed_from_step"] > NPACK
    a, b = A.read_data(ref / "agg.data"), A.read_data(cut / "agg.data")
    np.testing.assert_array_equal(a.ids, b.ids)
    scale = np.abs(a.positions).max()
    assert np.abs(a.positions - b.positions).max() <= 1e-6 * scale, np.abs(a.positions - b.positions).max() / scale
    assert abs(s_cut["steps"] - s_ref["steps"]) <= 20_000  # the kinetic-energy stop, checked every 2,000
