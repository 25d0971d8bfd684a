"""The contact plugin flushes denormals to zero inside its own arithmetic, and nowhere else.

pair_style marshall and fix wall/marshall set the x86 MXCSR FTZ + DAZ bits on entry to
their compute()/post_force()/single() and restore them on every exit (marshall_law.h,
FlushDenormals): denormal velocities and forces, which particles at rest on the wall reach
late in a run, are zero inside the contact law, while the host process (numpy, a fix
external callback such as the numba BEM, LAMMPS's other styles) keeps IEEE arithmetic, also
while the styles exist, during a run, and after the plugin stopped with an error.

Each check runs in a subprocess of its own: a plugin that leaked the mode would otherwise
change the arithmetic of every test after it.  Real LAMMPS runs, no mocks.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT

DBL_MIN = 2.2250738585072014e-308    # smallest normal double; below it: denormals

# Shared by the subprocess scripts: the host's arithmetic, each check with an exact answer
# under IEEE 754 and a different one under FTZ (results flushed) or DAZ (inputs read as 0).
# Operands come from float("...") so that no constant folding at compile time hides the
# run-time mode; numpy scalars, numpy arrays (its SIMD loops) and Python floats all run on
# the same thread's MXCSR.
PRELUDE = r'''
import json, sys
import numpy as np
from lammps_plugin import contact_plugin, new_lammps
from lammps_plugin.runner import INPUTS_DIR

def host():
    tiny = np.float64(float("2.2250738585072014e-308"))    # DBL_MIN
    den = np.float64(float("5e-324"))                        # smallest denormal 2^-1074
    arr = np.full(64, tiny)
    return {
        "numpy DBL_MIN/4 != 0": bool(tiny / 4 != 0),                         # FTZ gives 0
        "numpy (DBL_MIN/4)*4 == DBL_MIN": bool((tiny / 4) * 4 == tiny),      # FTZ gives 0
        "numpy 5e-324 * 2^100 == 2^-974": bool(den * 2.0**100 == 2.0**-974),  # DAZ gives 0
        "numpy 5e-324 > 0": bool(den > 0),                                   # DAZ: false
        "numpy array DBL_MIN/4 * 4": bool(np.all(arr / 4 * 4 == tiny)),
        "python float 5e-324 * 2^100": float("5e-324") * 2.0**100 == 2.0**-974,
        "python float DBL_MIN/4 != 0": float("2.2250738585072014e-308") / 4 != 0.0,
    }

def instance(so=None):
    L = new_lammps()
    contact_plugin.load(L, so)
    L.command(f"variable inputs index {INPUTS_DIR}")
    L.command("variable contact index marshall")
    L.file(str(INPUTS_DIR / "table1.lmp"))
    L.commands_string("""
