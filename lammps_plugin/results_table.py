"""Results tables (CSV): one row per run, read and written here alone.

A leaf module (standard library only), so that the sweeps, the analyses and the study report
share one reader and one writer without importing each other.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path


def read_table(path) -> dict:
    """A study's per-run table: {run name: row (str -> str)}; {} if there is none yet."""
    path = Path(path)
    if not path.exists():
        return {}
    with open(path, newline="") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def read_rows(path) -> list[dict]:
    """All rows of a CSV table, in file order; [] if there is none."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_csv(path, rows: list[dict]) -> None:
    """Rows (dicts) to CSV, columns = union of keys in first-seen order; written to a temporary
    file beside it and renamed, so a reader never sees half a table."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        fields = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def case_order(case: str):
    """Sort key of a study's case names in its tables and figures: ``neutral`` first, then the
    ``kp<kappa_p>`` cases by kappa_p, then any other name."""
    if case == "neutral":
        return (0, 0.0, case)
    try:
        return (1, float(case[2:]), case) if case.startswith("kp") else (2, 0.0, case)
    except ValueError:
        return (2, 0.0, case)
