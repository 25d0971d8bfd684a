"""Check a LAMMPS data file of ``atom_style sphere`` before LAMMPS reads it.

LAMMPS's own words for a broken data file name neither the file nor the fault
(``Did not assign all atoms correctly`` for a wrong count, ``Divide by 0 in variable
formula`` for a radius-0 particle, a segfault or a silent run for a duplicate id).  The
driver reads the file first and refuses it with one line that names the file and the
fault (:class:`DataFileError`, a :class:`~lammps_plugin.deck_ranges.DeckError`).

Checked: the header's atom count against the rows of ``Atoms`` (and of ``Velocities``
when present), unique ids >= 1, the Atoms layout ``id type diameter density x y z``
(``# sphere``; image flags optional), finite numbers, diameters > 0 [m], densities > 0
[kg/m^3], types within ``atom types``, every atom inside the box (non-periodic
boundaries: LAMMPS drops atoms outside), and the Velocities ids equal the Atoms ids.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .deck_ranges import DeckError

_SECTIONS = ("Atoms", "Velocities", "Masses", "Bonds", "Angles", "Dihedrals", "Impropers", "Ellipsoids",
             "Lines", "Triangles", "Bodies", "Pair Coeffs", "PairIJ Coeffs", "Bond Coeffs", "Angle Coeffs")
_HEADER = re.compile(r"^\s*([-+0-9.eE]+)\s+([-+0-9.eE]+)\s+(xlo xhi|ylo yhi|zlo zhi)\s*$")


class DataFileError(DeckError):
    """A data file that LAMMPS would misread: the message names the file and the fault."""


@dataclass
class DataFile:
    """What the check read: ids, diameters [m], positions [m] (rows of ``Atoms``, file order)."""

    path: Path
    ids: np.ndarray
    diameters: np.ndarray
    positions: np.ndarray
    box: np.ndarray              # (3, 2): lo, hi per dimension [m]

    @property
    def radii(self) -> np.ndarray:
        return 0.5 * self.diameters


def _section_of(line: str) -> str | None:
    head = line.split("#", 1)[0].strip()
    return head if head in _SECTIONS else None


def read_checked(path) -> DataFile:
    """Read ``path`` and check it (module docstring); raise :class:`DataFileError` otherwise."""
    path = Path(path)

    def fail(fault: str):
        raise DataFileError(f"data: file {path}: {fault}")

    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        fail(f"not a text data file (byte {exc.start} is not UTF-8)")
    except OSError as exc:
        fail(exc.strerror or str(exc))
    lines = text.splitlines()
    natoms = ntypes = None
    box = np.full((3, 2), np.nan)
    sections: dict[str, tuple[int, str]] = {}
    for k, line in enumerate(lines[1:], start=1):     # the first line is a title
        name = _section_of(line)
        if name:
            sections.setdefault(name, (k, line))
            continue
        if sections:
            continue
        body = line.split("#", 1)[0].split()
        if len(body) == 2 and body[1] == "atoms":
            natoms = body[0]
        elif len(body) == 3 and body[1:] == ["atom", "types"]:
            ntypes = body[0]
        m = _HEADER.match(line.split("#", 1)[0])
        if m:
            try:
                box["xyz".index(m.group(3)[0])] = float(m.group(1)), float(m.group(2))
            except ValueError:
                fail(f"line {k + 1}: box bounds {m.group(1)} {m.group(2)} are not numbers")
    try:
        natoms = int(natoms)
    except (TypeError, ValueError):
        fail("the header has no 'N atoms' line with an integer N" if natoms is None
             else f"the header's atom count {natoms!r} is not an integer")
    if natoms < 1:
        fail(f"the header says {natoms} atoms; allowed: >= 1")
    if not np.all(np.isfinite(box)):
        fail("the header lacks one of the xlo xhi, ylo yhi, zlo zhi lines")
    if np.any(box[:, 1] <= box[:, 0]):
        d = "xyz"[int(np.argmax(box[:, 1] <= box[:, 0]))]
        fail(f"box bounds {d}lo >= {d}hi")
    if "Atoms" not in sections:
        fail("no Atoms section")
    start, head = sections["Atoms"]
    style = head.split("#", 1)[1].strip() if "#" in head else "sphere"
    if style != "sphere":
        fail(f"Atoms section of style {style!r}; allowed: sphere (id type diameter density x y z)")

    def rows(first: int):
        out = []
        for k in range(first + 1, len(lines)):
            body = lines[k].split("#", 1)[0].split()
            if not body:
                if out and len(out) >= natoms:
                    break
                continue
            if _section_of(lines[k]):
                break
            out.append((k + 1, body))
        return out

    atoms = rows(start)
    if len(atoms) != natoms:
        fail(f"the header says {natoms} atoms, the Atoms section has {len(atoms)} rows")
    for lineno, body in atoms:
        if len(body) not in (7, 10):
            fail(f"line {lineno}: {len(body)} columns in Atoms; allowed: 7 or 10 "
                 "(id type diameter density x y z [ix iy iz])")
    try:
        a = np.array([[float(v) for v in body[:7]] for _, body in atoms])
    except ValueError:
        lineno = next(n for n, body in atoms if not all(_is_number(v) for v in body[:7]))
        fail(f"line {lineno}: a value in Atoms is not a number")
    if not np.all(np.isfinite(a)):
        fail(f"line {atoms[int(np.argmax(~np.isfinite(a).all(axis=1)))][0]}: a value in Atoms is not finite")
    ids = a[:, 0]
    if np.any(ids != np.round(ids)) or ids.min() < 1:
        fail(f"line {atoms[int(np.argmax((ids != np.round(ids)) | (ids < 1)))][0]}: atom id {ids[(ids != np.round(ids)) | (ids < 1)][0]:g}; allowed: integers >= 1")
    ids = ids.astype(np.int64)
    uniq, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        dup = int(uniq[counts > 1][0])
        where = [n for n, body in atoms if int(float(body[0])) == dup]
        fail(f"atom id {dup} appears {int(counts[uniq == dup][0])} times (lines {', '.join(map(str, where))}); "
             "ids must be unique")
    types = a[:, 1]
    nt = int(ntypes) if ntypes is not None and _is_number(ntypes) else 1
    bad = (types != np.round(types)) | (types < 1) | (types > nt)
    if np.any(bad):
        fail(f"line {atoms[int(np.argmax(bad))][0]}: atom type {types[bad][0]:g}; allowed: 1..{nt} (atom types)")
    for col, name, unit in ((2, "diameter", "m"), (3, "density", "kg/m^3")):
        bad = a[:, col] <= 0
        if np.any(bad):
            k = int(np.argmax(bad))
            fail(f"line {atoms[k][0]}: atom {ids[k]} has {name} {a[k, col]:g} {unit}; allowed: > 0")
    x = a[:, 4:7]
    outside = np.any((x < box[:, 0]) | (x > box[:, 1]), axis=1)
    if np.any(outside):
        k = int(np.argmax(outside))
        fail(f"line {atoms[k][0]}: atom {ids[k]} at ({x[k, 0]:.4g}, {x[k, 1]:.4g}, {x[k, 2]:.4g}) m lies outside "
             f"the box [{box[0, 0]:.4g}, {box[0, 1]:.4g}] x [{box[1, 0]:.4g}, {box[1, 1]:.4g}] x "
             f"[{box[2, 0]:.4g}, {box[2, 1]:.4g}] m")
    if "Velocities" in sections:
        vel = rows(sections["Velocities"][0])
        if len(vel) != natoms:
            fail(f"the header says {natoms} atoms, the Velocities section has {len(vel)} rows")
        for lineno, body in vel:
            if len(body) != 7 or not all(_is_number(v) for v in body) or \
                    not all(math.isfinite(float(v)) for v in body):
                fail(f"line {lineno}: Velocities rows are id vx vy vz wx wy wz (7 finite numbers)")
        vids = np.array([int(float(body[0])) for _, body in vel])
        if set(vids.tolist()) != set(ids.tolist()):
            extra = sorted(set(vids.tolist()) - set(ids.tolist()))
            missing = sorted(set(ids.tolist()) - set(vids.tolist()))
            fail(f"the Velocities ids differ from the Atoms ids ("
                 + (f"atom {extra[0]} has a velocity but no Atoms row" if extra else
                    f"atom {missing[0]} has no velocity" if missing else "an id appears twice") + ")")
        if len(np.unique(vids)) != len(vids):
            fail("an atom id appears twice in Velocities")
    return DataFile(path=path, ids=ids, diameters=a[:, 2].copy(), positions=x.copy(), box=box)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
