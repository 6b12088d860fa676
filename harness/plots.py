#!/usr/bin/python3
"""Figures from the harness's CSV files (matplotlib, Debian's /usr/bin/python3).

usage: harness/plots.py table1 [DIR]     DIR/table1.csv + DIR/table1/*.png -> DIR/table1.png
       harness/plots.py memory [DIR]     DIR/memory.csv -> DIR/memory.png
       harness/plots.py error-time [DIR] DIR/error_time.csv -> DIR/error_time.png
       harness/plots.py scaling [DIR]    DIR/scaling.csv -> DIR/scaling.png
       harness/plots.py progressive [DIR] DIR/*/anytime.csv -> DIR/progressive.png
                                          (DIR defaults to results/progressive)
       harness/plots.py projection [DIR] DIR/frames.csv, DIR/table1.csv and images -> DIR/projection.png
                                          (DIR defaults to results/projection)
       harness/plots.py edits [DIR]      DIR/bench_edits.json (tests/bench/bench_edits) ->
                                          DIR/bench_edits.md and DIR/bench_edits.png
       harness/plots.py sampler [DIR]    DIR/bench_sampler.json (tests/bench/bench_sampler) ->
                                          DIR/bench_sampler.md and DIR/bench_sampler.png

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
    step_bars(fig.add_subplot(grid[3, :]), med, ["vp", "sb", "sb-array", "exact"], "time per step (log scale)")
    save(fig, os.path.join(d, "table1.png"))


def step_bars(ax, med, methods, title):
    """Median ms of each Table I step, one bar a method, log scale."""
    width = 0.8 / len(methods)
    for k, m in enumerate(methods):
        xs = [j + (k - (len(methods) - 1) / 2) * width for j in range(len(STEPS))]
        ax.bar(xs, [1e3 * med.get((s, m), float("nan")) for s in STEPS], width, label=m, color=COLOURS.get(m))
    ax.set_xticks(range(len(STEPS)))
    ax.set_xticklabels(STEPS)
    ax.set_yscale("log")
    ax.set_ylabel("median ms")
    ax.legend(ncol=len(methods))
    ax.set_title(title)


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


def error_time(d):
    rows = read_csv(os.path.join(d, "error_time.csv"))
    phantoms = list(dict.fromkeys(r["phantom"] for r in rows))
    cols = 3
    nrow = (len(phantoms) + cols - 1) // cols
    fig, axes = plt.subplots(nrow, cols, figsize=(6 * cols, 4.5 * nrow), squeeze=False)
    styles = {"exact": ("C3", "s"), "sb": ("C1", "^"), "sb-array": ("C2", "v"), "vp carry": ("C0", "o"), "vp paper": ("C4", "x")}
    for ax, ph in zip(axes.flat, phantoms):
        for label, (colour, marker) in styles.items():
            method, _, policy = label.partition(" ")
            sel = [r for r in rows if r["phantom"] == ph and r["method"] == method and (not policy or r["policy"] == policy)]
            sel = [r for r in sel if float(r["rmse"]) > 0]
            if not sel:
                continue
            ax.scatter([float(r["seconds"]) for r in sel], [float(r["rmse"]) for r in sel], c=colour, marker=marker,
                       s=18, alpha=0.6, label=label)
            front = sorted((r for r in sel if r["pareto"] == "1"), key=lambda r: float(r["seconds"]))
            ax.plot([float(r["seconds"]) for r in front], [float(r["rmse"]) for r in front], "-", color=colour, lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(ph)
        ax.set_xlabel("seconds (median)")
        ax.set_ylabel("rmse against the step-0.25 reference")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(phantoms):]:
        ax.axis("off")
    fig.suptitle("Error against run time; lines: each method's Pareto front")
    save(fig, os.path.join(d, "error_time.png"))


def log_slope(xs, ys):
    """Least-squares slope of log y against log x (positive points only); None if under two distinct x."""
    import math

    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y > 0]
    if len({x for x, _ in pts}) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sum((x - mx) ** 2 for x, _ in pts)


def scaling(d):
    from matplotlib.ticker import NullFormatter

    rows = read_csv(os.path.join(d, "scaling.csv"))
    for r in rows:
        r["voxels"] = 128 * 197 * 128 * int(r["scale"]) ** 3
    dz = [r for r in rows if r["sweep"] == "dz"]
    ks = [r for r in rows if r["sweep"] == "rate"]
    methods = [m for m in ["vp", "sb", "sb-array", "exact"] if any(r["method"] == m for r in rows)]
    colour = {m: f"C{i}" for i, m in enumerate(["vp", "sb", "sb-array", "exact"])}
    fig = plt.figure(figsize=(16, 12))
    grid = fig.add_gridspec(3, 4)

    def series(sel, step, method, key, value):
        pts = sorted((key(r), value(r)) for r in sel if r["step"] == step and r["method"] == method)
        return [p[0] for p in pts], [p[1] for p in pts]

    def label(method, xs, ys):
        s = log_slope(xs, ys)
        return method if s is None else f"{method} (slope {s:.2f})"

    for j, step in enumerate(STEPS):
        ax = fig.add_subplot(grid[0, j])
        for m in methods:
            xs, ys = series(dz, step, m, lambda r: r["voxels"], lambda r: float(r["median_s"]))
            if xs:
                ax.plot(xs, ys, "o-", color=colour[m], label=label(m, xs, ys))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("voxels (scale S: 3.2M S^3; dz = 64 S)")
        ax.set_title(f"({'abcd'[j]}) {step}: seconds against size")
        if j == 0:
            ax.set_ylabel("median seconds")
        if ax.lines:
            ax.legend(fontsize=7)
        bx = fig.add_subplot(grid[1, j])
        for m in methods:
            xs, ys = series(ks, step, m, lambda r: int(r["rate"]), lambda r: float(r["median_s"]))
            if m != "vp" and len(xs) == 1:  # exact does not depend on K: a reference line
                bx.axhline(ys[0], color=colour[m], ls="--", label=f"{m} (K-independent)")
            elif xs:
                bx.plot(xs, ys, "o-", color=colour[m], label=label(m, xs, ys))
        bx.set_xscale("log", base=2)
        bx.set_yscale("log")
        bx.set_xlabel("K (cells per pixel side), scale 1")
        bx.set_title(f"({'abcd'[j]}) {step}: seconds against K")
        if j == 0:
            bx.set_ylabel("median seconds")
        if bx.lines:
            bx.legend(fontsize=7)
    for col, (sel, key, xlabel, base) in enumerate(
        [(dz, lambda r: r["voxels"], "voxels", 10), (ks, lambda r: int(r["rate"]), "K, scale 1", 2)]
    ):
        cx = fig.add_subplot(grid[2, 2 * col : 2 * col + 2])
        for m in methods:
            for step, style in (("initial", "o-"), ("refinement", "x--")):
                xs, ys = series(sel, step, m, key, lambda r: float(r["bytes"]))
                if len(xs) > 1:
                    cx.plot(xs, ys, style, color=colour[m], label=label(f"{m} after {step}", xs, ys))
                elif xs and step == "initial":
                    cx.axhline(ys[0], color=colour[m], ls=":", label=f"{m} (one point)")
        cx.set_xscale("log", base=base)
        cx.set_yscale("log")
        cx.set_xlabel(xlabel)
        cx.set_ylabel("bytes held")
        cx.set_title(f"bytes against {'size' if col == 0 else 'K'}")
        if cx.lines:
            cx.legend(fontsize=7, ncol=2)
    for a in fig.axes:  # minor tick labels of log axes overlap
        a.xaxis.set_minor_formatter(NullFormatter())
        a.yaxis.set_minor_formatter(NullFormatter())
    fig.tight_layout()
    save(fig, os.path.join(d, "scaling.png"))


COLOURS = {"vp": "tab:blue", "sb": "tab:orange", "sb-array": "tab:green", "exact": "tab:red",
           "exact-l0": "tab:pink", "splat-vp": "tab:purple", "splat-exact": "tab:brown"}


def progressive(d):
    sets = []
    for name in sorted(os.listdir(d)):
        f = os.path.join(d, name, "anytime.csv")
        if os.path.isfile(f):
            sets.append((name, os.path.join(d, name)))
    if os.path.isfile(os.path.join(d, "anytime.csv")):
        sets.append((os.path.basename(os.path.normpath(d)), d))
    if not sets:
        raise ValueError("no anytime.csv in it or in its folders")
    # Top row against work time, bottom row against volume samples (run 0).
    fig, axes = plt.subplots(2, len(sets), figsize=(6.5 * len(sets), 9.2), squeeze=False)
    for col, (name, sub) in enumerate(sets):
        ax = axes[0][col]
        rows = read_csv(os.path.join(sub, "anytime.csv"))
        runs = {}
        for r in rows:
            runs.setdefault((r["method"], int(r["run"])), []).append(r)
        floor = 1e-4
        sx = axes[1][col]
        for (m, k), pts in sorted(runs.items()):
            if k != 0:
                continue
            sx.step([int(p["samples"]) / 1e6 for p in pts], [max(float(p["rmse"]), floor) for p in pts], where="post",
                    color=COLOURS.get(m, "gray"), lw=1.8, label=m)
        sx.axhline(0.01, color="black", lw=0.6, ls="--")
        sx.set_yscale("log")
        sx.set_xlabel("volume samples taken (millions)")
        sx.set_ylabel("rmse against exact level 0")
        sx.set_title(f"{name}: error against samples, run 0 (dashed: rmse 0.01)")
        sx.grid(True, which="both", alpha=0.3)
        sx.legend()
        for (m, k), pts in sorted(runs.items()):
            xs = [float(p["elapsed_s"]) for p in pts]
            ys = [max(float(p["rmse"]), floor) for p in pts]
            ax.step(xs, ys, where="post", color=COLOURS.get(m, "gray"), alpha=0.9 if k == 0 else 0.25,
                    lw=1.8 if k == 0 else 0.8, label=m if k == 0 else None)
            ends = [(x, y) for x, y, p in zip(xs, ys, pts) if p["pass_end"] == "1"]
            if k == 0 and pts[0].get("roi_rmse"):
                ax.step(xs, [max(float(p["roi_rmse"]), floor) for p in pts], where="post", ls="--",
                        color=COLOURS.get(m, "gray"), lw=1.4, label=f"{m}, region of interest")
            if k == 0:
                ax.plot([e[0] for e in ends], [e[1] for e in ends], "o", ms=4, color=COLOURS.get(m, "gray"))
            bounded = [(x, float(p["bound"])) for x, p in zip(xs, pts) if p.get("bound")]
            if k == 0 and bounded:
                ax.step([b[0] for b in bounded], [min(b[1], 1.0) for b in bounded], where="post", ls=":",
                        color=COLOURS.get(m, "gray"), lw=1.2, label=f"{m}, rmse bound")
        ax.set_yscale("log")
        ax.set_xlabel("work time (s)")
        ax.set_ylabel(f"rmse against exact level 0 (floored at {floor:g})")
        ax.set_title(f"{name}: anytime error, run 0 bold\n(dots: every pixel at the next level)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    save(fig, os.path.join(d, "progressive.png"))


def projection(d):
    frames = read_csv(os.path.join(d, "frames.csv"))
    fig = plt.figure(figsize=(14, 12))
    grid = fig.add_gridspec(3, len(frames), height_ratios=[1.5, 1.5, 1])
    for j, r in enumerate(frames):
        f = r["frame"]
        for i, (suffix, label) in enumerate([("", "one plane, frame"), ("-error", "|plane - exact splat| x 16")]):
            ax = fig.add_subplot(grid[i, j])
            ax.imshow(mpimg.imread(os.path.join(d, f"frame{f}{suffix}.png")), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"frame {f} x {f} cells: {r['width']} x {r['height']}\n"
                             f"rmse {float(r['rmse_same_points']):.4f} vs exact splat, same points\n"
                             f"rmse {float(r['rmse_direct']):.4f} vs exact splat at this size", fontsize=10)
            if j == 0:
                ax.set_ylabel(label)
    rows = read_csv(os.path.join(d, "table1.csv"))
    med = {(r["step"], r["method"]): float(r["median_s"]) for r in rows}
    step_bars(fig.add_subplot(grid[2, :]), med, ["vp", "exact", "splat-vp", "splat-exact"],
              "Table I steps, ray casting and splatting (log scale)")
    save(fig, os.path.join(d, "projection.png"))


def edits(d):
    import json
    with open(os.path.join(d, "bench_edits.json")) as f:
        data = json.load(f)
    steps = {"0": "reduction", "1": "intensification", "2": "refinement"}
    names = {"1": "vp", "2": "sb", "3": "sb-array"}
    rows = {}
    for b in data["benchmarks"]:
        if b.get("aggregate_name") != "median":
            continue
        _, m, k, step = b["run_name"].split("/")[:4]
        rows[(steps[step], int(k), names[m])] = (b["real_time"], b["ns/pixel"], b["pixels"])
    ctx = data["context"]
    md = ["# Microbenchmarks of the Table I edits", "",
          "`tests/bench/bench_edits` on the scale-1 sloth with the Table I regions: each step edits a fresh clone "
          "of the state before it (clone untimed), 15 iterations x 5 repetitions, medians. Touched pixels: pixels "
          "the edit changed or recomposited (vp counts only pixels whose counts changed). "
          f"Caches {'cold (64 MiB written between clone and edit)' if os.environ.get('VPLANE_BENCH_COLD') else 'as the clone leaves them'}. "
          f"Machine: {ctx.get('num_cpus')} CPUs at {ctx.get('mhz_per_cpu')} MHz, {ctx.get('date')}.", "",
          "| step | K | vp us | sb us | sb-array us | vp ns/pixel | sb ns/pixel | sb-array ns/pixel | (sb-vp)/vp | (sb-array-vp)/vp |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for step in steps.values():
        for k in sorted({k for (s_, k, _) in rows if s_ == step}):
            v, b, a = (rows.get((step, k, m)) for m in ("vp", "sb", "sb-array"))
            if not (v and b and a):
                continue
            md.append(f"| {step} | {k} | {v[0]:.4g} | {b[0]:.4g} | {a[0]:.4g} | {v[1]:.4g} | {b[1]:.4g} | {a[1]:.4g} | "
                      f"{100 * (b[0] - v[0]) / v[0]:.1f} % | {100 * (a[0] - v[0]) / v[0]:.1f} % |")
    tmp = os.path.join(d, "bench_edits.md.tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(md) + "\n")
    os.replace(tmp, os.path.join(d, "bench_edits.md"))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, step in zip(axes, steps.values()):
        for m in names.values():
            ks = sorted(k for (s_, k, mm) in rows if s_ == step and mm == m)
            ax.plot(ks, [rows[(step, k, m)][1] for k in ks], marker="o", label=m)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("K")
        ax.set_ylabel("ns per touched pixel")
        ax.set_title(step)
        ax.grid(alpha=0.3)
    axes[0].legend()
    save(fig, os.path.join(d, "bench_edits.png"))


def sampler(d):
    import json
    with open(os.path.join(d, "bench_sampler.json")) as f:
        data = json.load(f)
    rows = []
    for b in data["benchmarks"]:
        if b.get("aggregate_name") != "median":
            continue
        rows.append((b["label"], b["real_time"], b["ns/sample"], int(b["samples"])))
    ctx = data["context"]
    md = ["# Microbenchmark of the sampler", "",
          "`tests/bench/bench_sampler`: a whole first render (a new renderer each time) of the scale-1 sloth, "
          "ortho-z 128 x 197, one-voxel step, at the full level and at z/2, by exact and, on the same sampler, by vp "
          "(K = 8: what the plane's fill adds to the walk), 5 iterations x 3 repetitions, medians. ns per sample = wall time x threads / "
          "samples (positions interpolated and classified), so rows with 1 and 2 threads compare. *bricks*: shading "
          "from the gradient bricks; *six lookups*: the same sampler with `SceneOptions::gradient_bricks = false` "
          "(central differences of six trilinear lookups per shaded sample). "
          f"Machine: {ctx.get('num_cpus')} CPUs at {ctx.get('mhz_per_cpu')} MHz, {ctx.get('date')}.", "",
          "| render | ms | ns per sample | samples |", "|---|---:|---:|---:|"]
    for label, ms, ns, n in rows:
        md.append(f"| {label} | {ms:.4g} | {ns:.4g} | {n} |")
    tmp = os.path.join(d, "bench_sampler.md.tmp")
    with open(tmp, "w") as f:
        f.write("\n".join(md) + "\n")
    os.replace(tmp, os.path.join(d, "bench_sampler.md"))
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1))
    ax.barh([r[0] for r in rows][::-1], [r[2] for r in rows][::-1], color="tab:blue")
    ax.set_xlabel("ns per sample (wall time x threads / samples)")
    ax.grid(alpha=0.3, axis="x")
    save(fig, os.path.join(d, "bench_sampler.png"))


def main(argv):
    commands = {"table1": table1, "memory": memory, "error-time": error_time, "scaling": scaling,
                "progressive": progressive, "projection": projection, "edits": edits,
                "sampler": sampler}
    if len(argv) < 2 or argv[1] not in commands:
        print(__doc__, file=sys.stderr)
        return 2
    d = argv[2] if len(argv) > 2 else os.path.join(HERE, "..", "results")
    if len(argv) <= 2 and argv[1] in ("progressive", "projection"):
        d = os.path.join(d, argv[1])
    try:
        commands[argv[1]](d)
    except (OSError, KeyError, ValueError) as e:
        print(f"plots.py: error: {d}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
