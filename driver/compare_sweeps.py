#!/usr/bin/env python3
"""Θ_fr and ΔΘ_fr of two sweeps side by side, with standard errors (markdown).

    python driver/compare_sweeps.py A/theta_fr.csv B/theta_fr.csv [--labels A,B]

Reads the aggregate tables `driver/sweep.py` writes (one row per v_im and case, mean and
population std over the parallel runs).  Standard error of a mean: std sqrt(1/(n-1)) (the
sample std over n runs divided by sqrt(n)); of a difference: the two added in quadrature.
Prints, per velocity of B, Θ_fr ± SE of every case of B (neutral first, then by κ_p, then
any other name) in both sweeps and ΔΘ_fr = Θ_neutral - Θ_case ± SE (– where a sweep has no
neutral run at that velocity), and marks a difference between the sweeps that exceeds twice
its standard error.  A missing or unreadable table, one that is not a sweep's theta_fr.csv,
or bad --labels is one ``error:`` line and exit status 2.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from lammps_plugin.results_table import case_order  # noqa: E402  (the study's one case order)

NAN = float("nan")
COLUMNS = ("vim", "case", "n_runs", "theta_fr_mean", "theta_fr_std")


class TableError(ValueError):
    """A table that cannot be compared: the message is the one line to show."""


def load(path: Path) -> dict:
    """{(v_im, case): (mean, standard error)} of a theta_fr.csv."""
    path = Path(path)
    allowed = "a theta_fr.csv written by driver/sweep.py (columns " + ", ".join(COLUMNS) + ")"
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
            fields = rows and list(rows[0]) or []
    except IsADirectoryError:
        raise TableError(f"{path}: is a folder; allowed: {allowed}") from None
    except OSError as exc:
        raise TableError(f"{path}: {exc.strerror or exc}; allowed: {allowed}") from None
    except (UnicodeDecodeError, csv.Error):
        raise TableError(f"{path}: not a UTF-8 CSV table; allowed: {allowed}") from None
    missing = [c for c in COLUMNS if c not in fields]
    if not rows or missing:
        raise TableError(f"{path}: " + ("no rows" if not rows else "no column " + ", ".join(missing))
                         + f"; allowed: {allowed}")
    out = {}
    for k, row in enumerate(rows, start=2):
        try:
            n = int(row["n_runs"])
            v, mean, std = float(row["vim"]), float(row["theta_fr_mean"]), float(row["theta_fr_std"])
        except (TypeError, ValueError):
            raise TableError(f"{path}: line {k}: vim, n_runs, theta_fr_mean or theta_fr_std is not a number; "
                             f"allowed: {allowed}") from None
        se = std * math.sqrt(1.0 / (n - 1)) if n > 1 else NAN
        out[(v, row["case"])] = (mean, se)
    return out


def delta(t: dict, v: float, case: str):
    """ΔΘ_fr = Θ_neutral - Θ_case ± SE at v_im ``v``; NaN where either row is missing."""
    if (v, "neutral") not in t or (v, case) not in t:
        return NAN, NAN
    (mn, sn), (mc, sc) = t[(v, "neutral")], t[(v, case)]
    return mn - mc, math.hypot(sn, sc)


def _cell(m, s, ma, sa):
    if math.isnan(m):
        return "–"
    flag = "*" if abs(m - ma) > 2 * math.hypot(s, sa) else ""
    return f"{m:.2f} ± {s:.2f} ({ma:.2f}){flag}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--labels", default="A,B")
    p.error = lambda message: (print(f"error: {message}; see compare_sweeps.py --help", file=sys.stderr),
                               sys.exit(2))
    args = p.parse_args(argv)
    labels = args.labels.split(",")
    if len(labels) != 2 or not all(x.strip() for x in labels):
        print(f"error: --labels: {args.labels!r}; allowed: two names separated by a comma, e.g. A,B", file=sys.stderr)
        return 2
    la, lb = labels
    try:
        ta, tb = load(Path(args.a)), load(Path(args.b))
    except TableError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cases = sorted({k[1] for k in tb}, key=case_order)
    charged = [c for c in cases if c != "neutral"] if "neutral" in cases else []   # ΔΘ needs a neutral case
    vims = sorted({k[0] for k in tb})
    print(f"Θ_fr ± SE ({lb}; in brackets {la}); `*`: |{lb} − {la}| > 2 SE of the difference\n")
    print("| v_im | " + " | ".join([*cases, *(f"ΔΘ {c}" for c in charged)]) + " |")
    print("|---" * (1 + len(cases) + len(charged)) + "|")
    for v in vims:
        cells = []
        for c in cases:
            (m, s), (ma, sa) = tb.get((v, c), (NAN, NAN)), ta.get((v, c), (NAN, NAN))
            cells.append(_cell(m, s, ma, sa))
        for c in charged:
            cells.append(_cell(*delta(tb, v, c), *delta(ta, v, c)))
        print(f"| {v:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    from lammps_plugin.cli import run_main

    sys.exit(run_main(main))
