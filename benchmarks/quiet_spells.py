#!/usr/bin/env python3
"""How long a charged impact can stay quiet before N_agg changes again (prints a table; not a test).

    python3 benchmarks/quiet_spells.py [--series docs/study/nagg] [--window 2e-3]

Reads the committed N_agg(t) series of a study (one CSV per run, t_s,n_agg,n_id,n_op, a row at
every change) and, per case (the file name's part before ``__``), counts the runs in which N_agg
changed after a quiet spell -- an interval in which neither N_agg nor the two contact counts
changed -- of at least ``--window`` seconds, the stop rule's window for neutral runs
(inputs/impact.lmp ``settle_window``).  Such a run would have been ended before that change by a
"nothing changes over the window" rule.  Also the longest quiet spell followed by a change of
N_agg, and the latest such change.  Times in s.
"""
from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lammps_plugin.cli import Parser  # noqa: E402  one-line errors, exit 2


def spells(path: Path) -> tuple[float, float, float]:
    """(longest quiet spell followed by an N_agg change, time of that change, last time) of one
    series [s]; (0, nan, t_end) if N_agg never changes after a quiet spell."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not {"t_s", "n_agg", "n_id", "n_op"} <= set(rows[0]):
        raise ValueError(f"{path}: not an N_agg series (columns t_s,n_agg,n_id,n_op)")
    try:
        t = [float(r["t_s"]) for r in rows]
        state = [(int(r["n_agg"]), int(r["n_id"]), int(r["n_op"])) for r in rows]
    except (TypeError, ValueError):
        raise ValueError(f"{path}: a row is cut or not numbers (columns t_s,n_agg,n_id,n_op)") from None
    longest, when = 0.0, float("nan")
    last_change = t[0]
    for k in range(1, len(rows)):
        if state[k] == state[k - 1]:
            continue                       # (the series' last row repeats the state at t_end)
        if state[k][0] != state[k - 1][0] and t[k] - last_change > longest:
            longest, when = t[k] - last_change, t[k]
        last_change = t[k]
    return longest, when, t[-1]


def main(argv=None):
    p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--series", type=Path, default=ROOT / "docs" / "study" / "nagg")
    p.add_argument("--window", type=float, default=2e-3)
    a = p.parse_args(argv)
    if not a.window > 0:
        p.error(f"argument --window: {a.window}; allowed: > 0 s")
    files = sorted(a.series.glob("*.csv")) if a.series.is_dir() else []
    if not files:
        p.error(f"argument --series: {a.series}: no *.csv series there")
    cases = defaultdict(list)
    try:
        for f in files:
            cases[f.stem.split("__")[0]].append(spells(f))
    except (ValueError, KeyError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"| case | runs | ran to [s] | N_agg changed after >= {a.window * 1e3:g} ms quiet | longest quiet spell "
          "before a change [ms] | at [ms] |")
    print("|---|---|---|---|---|---|")
    for case, rows in sorted(cases.items()):
        late = sum(1 for s, _, _ in rows if s >= a.window)
        s, w, _ = max(rows, key=lambda r: r[0])
        t_end = max(r[2] for r in rows)
        at = f"{w * 1e3:.1f}" if s > 0 else "-"
        print(f"| {case} | {len(rows)} | {t_end:g} | {late} | {s * 1e3:.1f} | {at} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
