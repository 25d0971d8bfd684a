"""Clusters of an impact run from LAMMPS's own contact list: N_agg(t) and Theta_fr (Eq. 25).

    python analysis/clusters.py RUN_FOLDER...

Reads ``contacts.dump`` (the per-pair local dump of ``inputs/impact.lmp``) frame by
frame.  Rule: particles i and j are bonded at a frame iff LAMMPS carries a JKR
contact between them, i.e. the pair row has a non-zero normal or tangential force
(a contact lives from first touch until the surfaces separate by ``delta_C`` with the
plugin's ``pair_style marshall``, by ``9^(-1/3) delta_C`` with LAMMPS's ``granular jkr``;
non-contacting pairs are either not listed or listed with all forces exactly zero).  Clusters are the connected components of the bond graph
(scipy.sparse.csgraph), isolated particles included.  ``Theta_fr = (N_agg - 1)/(N_p - 1)``
is taken at the last frame ("final state" = end of the run).

The atoms (count, ids) are atoms.dump's first frame's; ids need not be 1..N.  Every folder is
checked first (lammps_plugin.postprocess.runfolder): a bad one ends in one ``error:`` line.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from . import runfolder


def read_local_dump(path):
    """Yield ``(step, columns, rows)`` for each frame of a LAMMPS text dump (local or per-atom:
    same layout, ``NUMBER OF ENTRIES``/``ATOMS``), after checking the whole file
    (:func:`runfolder.scan_dump`: a cut-off last frame, a row count that is not the header's,
    rows with missing columns are an :class:`runfolder.AnalysisError` naming the file)."""
    yield from runfolder.read_frames(path)


def bonds(cols, rows):
    """(M, 2) array of 1-based atom ids of pairs in contact (non-zero force)."""
    ids = rows[:, :2].astype(int)
    forces = rows[:, [i for i, c in enumerate(cols) if c.startswith("c_pforce")][1:]]
    return ids[np.any(forces != 0.0, axis=1)]


def n_clusters(bond_ids: np.ndarray, n_atoms: int, ids: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """Number of connected components and labels of ``n_atoms`` atoms bonded by the pairs of
    atom ids ``bond_ids`` (M, 2).  ``ids``: the sorted atom ids (atom index k = the k-th
    smallest id, labels[k]); None: ids 1..n_atoms (atom id k -> labels[k-1])."""
    b = np.asarray(bond_ids, dtype=np.int64).reshape(-1, 2)
    if ids is None:
        if b.size and (b.min() < 1 or b.max() > n_atoms):
            bad = int(b.max() if b.max() > n_atoms else b.min())
            raise ValueError(f"a bond names atom {bad}, outside ids 1..{n_atoms}")
        k = b - 1
    else:
        if len(ids) != n_atoms:
            raise ValueError(f"{len(ids)} ids for {n_atoms} atoms")
        k = runfolder.index_of(np.asarray(ids), b, "bonds")
    return components(k, n_atoms)


def components(bond_idx: np.ndarray, n_atoms: int) -> tuple[int, np.ndarray]:
    """Connected components of ``n_atoms`` atoms bonded by the index pairs ``bond_idx`` (M, 2),
    isolated atoms included: (number, labels by index)."""
    k = np.asarray(bond_idx, dtype=np.int64).reshape(-1, 2)
    g = coo_matrix((np.ones(len(k)), (k[:, 0], k[:, 1])), shape=(n_atoms, n_atoms))
    return connected_components(g, directed=False)


def bond_indices(cols, rows, ids: np.ndarray, where="contacts.dump") -> np.ndarray:
    """(M, 2) atom indices (into the sorted ids ``ids``) of the pairs in contact of one
    contacts.dump frame; a pair naming an atom that ``ids`` lacks is an AnalysisError at ``where``."""
    return runfolder.index_of(ids, bonds(cols, rows), where, "names atom")


def fragmentation_ratio(n_agg: int, n_p: int) -> float:
    """Theta_fr = (N_agg - 1)/(N_p - 1) (Eq. 25): 0 unbroken, 1 all singlets."""
    if n_p < 2:
        raise ValueError(f"n_p must be >= 2, got {n_p}")
    if not 1 <= n_agg <= n_p:
        raise ValueError(f"n_agg must be in [1, n_p={n_p}], got {n_agg}")
    return (n_agg - 1) / (n_p - 1)


def run_history(run_dir, n_atoms=None):
    """[(step, N_agg)] over all frames of a run folder's contacts.dump.  The atoms (count and
    ids) are atoms.dump's first frame's, the folder checked by :func:`runfolder.load_run`;
    ``n_atoms``, if given, must be that count (a check, not a source)."""
    return history(runfolder.load_run(run_dir), n_atoms)


def history(folder, n_atoms=None):
    """[(step, N_agg)] of a checked :class:`runfolder.RunFolder`."""
    n, ids = folder.n_atoms, folder.ids
    if n_atoms is not None and int(n_atoms) != n:
        raise runfolder.AnalysisError(folder.atoms.path, f"holds {n} atoms, the caller said {n_atoms}",
                                      "leave n_atoms out: the atoms are the dumps'")
    where = folder.contacts.path
    out = []
    for step, c, r in folder.contacts.frames():
        out.append((step, components(bond_indices(c, r, ids, f"{where} (step {step})"), n)[0]))
    return out


def main(argv=None):
    from . import cli

    p = cli.parser(__doc__, "clusters.py")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders of driver/run.py")
    p.add_argument("--csv", default=None, help="write the table to this CSV file")
    return cli.guarded(p, argv, _main)


def _main(args):
    from . import cli
    from ..results_table import write_csv

    folders = [runfolder.load_run(r) for r in args.runs]        # every folder checked before any work
    if args.csv:
        cli.check_output(args.csv, "--csv", inputs=folders)
    rows = []
    for r, f in zip(args.runs, folders):
        hist = history(f)
        n_final = hist[-1][1]
        v = f.variables
        rows.append(dict(run=r, vim=v.get("vim"), rot=v.get("rot"),
                         n_agg_max=max(h[1] for h in hist), n_agg=n_final,
                         theta_fr=fragmentation_ratio(n_final, f.n_atoms)))
    print(f"{'run':40s} {'vim':>6} {'rot':>4} {'Nagg,max':>9} {'Nagg':>5} {'Theta_fr':>9}")
    for row in rows:
        print(f"{str(row['run'])[-40:]:40s} {str(row['vim']):>6} {str(row['rot']):>4} {row['n_agg_max']:9d} "
              f"{row['n_agg']:5d} {row['theta_fr']:9.3f}")
    if args.csv:
        write_csv(args.csv, rows)
    return 0
