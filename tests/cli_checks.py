#!/usr/bin/env python3
"""Checks of the harness's result files for tests/test_cli.sh.

  cli_checks.py protocol DIR RUNS   DIR/steps.csv and DIR/steps.md of `vplane protocol`
  cli_checks.py table1 DIR          DIR/table1.csv and DIR/table1.md of `vplane table1`

Prints the first problem found and exits 1, or exits 0 silently.
"""
import csv
import math
import sys

SB_BOUND = 0.5 / 255 + 2e-6  # 8-bit colours: half a step, plus float round-off


def median(v):
    v = sorted(v)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def md_rows(path):
    """The cells of every table row of a Markdown file, header rows included."""
    out = []
    for line in open(path):
        if line.startswith("|") and not line.startswith("|---"):
            out.append([c.strip() for c in line.strip().strip("|").split("|")])
    return out


def timing(r, where, runs):
    if int(r["runs"]) != runs:
        raise ValueError(f"{where}: {r['runs']} runs, expected {runs}")
    lo, med, hi = float(r["min_s"]), float(r["median_s"]), float(r["max_s"])
    if not (0 < lo <= med <= hi):
        raise ValueError(f"{where}: min {lo} <= median {med} <= max {hi} does not hold")


def accuracy(r, where):
    m, rmse, mx = r["method"], float(r["rmse"]), float(r["max_abs_error"])
    if not (0 <= rmse <= mx or (rmse == 0 and mx == 0)):
        raise ValueError(f"{where}: rmse {rmse} above max error {mx}")
    if m == "exact" and (rmse != 0 or mx != 0):
        raise ValueError(f"{where}: exact differs from itself ({rmse}, {mx})")
    if m in ("sb", "sb-array") and mx > SB_BOUND:
        raise ValueError(f"{where}: max error {mx} above the 8-bit bound {SB_BOUND}")
    if m == "vp":
        # Every pixel within the plane's own bound, and not trivially exact
        # (a plane of 8 x 8 cells rounds).
        if r["outside_bound"] != "0":
            raise ValueError(f"{where}: {r['outside_bound']} pixels outside the plane's bound")
        if not rmse > 0:
            raise ValueError(f"{where}: vp rmse {rmse}: a rounding plane cannot be exact here")


def protocol(d, runs):
    rs = rows(f"{d}/steps.csv")
    md = md_rows(f"{d}/steps.md")
    by_key = {(c[0], c[1]): c for c in md if len(c) >= 4}
    for r in rs:
        where = f"steps.csv {r['step']} {r['method']}"
        timing(r, where, runs)
        accuracy(r, where)
        cells = by_key.get((r["step"], r["method"]))
        if not cells:
            raise ValueError(f"steps.md has no row for {r['step']} {r['method']}")
        if cells[2] != r["median_s"]:
            raise ValueError(f"steps.md {r['step']} {r['method']}: median {cells[2]}, steps.csv {r['median_s']}")
    accel = [c for c in md if len(c) == 6 and c[0] in {r["step"] for r in rs}]
    check_acceleration(rs, accel, 1, 4, "steps.md")


def pct(cell):
    return float(cell.replace("%", "").strip())


def check_acceleration(rs, table, vp_col, pct_col, where):
    """(sb - vp) / vp in `table` (column pct_col, sb-array next to it) from the CSV medians."""
    med = {(r["step"], r["method"]): float(r["median_s"]) for r in rs}
    if not table:
        raise ValueError(f"{where}: no acceleration table")
    for c in table:
        step = c[0]
        vp = med[(step, "vp")]
        for k, m in enumerate(("sb", "sb-array")):
            want = 100 * (med[(step, m)] - vp) / vp
            if not pct_agrees(pct(c[pct_col + k]), want):
                raise ValueError(f"{where} {step}: ({m} - vp) / vp is {c[pct_col + k]}, the medians give {want:.4g} %")


def pct_agrees(got, want):
    """A percentage as the Markdown rounds it (one decimal or 4 significant
    digits, from seconds kept to 6 or more) against the one recomputed."""
    half_digit = 0.5 * 10 ** (math.floor(math.log10(max(abs(want), 1e-9))) - 3)
    return abs(got - want) <= 1.01 * max(half_digit, 0.05) + 1e-4 * abs(want)


def table1(d):
    rs = rows(f"{d}/table1.csv")
    for r in rs:
        where = f"table1.csv {r['step']} {r['method']}"
        timing(r, where, int(r["runs"]))
        accuracy(r, where)
    md = md_rows(f"{d}/table1.md")
    main = [c for c in md if len(c) == 11 and c[0] in ("initial", "reduction", "intensification", "refinement")]
    if len(main) != 4:
        raise ValueError(f"table1.md: {len(main)} of the 4 step rows")
    for c in main:
        # The paper's columns agree with themselves: (SB - VP) / VP from its seconds.
        vp, sb = float(c[1]), float(c[2])
        if abs(pct(c[3]) - 100 * (sb - vp) / vp) > 0.051:
            raise ValueError(f"table1.md {c[0]}: paper ratio {c[3]} against {vp} and {sb} s")
    # The ratios are medians of the ratios run by run (table1-runs.csv),
    # each run's methods timed back to back.
    per_run = {}
    for r in rows(f"{d}/table1-runs.csv"):
        per_run.setdefault((r["step"], r["method"]), []).append(float(r["seconds"]))
    for r in rs:
        if len(per_run.get((r["step"], r["method"]), [])) != int(r["runs"]):
            raise ValueError(f"table1-runs.csv {r['step']} {r['method']}: not {r['runs']} runs")
        if abs(median(per_run[(r["step"], r["method"])]) - float(r["median_s"])) > 1e-5 * float(r["median_s"]) + 1e-9:
            raise ValueError(f"table1-runs.csv {r['step']} {r['method']}: its median is not table1.csv's")
    for c in main:
        step = c[0]
        vp = per_run[(step, "vp")]
        for k, m in enumerate(("sb", "sb-array")):
            other = per_run[(step, m)]
            want = 100 * (median([o / v for o, v in zip(other, vp)]) - 1)
            if not pct_agrees(pct(c[8 + k]), want):
                raise ValueError(f"table1.md {step}: ({m} - vp) / vp is {c[8 + k]}, the runs give {want:.4g} %")


def main():
    try:
        if sys.argv[1] == "protocol":
            protocol(sys.argv[2], int(sys.argv[3]))
        elif sys.argv[1] == "table1":
            table1(sys.argv[2])
        else:
            raise ValueError(f"unknown check {sys.argv[1]}")
    except (ValueError, KeyError, IndexError, OSError) as e:
        print(f"{sys.argv[1]}: {e}")
        sys.exit(1)


if __name__ == "__main__":
    main()