units si
atom_style sphere
boundary m m m
region box block -1e-4 1e-4 -1e-4 1e-4 -1e-4 1e-4 units box
create_box 1 box
""")
    return L, float(L.extract_variable("rpc"))

SO = sys.argv[1] or None    # the plugin build to load; "": the current sources' (plugin_path)

def by_tag(L, name):
    a = L.numpy.extract_atom(name)
    return {int(t): a[i] for i, t in enumerate(L.numpy.extract_atom("id"))}
'''

# a pair colliding at 0.1 m/s and a sphere sliding on the wall (stuck to it), integrated by
# nve/sphere, with a fix external callback (as the BEM's) that records the host's
# arithmetic at every step of the run, between the plugin's calls
SCENE_RUN = PRELUDE + r'''
L, rpc = instance(SO)
out = {"before": host()}
L.command(f"create_atoms 1 single {-(rpc + 0.2e-9):.17g} 0 5e-5 units box")
L.command(f"create_atoms 1 single {rpc + 0.2e-9:.17g} 0 5e-5 units box")
L.command(f"create_atoms 1 single 0 0 {rpc - 1e-9:.17g} units box")
L.commands_string("""
set group all diameter ${dpc} density ${rho_lmp}
velocity all set 0 0 0 units box
set atom 1 vx 0.05
set atom 2 vx -0.05
set atom 3 vx 1e-3 vz -1e-4
include ${inputs}/contact_model.lmp
include ${inputs}/wall.lmp
fix move all nve/sphere
fix ext all external pf/callback 1 1
thermo 0
timestep ${dtC}
""")
seen = []
def callback(caller, step, nlocal, tags, x, fext):
    fext[:] = 0.0
    seen.append(host())
L.set_fix_external_callback("ext", callback)
L.command("run 400")
out["steps with the callback"] = len(seen)
out["callback"] = {k: all(s[k] for s in seen) for k in seen[0]}
v = by_tag(L, "v")
out["pair vx after [m/s]"] = [float(v[1][0]), float(v[2][0])]
from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR
out["wall contacts"], out["wall force z [N]"] = (L.extract_fix("wall", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR, k)
                                                 for k in (0, 1))
out["after run, styles alive"] = host()
L.close()
out["after close"] = host()
print(json.dumps(out))
'''

# inside the plugin: a sliding velocity u of one atom of a pair (along y, normal along x)
# and of a sphere on the wall (along x) gives a tangential force -eta_T u (no spring: history
# is not advanced in a run's setup, no spin); read back from LAMMPS's per-atom forces
SCENE_INSIDE = PRELUDE + r'''
L, rpc = instance(SO)
d = 1e-9
L.command(f"create_atoms 1 single {-(rpc - d / 2):.17g} 0 5e-5 units box")
L.command(f"create_atoms 1 single {rpc - d / 2:.17g} 0 5e-5 units box")
L.command(f"create_atoms 1 single 0 0 {rpc - d:.17g} units box")
L.commands_string("""
set group all diameter ${dpc} density ${rho_lmp}
velocity all set 0 0 0 units box
include ${inputs}/contact_model.lmp
include ${inputs}/wall.lmp
timestep ${dtC}
thermo 0
run 0 post no
""")
rows = []
for u in json.loads(sys.argv[2]):
    v = by_tag(L, "v")
    for t in v:
        v[t][:] = 0.0
    v[2][1] = u
    v[3][0] = u
    L.command("run 0 post no")
    f = by_tag(L, "f")
    rows.append([u, float(f[1][1]), float(f[2][1]), float(f[3][0])])
out = {"rows": rows, "after": host()}
print(json.dumps(out))
'''


def run_script(script, *args):
    res = subprocess.run([sys.executable, "-c", script, *map(str, args)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def all_true(checks):
    return [k for k, ok in checks.items() if not ok]


def test_host_arithmetic_untouched_while_the_styles_run():
    """Before, during (in a fix external callback at each of 400 steps), after a run with the
    styles alive, and after close: every host check holds, and the plugin did compute (a pair
    in contact exchanged momentum, one sphere held by the wall with a non-zero force)."""
    out = run_script(SCENE_RUN, "")
    assert all_true(out["before"]) == []    # this interpreter has IEEE arithmetic to begin with
    assert out["steps with the callback"] >= 400
    assert all_true(out["callback"]) == [], "host arithmetic changed during the run"
    assert all_true(out["after run, styles alive"]) == [], "host arithmetic changed while the styles exist"
    assert all_true(out["after close"]) == []
    v1, v2 = out["pair vx after [m/s]"]    # collided: rebounded or stuck, momentum conserved
    assert v1 < 0.04 and v1 + v2 == pytest.approx(0.0, abs=1e-12)
    assert out["wall contacts"] == 1 and out["wall force z [N]"] != 0.0


def test_denormals_are_zero_inside_the_plugin():
    """Tangential force -eta_T u of a pair and of a sphere on the wall: linear in u down to
    normal results (ratio exact to 1e-12: one product each), exactly 0 where the product
    -eta_T u would be denormal (FTZ: results flushed) and where u itself is denormal (DAZ:
    inputs read as 0), while the host computes the same product as a non-zero denormal."""
    # u_ref: forces well inside the normal range; u_ftz: normal u, denormal eta_T u
    # (eta_T ~ 2e-5 kg/s between particles, 3e-5 at the wall); u_daz: denormal u
    u_ref, u_ftz, u_daz = 1e-280, 1e-305, 1e-310
    out = run_script(SCENE_INSIDE, "", json.dumps([u_ref, 1e-300, u_ftz, u_daz, 5e-324]))
    rows = {r[0]: r[1:] for r in out["rows"]}
    ref = rows[u_ref]
    eta = [-x / u_ref for x in ref]    # tangential damping on atom 1 (reaction), 2, 3 [kg/s]
    assert eta[0] == pytest.approx(-eta[1], rel=1e-15)    # Newton's third law, exact
    assert 1e-6 < eta[1] < 1e-4 and 1e-6 < eta[2] < 1e-4, eta
    # normal results: the same linear law 20 decades lower (each force is one product
    # eta_T * u plus sums with exact zeros, so the ratio holds to rounding)
    assert [x / 1e-300 for x in rows[1e-300]] == pytest.approx([-e for e in eta], rel=1e-12)
    for u in (u_ftz, u_daz, 5e-324):
        assert rows[u] == [0.0, 0.0, 0.0], (u, rows[u])
    # ... where IEEE arithmetic, which the host keeps, gives non-zero denormals
    host_products = [e * u_ftz for e in eta] + [e * u_daz for e in eta]
    assert all(0.0 < abs(p) < DBL_MIN for p in host_products), host_products
    assert all_true(out["after"]) == []
