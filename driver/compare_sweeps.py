#!/usr/bin/env python3
"""Θ_fr and ΔΘ_fr of two sweeps side by side, with standard errors (markdown).

    python driver/compare_sweeps.py A/theta_fr.csv B/theta_fr.csv [--labels A,B]

Reads the aggregate tables `driver/sweep.py` writes (one row per v_im and case, mean and
population std over the parallel runs).  Standard error of a mean: std sqrt(1/(n-1)) (the
sample std over n runs divided by sqrt(n)); of a difference: the two added in quadrature.
Prints, per velocity, Θ_fr ± SE of every case in both sweeps and ΔΘ_fr = Θ_neutral - Θ_case
± SE, and marks a difference between the sweeps that exceeds twice its standard error.
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path


def load(path: Path) -> dict:
    out = {}
    with open(path) as fh:
        for row in csv.DictReader(fh):
            n = int(row["n_runs"])
            mean, std = float(row["theta_fr_mean"]), float(row["theta_fr_std"])
            se = std * math.sqrt(1.0 / (n - 1)) if n > 1 else float("nan")
            out[(float(row["vim"]), row["case"])] = (mean, se)
    return out


def delta(t: dict, v: float, case: str):
    (mn, sn), (mc, sc) = t[(v, "neutral")], t[(v, case)]
    return mn - mc, math.hypot(sn, sc)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--labels", default="A,B")
    args = p.parse_args(argv)
    la, lb = args.labels.split(",")
    ta, tb = load(Path(args.a)), load(Path(args.b))
    cases = [c for c in ("neutral", "kp1", "kp4", "kp10") if any(k[1] == c for k in tb)]
    vims = sorted({k[0] for k in tb})
    print(f"Θ_fr ± SE ({lb}; in brackets {la}); `*`: |{lb} − {la}| > 2 SE of the difference\n")
    print("| v_im | " + " | ".join(cases) + " | " + " | ".join(f"ΔΘ {c}" for c in cases[1:]) + " |")
    print("|---" * (1 + len(cases) + len(cases) - 1) + "|")
    for v in vims:
        cells = []
        for c in cases:
            (m, s), (ma, sa) = tb[(v, c)], ta.get((v, c), (float("nan"), float("nan")))
            flag = "*" if abs(m - ma) > 2 * math.hypot(s, sa) else ""
            cells.append(f"{m:.2f} ± {s:.2f} ({ma:.2f}){flag}")
        for c in cases[1:]:
            d, s = delta(tb, v, c)
            da, sa = delta(ta, v, c) if (v, c) in ta else (float("nan"), float("nan"))
            flag = "*" if abs(d - da) > 2 * math.hypot(s, sa) else ""
            cells.append(f"{d:.2f} ± {s:.2f} ({da:.2f}){flag}")
        print(f"| {v:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
