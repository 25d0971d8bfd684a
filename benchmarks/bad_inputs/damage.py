"""Damaged copies of a real run folder (text rewrites of its files)."""
import json
import re
import shutil
from pathlib import Path


def frames(text):
    """Split a dump's text into frames (each starting with ITEM: TIMESTEP)."""
    parts = text.split("ITEM: TIMESTEP\n")
    return ["ITEM: TIMESTEP\n" + p for p in parts[1:]]


def copy(run, dst):
    shutil.copytree(run, dst)
    return Path(dst)


def edit(path, fn):
    path = Path(path)
    path.write_text(fn(path.read_text()))


def renumber(run_dir, new_id):
    """Rewrite the atom ids of atoms.dump and contacts.dump through new_id(old) (ints)."""
    def atoms(text):
        out = []
        for fr in frames(text):
            lines = fr.splitlines(keepends=True)
            for k in range(9, len(lines)):
                f = lines[k].split(" ", 1)
                lines[k] = f"{new_id(int(f[0]))} {f[1]}"
            out.append("".join(lines))
        return "".join(out)

    def contacts(text):
        out = []
        for fr in frames(text):
            lines = fr.splitlines(keepends=True)
            for k in range(9, len(lines)):
                f = lines[k].split(" ", 2)
                lines[k] = f"{new_id(int(f[0]))} {new_id(int(f[1]))} {f[2]}"
            out.append("".join(lines))
        return "".join(out)

    edit(Path(run_dir) / "atoms.dump", atoms)
    edit(Path(run_dir) / "contacts.dump", contacts)


def summary(run_dir, **changes):
    p = Path(run_dir) / "summary.json"
    s = json.loads(p.read_text())
    s.update(changes)
    p.write_text(json.dumps(s, indent=2))
