"""Polydisperse primaries (issue 15, item 2): a data file's radii are used — contacts by each
particle's collision radius, patch shells at radius - dbl, Eq. 23's charge on each particle's own
area, masses from each particle radius — never silently replaced; a monodisperse file still takes
the deck's rp; contact lammps (one calibrated damping) refuses a polydisperse file."""
import contextlib
import math

import numpy as np
import pytest

from conftest import INPUTS, TABLE1
from lammps_plugin.bem import BEMResolutionWarning
from lammps_plugin.charges import exponential_surface_charges
from lammps_plugin.runner import DeckError, data_file_radii, run_deck

RPC = TABLE1["rp"] + TABLE1["dbl"]


def two_size_file(tmp_path):
    """agglomerate_seed1.data with every other particle's diameter 20 % smaller."""
    lines = (INPUTS / "agglomerates" / "agglomerate_seed1.data").read_text().splitlines()
    start = next(k for k, ln in enumerate(lines) if ln.startswith("Atoms"))
    out = []
    for k, ln in enumerate(lines):
        w = ln.split()
        if k > start and len(w) >= 7 and int(w[0]) % 2 == 0:
            w[2] = repr(0.8 * float(w[2]))
            ln = " ".join(w)
        out.append(ln)
    path = tmp_path / "two_sizes.data"
    path.write_text("\n".join(out) + "\n")
    return path


def test_data_file_radii_reads_the_atoms_section():
    r = data_file_radii(INPUTS / "agglomerates" / "agglomerate_seed1.data")
    assert r.shape == (50,) and np.allclose(r, RPC, rtol=1e-12)


@pytest.mark.parametrize("kappa_p, npatch", [(1.0, 392), (10.0, 32)])
def test_a_two_size_agglomerate_runs_charged_with_its_own_radii(tmp_path, kappa_p, npatch):
    data = two_size_file(tmp_path)
    # kappa_p = 10 at 32 nodes (fast): the BEM says its degree 3 does not resolve the closest gap
    # (0.06 r_p); kappa_p = 1 is pairwise Coulomb, no BEM, no warning
    warned = (pytest.warns(BEMResolutionWarning, match=r"radii apart.*n_patches = 32 \(degree 3\)")
              if kappa_p != 1.0 else contextlib.nullcontext())
    with warned:
        res = run_deck(INPUTS / "impact.lmp", {"data": str(data), "charged": 1, "kappa_p": kappa_p,
                                                "npatch": npatch, "tmax": 2e-6, "dump_every": 400},
                       tmp_path / "run", progress=False, keep_open=True)
    try:
        lmp, c = res.lmp, res.coupling
        assert res.summary["variables"]["radii"] == "data"
        n = lmp.get_natoms()
        ids = np.array(lmp.numpy.extract_atom("id")[:n])
        order = np.argsort(ids)
        r = np.array(lmp.numpy.extract_atom("radius")[:n])[order]
        m = np.array(lmp.numpy.extract_atom("rmass")[:n])[order]
        want = np.where(np.arange(1, n + 1) % 2 == 0, 0.8 * RPC, RPC)
        assert np.allclose(r, want, rtol=1e-12)                                   # contacts: the file's radii
        rp_i = want - TABLE1["dbl"]
        assert np.allclose(m, 4 / 3 * math.pi * TABLE1["rho"] * rp_i**3, rtol=1e-12)  # mass of r_p,i
        assert np.allclose(c.patch_radii, rp_i, rtol=1e-12)                        # patch shells at r_p,i
        sigma_f = exponential_surface_charges(n, 5e-6, 1)
        assert np.allclose(c.charges, 4 * math.pi * rp_i**2 * sigma_f, rtol=1e-12)  # Eq. 23 on own area
        if c.solver is not None:
            assert np.allclose(c.solver.radii, rp_i, rtol=1e-12)
        assert res.summary["n_bem_updates"] > 0 and res.summary["steps"] == 800
    finally:
        res.lmp.close()


def _scaled_file(tmp_path, f: float):
    """The shipped agglomerate of seed 1 with every length (box, diameters, positions) times f."""
    lines = (INPUTS / "agglomerates" / "agglomerate_seed1.data").read_text().splitlines()
    out, section = [], None
    for ln in lines:
        w = ln.split()
        if ln.strip().endswith(("xlo xhi", "ylo yhi", "zlo zhi")):
            ln = f"{float(w[0]) * f!r} {float(w[1]) * f!r} {w[2]} {w[3]}"
        elif w[:1] in (["Atoms"], ["Velocities"]):
            section = w[0]
        elif section == "Atoms" and len(w) >= 7:
            ln = " ".join([w[0], w[1], repr(float(w[2]) * f), w[3], *(repr(float(v) * f) for v in w[4:7]), *w[7:]])
        out.append(ln)
    path = tmp_path / f"scaled{f:g}.data"
    path.write_text("\n".join(out) + "\n")
    return path


def test_monodisperse_files_take_the_decks_rp_and_native_contacts_refuse_two_sizes(tmp_path):
    f = (8e-6 + TABLE1["dbl"]) / RPC        # the agglomerate of seed 1 at r_pc = 8.3 um
    res = run_deck(INPUTS / "impact.lmp", {"data": str(_scaled_file(tmp_path, f)), "rp": 8e-6, "tmax": 1e-7},
                   tmp_path / "mono", progress=False, keep_open=True)
    try:
        assert res.summary["variables"]["radii"] == "rp"
        r = np.array(res.lmp.numpy.extract_atom("radius")[:50])
        assert np.allclose(r, 8e-6 + TABLE1["dbl"], rtol=1e-12)
    finally:
        res.lmp.close()
    # a uniform file at another size is never resized in place (every contact would be lost):
    # refused, with the two ways out; `radii data` keeps the file's size
    for radii in ("auto", "rp"):
        with pytest.raises(DeckError, match=r"radii: the data file agglomerate_seed1.data holds particles of radius "
                                            r"1.03e-05 m, not rp \+ dbl = 8.3e-06 m; resizing them in place would "
                                            r"break every contact. Use -var radii data .* or -var rp 1e-05"):
            run_deck(INPUTS / "impact.lmp", {"rp": 8e-6, "radii": radii, "tmax": 1e-7}, tmp_path / f"shrunk_{radii}",
                     progress=False)
    assert not (tmp_path / "shrunk_rp").exists()                         # refused before any folder exists
    res = run_deck(INPUTS / "impact.lmp", {"rp": 8e-6, "radii": "data", "tmax": 1e-7}, tmp_path / "asis",
                   progress=False, keep_open=True)
    try:
        assert np.allclose(np.array(res.lmp.numpy.extract_atom("radius")[:50]), RPC, rtol=1e-12)
    finally:
        res.lmp.close()
    with pytest.raises(DeckError, match=r"radii: the data file two_sizes.data holds particles of 50 radii between "
                                        r"8.24e-06 and 1.03e-05 m, which needs contact marshall"):
        run_deck(INPUTS / "impact.lmp", {"data": str(two_size_file(tmp_path)), "contact": "lammps"},
                 tmp_path / "native", progress=False)
    with pytest.raises(DeckError, match="radii: value 'big' is not allowed; allowed: rp, data, auto"):
        run_deck(INPUTS / "impact.lmp", {"radii": "big"}, tmp_path / "bad", progress=False)
