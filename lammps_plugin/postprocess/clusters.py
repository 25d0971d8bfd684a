"""Clusters of an impact run from LAMMPS's own contact list: N_agg(t) and Theta_fr (Eq. 25).

    python analysis/clusters.py RUN_FOLDER...

Reads ``contacts.dump`` (the per-pair local dump of ``inputs/impact.lmp``) frame by
frame.  Rule: particles i and j are bonded at a frame iff LAMMPS carries a JKR
contact between them, i.e. the pair row has a non-zero normal or tangential force
(a contact lives from first touch until the surfaces separate by ``delta_C`` with the
plugin's ``pair_style marshall``, by ``9^(-1/3) delta_C`` with LAMMPS's ``granular jkr``;
non-contacting pairs are either not listed or listed with all forces exactly zero).  Clusters are the connected components of the bond graph
(scipy.sparse.csgraph), isolated particles included.  ``Theta_fr = (N_agg - 1)/(N_p - 1)``
is taken at the last frame ("final state" = end of the run; see ``--settle``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def read_local_dump(path):
    """Yield ``(step, columns, rows)`` for each frame of a LAMMPS text dump (local or per-atom:
    same layout, ``NUMBER OF ENTRIES``/``ATOMS``)."""
    with open(path) as fh:
        lines = iter(fh)
        step = None
        for line in lines:
            if not line.startswith("ITEM: TIMESTEP"):
                continue
            try:
                step = int(next(lines))
                next(lines)  # ITEM: NUMBER OF ENTRIES
                n = int(next(lines))
                for _ in range(4):  # box bounds
                    next(lines)
                cols = next(lines).split()[2:]
                rows = np.array([next(lines).split() for _ in range(n)], dtype=float).reshape(n, len(cols))
            except (StopIteration, ValueError):   # cut off (a killed run) or not a LAMMPS dump
                where = f"the frame of step {step}" if step is not None else "its first frame"
                raise ValueError(f"{path}: {where} is truncated or malformed") from None
            yield step, cols, rows


def bonds(cols, rows):
    """(M, 2) array of 1-based atom ids of pairs in contact (non-zero force)."""
    ids = rows[:, :2].astype(int)
    forces = rows[:, [i for i, c in enumerate(cols) if c.startswith("c_pforce")][1:]]
    return ids[np.any(forces != 0.0, axis=1)]


def n_clusters(bond_ids: np.ndarray, n_atoms: int) -> tuple[int, np.ndarray]:
    """Number of connected components and labels (atom id k -> labels[k-1])."""
    b = np.asarray(bond_ids, dtype=int).reshape(-1, 2) - 1
    g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n_atoms, n_atoms))
    return connected_components(g, directed=False)


def fragmentation_ratio(n_agg: int, n_p: int) -> float:
    """Theta_fr = (N_agg - 1)/(N_p - 1) (Eq. 25): 0 unbroken, 1 all singlets."""
    if n_p < 2:
        raise ValueError(f"n_p must be >= 2, got {n_p}")
    if not 1 <= n_agg <= n_p:
        raise ValueError(f"n_agg must be in [1, n_p={n_p}], got {n_agg}")
    return (n_agg - 1) / (n_p - 1)


def run_history(run_dir, n_atoms=None):
    """[(step, N_agg)] over all frames of a run folder's contacts.dump."""
    run_dir = Path(run_dir)
    if n_atoms is None:
        import json

        n_atoms = json.loads((run_dir / "summary.json").read_text())["natoms"]
    return [(step, n_clusters(bonds(c, r), n_atoms)[0]) for step, c, r in read_local_dump(run_dir / "contacts.dump")]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--csv", default=None, help="write the table to this CSV file")
    args = p.parse_args(argv)
    rows = []
    for r in args.runs:
        import json

        s = json.loads((Path(r) / "summary.json").read_text())
        hist = run_history(r, s["natoms"])
        n_final = hist[-1][1]
        rows.append(dict(run=r, vim=s["variables"].get("vim"), rot=s["variables"].get("rot"),
                         n_agg_max=max(h[1] for h in hist), n_agg=n_final,
                         theta_fr=fragmentation_ratio(n_final, s["natoms"])))
    print(f"{'run':40s} {'vim':>6} {'rot':>4} {'Nagg,max':>9} {'Nagg':>5} {'Theta_fr':>9}")
    for row in rows:
        print(f"{str(row['run'])[-40:]:40s} {row['vim']:>6} {row['rot']:>4} {row['n_agg_max']:9d} {row['n_agg']:5d} {row['theta_fr']:9.3f}")
    if args.csv:
        from ..sweep import write_csv

        write_csv(args.csv, rows)
    return 0

