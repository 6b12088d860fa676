#!/usr/bin/python3
"""Figures from the harness's CSV files (matplotlib, Debian's /usr/bin/python3).

usage: harness/plots.py table1 [DIR]     DIR/table1.csv + DIR/table1/*.png -> DIR/table1.png
       harness/plots.py memory [DIR]     DIR/memory.csv -> DIR/memory.png

DIR defaults to results/ beside this script. Files are written to a
temporary name first and renamed, so a failed plot leaves nothing behind.
"""
import csv
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
STEPS = ["initial", "reduction", "intensification", "refinement"]


def read_csv(path):
    with open(path, newline="") as f:
        rows = [line for line in f if not line.startswith("#")]
    return list(csv.DictReader(rows))


def save(fig, path):
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)
    print("wrote", path)


def table1(d):
    rows = read_csv(os.path.join(d, "table1.csv"))
    med = {(r["step"], r["method"]): float(r["median_s"]) for r in rows}
    err = {(r["step"], r["method"]): float(r["rmse"]) for r in rows}
    fig = plt.figure(figsize=(13, 12))
    grid = fig.add_gridspec(4, 4, height_ratios=[1, 1, 1, 0.8])
    for j, step in enumerate(STEPS):
        for i, (suffix, label) in enumerate([("vp", "virtual plane"), ("vp-error", "|vp - exact| x 16"), ("sb", "sample buffer")]):
            ax = fig.add_subplot(grid[i, j])
            ax.imshow(mpimg.imread(os.path.join(d, "table1", f"{step}-{suffix}.png")))
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_facecolor("black")
            if i == 0:
                ax.set_title(f"({'abcd'[j]}) {step}\nvp rmse {err[(step, 'vp')]:.4f}")
            if j == 0:
                ax.set_ylabel(label)
    ax = fig.add_subplot(grid[3, :])
    methods = ["vp", "sb", "sb-array", "exact"]
    width = 0.2
    for k, m in enumerate(methods):
        xs = [j + (k - 1.5) * width for j in range(len(STEPS))]
        ax.bar(xs, [1e3 * med[(s, m)] for s in STEPS], width, label=m)
    ax.set_xticks(range(len(STEPS)))
    ax.set_xticklabels(STEPS)
    ax.set_yscale("log")
    ax.set_ylabel("median ms")
    ax.legend(ncol=4)
    ax.set_title("time per step (log scale)")
    save(fig, os.path.join(d, "table1.png"))


def memory(d):
    rows = read_csv(os.path.join(d, "memory.csv"))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(15, 6), sharey=True)
    rates = sorted({int(r["rate"]) for r in rows})
    for i, k in enumerate(rates):
        sel = sorted((r for r in rows if int(r["rate"]) == k), key=lambda r: int(r["dz"]))
        dz = [int(r["dz"]) for r in sel]
        colour = f"C{i}"
        ax.plot(dz, [float(r["model_paper"]) for r in sel], "-", color=colour, label=f"K={k} model 1.5 K^2/dz")
        ax.plot(dz, [float(r["model_machine"]) for r in sel], ":", color=colour)
        ax.plot(dz, [float(r["ratio_faithful"]) for r in sel], "o", color=colour, label=f"K={k} faithful cells")
        ax.plot(dz, [float(r["ratio_compact"]) for r in sel], "x", color=colour, label=f"K={k} compact cells")
        bx.plot(dz, [float(r["model_paper"]) for r in sel], "-", color=colour, alpha=0.4)
        bx.plot(dz, [float(r["ratio_faithful_total"]) for r in sel], "o-", color=colour, label=f"K={k} faithful, all bytes")
        bx.plot(dz, [float(r["ratio_compact_total"]) for r in sel], "x--", color=colour, label=f"K={k} compact, all bytes")
        bx.plot(dz, [float(r["ratio_heap_faithful"]) for r in sel], "^:", color=colour, label=f"K={k} faithful, heap")
    for a in (ax, bx):
        a.set_xscale("log", base=2)
        a.set_yscale("log")
        a.set_xlabel("dz (samples per ray)")
        a.axhline(1.0, color="grey", lw=0.8)
        a.legend(fontsize=7, ncol=2)
    ax.set_ylabel("bytes of vp / bytes of sb")
    ax.set_title("cells against nodes (dotted: the model with this machine's sizeof)")
    bx.set_title("everything held (cells, sample records, index; nodes, heads) and the heap")
    save(fig, os.path.join(d, "memory.png"))


def main(argv):
    if len(argv) < 2 or argv[1] not in ("table1", "memory"):
        print(__doc__, file=sys.stderr)
        return 2
    d = argv[2] if len(argv) > 2 else os.path.join(HERE, "..", "results")
    try:
        {"table1": table1, "memory": memory}[argv[1]](d)
    except (OSError, KeyError, ValueError) as e:
        print(f"plots.py: error: {d}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
