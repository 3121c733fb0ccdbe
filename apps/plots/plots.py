#!/usr/bin/env python3
"""Figures of a photocharge study folder: python3 plots.py STUDY_DIR.

Reads only the files the study wrote (emission/curves.csv, emission/switching.csv,
absorption.json, absorption-map.ply, sim/*/timeseries.csv, sweep/sweep.csv) and writes PNGs to
STUDY_DIR/figures/. Called by `photocharge run`; can be re-run by hand.
"""
import csv
import json
import math
import os
import sys

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from PIL import Image  # matplotlib's own dependency
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: F401
except ImportError as missing:  # exit status 3: no matplotlib here (the study says so and goes on)
    print("plots.py: %s" % missing, file=sys.stderr)
    sys.exit(3)

# plots.py STUDY_DIR: every figure of a study, into STUDY_DIR/figures (maps from STUDY_DIR/map, the
# field transport's rates from STUDY_DIR/electrons).
# plots.py STUDY_DIR --serve [--summary]: how `photocharge run` calls it, once the trace's and the
# emission's files are written: draws their figures at once (one process, beside the study's
# field and scenarios); then reads stdin: a line "scenario NAME" (sim/NAME is written) draws that
# closed loop at once, a line "go" draws the rest (the closed loops not drawn yet, the sweep, the
# photoelectrons); without it (stdin ends) it stops there.
# plots.py --map MAP_DIR FIG_DIR: the illumination maps of `photocharge map` only.
# plots.py --phase DIR FIG_DIR: the phase scan of `photocharge emission --phase-scan` only.
# plots.py --slice DIR FIG_DIR: a slice of `photocharge field --slice` (DIR/slice.json) only.
# plots.py --electrons DIR FIG_DIR: the rates of `photocharge electrons` (DIR/rates.csv) only.
# plots.py --optimize DIR FIG_DIR: the convergence of `photocharge optimize` (DIR/history.csv,
# DIR/optimize.json) only.
# plots.py --sensitivity DIR FIG_DIR: the Sobol indices of DIR/uncertainty.json only.
MAP_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--map"
PHASE_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--phase"
SLICE_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--slice"
ELECTRONS_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--electrons"
OPTIMIZE_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--optimize"
SENSITIVITY_ONLY = len(sys.argv) > 1 and sys.argv[1] == "--sensitivity"
if MAP_ONLY or PHASE_ONLY or SLICE_ONLY or ELECTRONS_ONLY or OPTIMIZE_ONLY or SENSITIVITY_ONLY:
    D = sys.argv[2]
    FIG = sys.argv[3] if len(sys.argv) > 3 else sys.argv[2]
else:
    D = sys.argv[1] if len(sys.argv) > 1 else "."
    FIG = os.path.join(D, "figures")
os.makedirs(FIG, exist_ok=True)
plt.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.grid": True, "grid.alpha": 0.3})


def read_csv(path):
    """The columns of a CSV file by name: float arrays when every field is a number (numpy's C
    parser), else lists of strings."""
    with open(path) as f:
        head = next(csv.reader([f.readline()]), [])
        try:
            a = np.loadtxt(f, delimiter=",", ndmin=2, dtype=float)
        except ValueError:
            a = None
    if a is not None and head and (a.size == 0 or a.shape[1] == len(head)):
        a = a.reshape(-1, len(head))
        return {h: a[:, i] for i, h in enumerate(head)}
    with open(path) as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    cols = {h: [] for h in head}
    for r in body:
        for h, v in zip(head, r):
            cols[h].append(v)
    return cols


def num(col):
    if isinstance(col, np.ndarray) and col.dtype.kind == "f":
        return col
    return np.array([float(v) if v not in ("", "nan") else np.nan for v in col])


def save(fig, name, tight=True, keep=False):
    """Writes through a temporary name and a rename: no half-written PNG is ever left behind.
    keep: the figure is a template that draws again (not closed)."""
    if tight:
        fig.tight_layout()
    tmp = os.path.join(FIG, "." + name + ".tmp.png")
    # Drawn by the canvas (savefig's pixels: the figure's dpi and facecolour), flattened onto white
    # and stored with a palette of 256 colours (no dithering: lines and text stay crisp; the colour
    # maps are 256 levels themselves): a third of an RGBA file's size, which is what the
    # self-contained report carries.
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    if rgba[..., 3].min() == 255:
        flat = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
    else:
        image = Image.fromarray(np.ascontiguousarray(rgba), "RGBA")
        flat = Image.alpha_composite(Image.new("RGBA", image.size, (255, 255, 255, 255)), image).convert("RGB")
    flat.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(tmp, format="PNG", compress_level=6)
    os.replace(tmp, os.path.join(FIG, name))
    if not keep:
        plt.close(fig)
    print("wrote", name)


# ---- Fig. 2: discharge curves per bias, both illuminations ----
def fig2():
    if not os.path.exists(os.path.join(D, "emission", "curves.csv")):  # a folder without that stage
        return
    c = read_csv(os.path.join(D, "emission", "curves.csv"))
    src = np.array(c["source"])
    bias, v, rate = num(c["bias_V"]), num(c["vtm_V"]), num(c["rate_e_per_s"])
    eq = json.load(open(os.path.join(D, "emission", "equilibria.json")))["equilibria"]
    sources = list(dict.fromkeys(src))
    fig, axes = plt.subplots(1, len(sources), figsize=(5.2 * len(sources), 4), squeeze=False)
    cmap = plt.get_cmap("coolwarm")
    biases = sorted(set(bias))
    for ax, s in zip(axes[0], sources):
        for i, b in enumerate(biases):
            m = (src == s) & (bias == b)
            ax.plot(v[m], rate[m], color=cmap(i / max(1, len(biases) - 1)), lw=1.2, label="%+g V" % b)
        for e in eq:
            if e["source"] == s and e["equilibrium_V"] is not None and e["stable"]:
                ax.plot(e["equilibrium_V"], 0, "ko", ms=3)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title("%s illumination: discharge curves" % s)
        ax.set_xlabel("TM potential V_TM (V)")
        ax.set_ylabel("net rate (e/s), + charges the TM positive")
        ax.legend(title="bias", fontsize=7, ncol=3)
    save(fig, "fig2_discharge_curves.png")


# ---- Figs. 3-4: switching principle from +2 V and -2 V ----
def fig34():
    if not os.path.exists(os.path.join(D, "emission", "switching.csv")):  # a folder without that stage
        return
    c = read_csv(os.path.join(D, "emission", "switching.csv"))
    src = np.array(c["source"])
    bias, v0, t, v = num(c["bias_V"]), num(c["v0_V"]), num(c["t_s"]), num(c["vtm_V"])
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4))
    for ax, start in zip(axes, (2.0, -2.0)):
        for s in dict.fromkeys(src):
            for b in sorted(set(bias)):
                m = (src == s) & (bias == b) & (v0 == start)
                if m.any():
                    ax.plot(t[m], v[m], lw=1.3, label="%s, bias %+g V" % (s, b))
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title("switching principle from V_TM = %+g V (seed Fig. %d)" % (start, 3 if start > 0 else 4))
        ax.set_xlabel("time (s)")
        ax.set_ylabel("TM potential (V)")
        ax.legend(fontsize=7)
    save(fig, "fig3_4_switching.png")


# ---- absorption bars ----
def absorption_bars():
    if not os.path.exists(os.path.join(D, "absorption.json")):  # a folder without that stage
        return
    a = json.load(open(os.path.join(D, "absorption.json")))
    srcs = a["sources"]
    names = [s["name"] for s in a["surfaces"]]
    tot = {n: sum(next(x["absorbed"] for x in s["surfaces"] if x["name"] == n) for s in srcs) for n in names}
    top = sorted(names, key=lambda n: -tot[n])[:18]
    fig, ax = plt.subplots(figsize=(10, 4.2))
    w = 0.8 / len(srcs)
    for i, s in enumerate(srcs):
        vals = [100 * next(x["absorbed"] for x in s["surfaces"] if x["name"] == n) for n in top]
        errs = [100 * next(x["stderr"] for x in s["surfaces"] if x["name"] == n) for n in top]
        ax.bar(np.arange(len(top)) + (i - (len(srcs) - 1) / 2) * w, vals, w, yerr=errs, label=s["name"])
    ax.set_xticks(np.arange(len(top)))
    ax.set_xticklabels(top, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("absorbed (% of the LED's power)")
    ax.set_title("per-surface absorption (18 largest)")
    ax.legend()
    save(fig, "absorption_bars.png")


# ---- illumination maps: walls and TM faces unfolded ----
def illumination_maps(mdir=None):
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Rectangle

    # Text readable on every colour of the map: dark letters with a light halo.
    halo = [patheffects.withStroke(linewidth=1.6, foreground="white")]

    mdir = mdir or os.path.join(D, "map")
    if not os.path.exists(os.path.join(mdir, "map.json")):
        return
    meta = json.load(open(os.path.join(mdir, "map.json")))
    dens = np.load(os.path.join(mdir, "density.npy"))
    err = np.load(os.path.join(mdir, "stderr.npy"))
    h = meta["cell_mm"]
    panels = meta["panels"]
    sheets = list(dict.fromkeys(p["sheet"] for p in panels if p["nu"] > 0))
    titles = {"housing": "housing walls, unfolded (-z in the middle, x right, y up)",
              "test_mass": "TM faces, unfolded (-z in the middle, x right, y up)", "surfaces": "surfaces, each in its own plane"}
    # One figure for every row and scale: the panels, outlines, labels and axes are the same in
    # all of them; only the images' data and norm, the axis spots and the title change (building
    # and laying out the figure again for each is most of a map's cost).
    cmap = plt.get_cmap("viridis").copy()
    cmap.set_bad("0.88")  # nothing absorbed there
    fig, axes = plt.subplots(1, len(sheets), figsize=(6.6 * len(sheets) + 1.2, 5.6), squeeze=False, layout="constrained")
    images = []  # (image, its panel's cells)
    for ax, sh in zip(axes[0], sheets):
        lo = [1e300, 1e300]
        hi = [-1e300, -1e300]
        for k, p in enumerate(panels):
            if p["sheet"] != sh or p["nu"] == 0:
                continue
            ext = (p["u0_mm"], p["u0_mm"] + p["nu"] * h, p["v0_mm"], p["v0_mm"] + p["nv"] * h)
            im = ax.imshow(np.zeros((p["nv"], p["nu"])), origin="lower", extent=ext, cmap=cmap, interpolation="nearest")
            images.append((im, p))
            ax.add_patch(Rectangle((ext[0], ext[2]), ext[1] - ext[0], ext[3] - ext[2], fill=False, lw=0.6, ec="0.4"))
            ax.text(ext[0] + 1.0, ext[3] - 1.0, p["name"], ha="left", va="top", fontsize=8, color="0.15", path_effects=halo)
            lo = [min(lo[0], ext[0]), min(lo[1], ext[2])]
            hi = [max(hi[0], ext[1]), max(hi[1], ext[3])]
        segs = []
        extent = {}  # (surface, panel) -> its outline's width and height (mm)
        for o in meta["outlines"]:
            if panels[o["panel"]]["sheet"] == sh:
                segs += [((a, b), (c, dd)) for a, b, c, dd in o["segments"]]
                if o["segments"]:
                    us = [x for a, b, c, dd in o["segments"] for x in (a, c)]
                    vs = [y for a, b, c, dd in o["segments"] for y in (b, dd)]
                    extent[(o["surface"], o["panel"])] = (max(us) - min(us), max(vs) - min(vs))
        ax.add_collection(LineCollection(segs, colors="0.45", linewidths=0.3))
        for lab in meta["labels"]:
            if panels[lab["panel"]]["sheet"] == sh and lab["electrode"] not in ("", "ground"):
                # 8 pt, along the electrode's longer side (a tall, narrow electrode's name upright).
                w, hgt = extent.get((lab["surface"], lab["panel"]), (1.0, 0.0))
                ax.text(lab["u_mm"], lab["v_mm"], lab["surface"], ha="center", va="center", fontsize=8, color="k",
                        rotation=90 if hgt > 1.5 * w else 0, path_effects=halo)
        ax.set_xlim(lo[0] - 2, hi[0] + 2)
        ax.set_ylim(lo[1] - 2, hi[1] + 5)
        ax.set_aspect("equal")
        ax.set_xlabel("unfolded u (mm)")
        ax.set_ylabel("unfolded v (mm)")
        ax.set_title(titles.get(sh, sh), fontsize=9)
        ax.grid(False)
    bar = None
    start = None
    spots = []  # the artists of the current row's source axes
    for row, name in enumerate(meta["rows"]):
        d, e = dens[row], err[row]
        vmax = float(d.max()) if d.size and d.max() > 0 else 1.0
        lit = d > 0.01 * vmax
        rel = np.median(e[lit] / d[lit]) if np.any(lit) else float("nan")
        for artist in spots:
            artist.remove()
        spots = []
        for ax, sh in zip(axes[0], sheets):
            for sp in meta["spots"]:
                if sp.get("panel") is None or panels[sp["panel"]]["sheet"] != sh:
                    continue
                if name not in ("total", sp["source"]):
                    continue
                # A ring around the axis' spot (the spot itself stays visible), the label beside it.
                spots += ax.plot(sp["u_mm"], sp["v_mm"], "o", ms=16, mfc="none", mec="red", mew=1.0)
                spots.append(ax.annotate(sp["source"] + " axis", (sp["u_mm"], sp["v_mm"]), xytext=(10, 10),
                                         textcoords="offset points", color="red", fontsize=8, path_effects=halo))
        for scale in ("log", "linear"):
            norm = LogNorm(vmin=vmax * 1e-5, vmax=vmax) if scale == "log" else Normalize(0, vmax)
            for im, p in images:
                z = d[p["first_cell"]: p["first_cell"] + p["nu"] * p["nv"]].reshape(p["nu"], p["nv"]).T
                im.set_data(np.where(z > 0, z, np.nan) if scale == "log" else z)
                im.set_norm(norm)
            if images and bar is None:
                bar = fig.colorbar(images[-1][0], ax=axes[0].tolist(), shrink=0.9,
                                   label="absorbed power density (W/m² per W emitted)")
            elif bar is not None:
                bar.update_normal(images[-1][0])
            # The layout engine iterates from the axes' positions: each figure starts from those a
            # new figure has, so that it is laid out (to the pixel) as a new one would be.
            if start is None:
                start = [(a, a.get_position(original=True), a.get_position()) for a in fig.axes]
            for a, original, active in start:
                a._set_position(original, which="original")
                a._set_position(active, which="active")
            what = "all sources, equal emitted power" if name == "total" else name
            fig.suptitle("%s — %s scale; %.3g mm cells; statistical error: median %.2g %% per cell above 1 %% of the peak"
                         % (what, scale, h, 100 * rel), fontsize=9)
            save(fig, "map_%s%s.png" % (name, "" if scale == "log" else "_linear"), tight=False, keep=True)
    plt.close(fig)


# ---- closed loop per scenario (seed Figs. 6, 8, 9) ----
def envelope(x, y, columns=1500):
    """The points of a long, noisy series that a plot `columns` pixels wide can show: in every run
    of k consecutive samples its minimum and its maximum, in time order (k chosen so that there are
    about `columns` runs). The drawn line covers the same pixels as the full series; drawing it is
    several times cheaper. A run whose samples are all nan gives nan (a diverged loop's tail stays
    a gap). Short series come back unchanged."""
    n = len(y)
    k = n // columns
    if k < 3:
        return x, y
    m = (n // k) * k
    ys = y[:m].reshape(-1, k)
    finite = ~np.isnan(ys)
    lo = np.where(finite, ys, np.inf).argmin(axis=1)
    hi = np.where(finite, ys, -np.inf).argmax(axis=1)
    base = np.arange(ys.shape[0]) * k
    idx = np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1) + base[:, None]
    empty = ~finite.any(axis=1)
    idx = np.concatenate([idx.ravel(), np.arange(m, n)])
    yy = y[idx].copy()
    yy[np.concatenate([np.repeat(empty, 2), np.zeros(n - m, dtype=bool)])] = np.nan
    return x[idx], yy


def scenario_names(sim="sim"):
    simdir = os.path.join(D, sim)
    return sorted(os.listdir(simdir)) if os.path.isdir(simdir) else []


def closed_loop(names=None, field=False):
    """The closed loop of each scenario: sim/NAME -> closed_loop_NAME.png, or with field the same
    scenario on the field plant, sim-field/NAME -> closed_loop_field_NAME.png."""
    sim = "sim-field" if field else "sim"
    simdir = os.path.join(D, sim)
    if not os.path.isdir(simdir):
        return
    for name in (scenario_names(sim) if names is None else names):
        path = os.path.join(simdir, name, "timeseries.csv")
        if not os.path.exists(path):
            continue
        c = read_csv(path)
        t, ref = num(c["t_s"]), num(c["reference_mV"])
        ctrls = [h[:-len(".vtm_mV")] for h in c if h.endswith(".vtm_mV")]
        # A loop that diverged is labelled with the time (its series are nan from then on).
        legend_name = {k: k for k in ctrls}
        mpath = os.path.join(simdir, name, "metrics.json")
        if os.path.exists(mpath):
            with open(mpath) as f:
                for m in json.load(f).get("controllers", []):
                    if m.get("diverged_at_s") is not None and m["name"] in legend_name:
                        legend_name[m["name"]] = "%s (diverged at %.3g s)" % (m["name"], m["diverged_at_s"])
        fig, ax, axz_pair, axe = _closed_loop_template()
        ax.plot(t, ref, "--", color="purple", lw=1, label="reference")
        for k in ctrls:
            ax.plot(*envelope(t, num(c[k + ".vtm_mV"])), lw=0.9, label=legend_name[k])
        ax.set_title("%s: closed-loop response%s" % (name, " (field plant)" if field else ""))
        ax.set_xlabel("time (s)")
        ax.set_ylabel("TM potential (mV)")
        ax.legend(fontsize=7, ncol=len(ctrls) + 1)
        # Magnified rising and falling edges: the first -14 -> -12 step and the -10 -> -14 step.
        steps = np.nonzero(np.diff(ref) != 0)[0]
        rising = next((s for s in steps if ref[s + 1] > ref[s]), None)
        falling = next((s for s in steps if ref[s + 1] < ref[s]), None)
        for col, (s, label) in enumerate(((rising, "rising edge"), (falling, "falling edge"))):
            axz = axz_pair[col]
            if s is not None:
                m = (t >= t[s] - 5) & (t <= t[s] + 60)
                axz.plot(t[m], ref[m], "--", color="purple", lw=1)
                for k in ctrls:
                    axz.plot(t[m], num(c[k + ".vtm_mV"])[m], lw=1)
            axz.set_title("magnified " + label)
            axz.set_xlabel("time (s)")
            axz.set_ylabel("mV")
        for k in ctrls:
            axe.plot(*envelope(t, num(c[k + ".error_mV"])), lw=0.7, label=legend_name[k])
        axe.axhline(0.1, color="k", lw=0.5, ls=":")
        axe.axhline(-0.1, color="k", lw=0.5, ls=":")
        axe.set_title("tracking error (symlog, linear within 1e-3 mV; dotted: +-0.1 mV)")
        axe.set_xlabel("time (s)")
        axe.set_ylabel("reference - V_TM (mV)")
        axe.legend(fontsize=7, ncol=len(ctrls))
        save(fig, ("closed_loop_field_%s.png" if field else "closed_loop_%s.png") % name, tight=False, keep=True)


_CLOSED_LOOP = []


def _closed_loop_template():
    """The closed-loop figure, built once per process and emptied for every scenario: its axes,
    scales, margins and the renderer's text caches serve every scenario's figure (building them
    is most of a figure's cost). Emptied, it draws exactly what a new figure would."""
    if not _CLOSED_LOOP:
        fig = plt.figure(figsize=(11, 7))
        gs = fig.add_gridspec(3, 2, height_ratios=[1.3, 1, 1.2])
        top = fig.add_subplot(gs[0, :])
        axz = (fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1]))
        axe = fig.add_subplot(gs[2, :])
        axe.set_yscale("symlog", linthresh=1e-3)
        # Fixed margins for this fixed layout (tight_layout would measure every tick label first:
        # half of the figure's cost).
        fig.subplots_adjust(left=0.075, right=0.985, bottom=0.065, top=0.965, hspace=0.5, wspace=0.16)
        _CLOSED_LOOP.extend([fig, top, axz, axe])
    fig, ax, axz, axe = _CLOSED_LOOP
    for a in (ax, axz[0], axz[1], axe):
        for line in list(a.lines):
            line.remove()
        if a.get_legend() is not None:
            a.get_legend().remove()
        a.set_prop_cycle(None)
        a.relim()
        a.autoscale(True)
    return fig, ax, axz, axe


# ---- Fig. 7: parameter variation signals ----
def fig7():
    for name in ("variation", "sensor-variation"):
        path = os.path.join(D, "sim", name, "timeseries.csv")
        if os.path.exists(path):
            break
    else:
        return
    c = read_csv(path)
    t = num(c["t_s"])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    axes[0].step(t, num(c["charging_e_per_s"]), where="post")
    axes[0].set_yscale("log")
    axes[0].set_title("(a) environment charging rate")
    axes[0].set_ylabel("e/s")
    axes[1].plot(t, num(c["uv_power"]))
    axes[1].set_title("(b) UV LED output (ageing)")
    axes[1].set_ylabel("fraction of initial")
    axes[2].plot(t, num(c["quantum_yield"]))
    axes[2].set_title("(c) quantum yield (drift)")
    axes[2].set_ylabel("fraction of initial")
    for ax in axes:
        ax.set_xlabel("time (s)")
    save(fig, "fig7_variation.png")


# ---- sweep ----
def _axis_values(col):
    """Numbers where every value is one, else the values as categories (index positions)."""
    try:
        return np.array([float(v) for v in col]), None
    except ValueError:
        return np.arange(len(col), dtype=float), list(col)


def _sweep_panels(axes, c, rows, xname):
    x, cats = _axis_values([c[xname][i] for i in rows])
    for h in c:
        if h.endswith(".tm_absorbed"):
            src = h[: -len(".tm_absorbed")]
            y = 100 * num([c[h][i] for i in rows])
            e = 100 * num([c.get(src + ".tm_stderr", [""] * len(c[h]))[i] for i in rows])
            axes[0].errorbar(x, y, yerr=e, fmt="o-", ms=3, capsize=2, label=src + " on TM")
            yh = 100 * num([c[src + ".housing_absorbed"][i] for i in rows])
            axes[0].plot(x, yh, "s--", ms=3, label=src + " on housing")
    axes[0].set_ylabel("absorbed (% of emitted)")
    axes[0].legend(fontsize=7)
    axes[1].plot(x, num([c["rho_pos_mV_per_s"][i] for i in rows]), "o-", ms=3, label="rho+ (charging mode)")
    axes[1].plot(x, num([c["rho_neg_mV_per_s"][i] for i in rows]), "o-", ms=3, label="rho- (discharging mode)")
    # The field plant's rho beside the planar one's, with its Monte Carlo errors.
    for key, colour, label in (("rho_pos", "C0", "field rho+"), ("rho_neg", "C1", "field rho-")):
        col = "field.%s_mV_per_s" % key
        if col in c:
            y = num([c[col][i] for i in rows])
            e = num([c.get("field.%s_stderr_mV_per_s" % key, [""] * len(c[col]))[i] for i in rows])
            axes[1].errorbar(x, y, yerr=np.where(np.isfinite(e), e, 0), fmt="s--", ms=3, capsize=2, color=colour, label=label + " (field plant)")
    # Where the switching principle picks another mode, say so on the curve.
    for i, r in enumerate(rows):
        if i and (c["charging_mode_source"][r] != c["charging_mode_source"][rows[i - 1]]
                  or c["charging_mode_bias_V"][r] != c["charging_mode_bias_V"][rows[i - 1]]):
            axes[1].axvline(x[i], color="0.6", lw=0.8, ls=":")
            axes[1].annotate("charging: %s %s V" % (c["charging_mode_source"][r], c["charging_mode_bias_V"][r]),
                             (x[i], 0.95), xycoords=("data", "axes fraction"), fontsize=6, rotation=90, va="top")
    rates = np.r_[num([c["rho_pos_mV_per_s"][i] for i in rows]), num([c["rho_neg_mV_per_s"][i] for i in rows]),
                  num([c.get("field.rho_pos_mV_per_s", [""] * len(c["rho_pos_mV_per_s"]))[i] for i in rows]),
                  num([c.get("field.rho_neg_mV_per_s", [""] * len(c["rho_pos_mV_per_s"]))[i] for i in rows])]
    rates = rates[np.isfinite(rates) & (rates > 0)]
    if rates.size and rates.max() > 100 * rates.min():
        axes[1].set_yscale("log")
    axes[1].set_ylabel("actuator rate (mV/s)")
    axes[1].legend(fontsize=7)
    plotted = False
    for h in c:
        if h.endswith(".steady_error_max_mV"):
            ctrl = h[: -len(".steady_error_max_mV")]
            y = num([c[h][i] for i in rows])
            div = num([c.get(ctrl + ".diverged_at_s", [""] * len(c[h]))[i] for i in rows])
            y[np.isfinite(div)] = np.nan
            line, = axes[2].semilogy(x, y, "o-", ms=3, label=ctrl)
            plotted = True
            # The best point under this criterion (sweep.csv best_for), a star in the line's colour.
            best = [i for i, r in enumerate(rows) if h in c.get("best_for", [""] * len(c[h]))[r].split(";")]
            if best:
                axes[2].plot(x[best], y[best], "*", ms=11, color=line.get_color(), mec="k", mew=0.5,
                             label=ctrl + " best" if len(best) < len(rows) else None)
            if np.any(np.isfinite(div)):
                axes[2].plot(x[np.isfinite(div)], np.full(np.sum(np.isfinite(div)), np.nanmax(np.r_[y[np.isfinite(y)], 1.0]) * 3),
                             "x", color="C3", label=ctrl + " diverged")
    axes[2].set_ylabel("steady max |error| (mV)")
    req = [v for v in c.get("requirement_mV", []) if v]
    if plotted and req:
        axes[2].axhline(float(req[0]), color="k", lw=0.8, ls="--", label="requirement %s mV" % req[0])
    if plotted:
        axes[2].legend(fontsize=7)
    else:
        axes[2].text(0.5, 0.5, "no closed loop in this sweep", ha="center", transform=axes[2].transAxes)
    # Each mode's nearest stable equilibrium (PLANT.json's modes, one per source and bias sign).
    for h in c:
        for tag, sign in ((".eq_pos_bias_V", "+"), (".eq_neg_bias_V", "-")):
            if h.endswith(tag):
                y = num([c[h][i] for i in rows])
                axes[3].plot(x, y, "o-" if sign == "+" else "s--", ms=3, label="%s, bias %s" % (h[: -len(tag)], sign))
    axes[3].axhline(0, color="k", lw=0.6)
    axes[3].set_ylabel("equilibrium potential (V)")
    axes[3].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel(xname)
        if cats:
            ax.set_xticks(x)
            ax.set_xticklabels(cats, rotation=30, fontsize=7)


def _sweep_heatmaps(c, p1, p2):
    v1 = list(dict.fromkeys(c[p1]))
    v2 = list(dict.fromkeys(c[p2]))
    shown = [h for h in c if h.endswith(".tm_absorbed")][:2] + ["rho_pos_mV_per_s", "rho_neg_mV_per_s"]
    shown += [h for h in c if h.endswith(".steady_error_max_mV")]
    n = len(shown)
    cols = min(3, n)
    rows_ = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows_, cols, figsize=(4.2 * cols, 3.4 * rows_), squeeze=False)
    for k, h in enumerate(shown):
        ax = axes[k // cols][k % cols]
        z = np.full((len(v1), len(v2)), np.nan)
        for i in range(len(c[p1])):
            try:
                z[v1.index(c[p1][i]), v2.index(c[p2][i])] = float(c[h][i]) if c[h][i] else np.nan
            except ValueError:
                pass
        logc = h.endswith("_mV") and np.nanmin(z) > 0 if np.any(np.isfinite(z)) else False
        if h.endswith(".tm_absorbed"):
            z = 100 * z
        im = ax.imshow(np.log10(z) if logc else z, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(v2)))
        ax.set_xticklabels(v2, rotation=30, fontsize=7)
        ax.set_yticks(range(len(v1)))
        ax.set_yticklabels(v1, fontsize=7)
        ax.set_xlabel(p2)
        ax.set_ylabel(p1)
        title = {"rho_pos_mV_per_s": "rho+ (mV/s)", "rho_neg_mV_per_s": "rho- (mV/s)"}.get(h, h)
        if h.endswith(".tm_absorbed"):
            title = h.replace(".tm_absorbed", " on TM (%)")
        title = title.replace(".steady_error_max_mV", " steady max error (mV)")
        if logc:
            title = "log10 " + title
        ax.set_title(title, fontsize=8)
        ax.grid(False)
        zz = np.log10(z) if logc else z
        lo, hi = (np.nanmin(zz), np.nanmax(zz)) if np.any(np.isfinite(zz)) else (0, 1)
        for i in range(len(v1)):
            for j in range(len(v2)):
                if np.isfinite(z[i, j]):
                    bright = hi > lo and (zz[i, j] - lo) / (hi - lo) > 0.6
                    ax.text(j, i, "%.3g" % z[i, j], ha="center", va="center", fontsize=6, color="k" if bright else "w")
        # A controller's error panel: a frame around the cells that meet the requirement, a star
        # on the best (sweep.csv meets_requirement and best_for).
        if h.endswith(".steady_error_max_mV"):
            ctrl = h[: -len(".steady_error_max_mV")]
            meets = c.get(ctrl + ".meets_requirement", [""] * len(c[p1]))
            best = c.get("best_for", [""] * len(c[p1]))
            for i in range(len(c[p1])):
                a, b = v1.index(c[p1][i]), v2.index(c[p2][i])
                if meets[i] == "yes":
                    ax.add_patch(plt.Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, ec="white", lw=1.6))
                if h in best[i].split(";"):
                    ax.plot(b, a - 0.3, "*", ms=9, color="gold", mec="k", mew=0.5)
            title += " (frame: meets; star: best)"
            ax.set_title(title, fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.85)
    for k in range(n, rows_ * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle(_sweep_title(c), fontsize=9)
    save(fig, "sweep.png")


def _sweep_title(c):
    """The closed loop the points ran: scenario, duration and requirement (sweep.csv)."""
    scen = sorted({v for v in c.get("scenario", []) if v})
    if not scen:
        return "sweep: no closed loop at its points"
    dur = sorted({v for v in c.get("duration_s", []) if v})
    req = sorted({v for v in c.get("requirement_mV", []) if v})
    return "closed loop: %s, %s s; requirement: steady max error <= %s mV" % (", ".join(scen), ", ".join(dur) or "-", ", ".join(req) or "-")


def sweep():
    path = os.path.join(D, "sweep", "sweep.csv")
    if not os.path.exists(path):
        return
    c = read_csv(path)
    head = list(c)
    params = head[1:head.index("trace")]
    npts = len(c["point"])
    full = [p for p in params if all(v != "" for v in c[p])]
    # Heat maps for a full two-parameter grid; zipped values (pairs, not a grid) are lines.
    pairs = set(zip(*(c[p] for p in params))) if len(params) == 2 else set()
    if (len(params) == 2 and len(full) == 2 and len(set(c[params[0]])) > 1 and len(set(c[params[1]])) > 1
            and len(pairs) == len(set(c[params[0]])) * len(set(c[params[1]]))):
        _sweep_heatmaps(c, params[0], params[1])
        return
    # One row of panels per parameter, over the points that set it (a grid of more than two
    # parameters: against the first that varies, the others shown in the title).
    groups = []
    for p in params:
        rows = [i for i in range(npts) if c[p][i] != ""]
        if rows:
            groups.append((p, rows))
    if len(groups) > 1 and all(len(r) == npts for _, r in groups):
        groups = [(groups[0][0], list(range(npts)))]
    fig, axes = plt.subplots(len(groups), 4, figsize=(17, 3.6 * len(groups)), squeeze=False)
    for (p, rows), ax in zip(groups, axes):
        _sweep_panels(ax, c, rows, p)
    fig.suptitle(_sweep_title(c), fontsize=9)
    save(fig, "sweep.png")


def phase_scan():
    """Rate at V_TM = 0 and the stable equilibrium nearest 0 V against the pulse's drive phase."""
    path = os.path.join(D, "phase_scan.csv")
    if not os.path.exists(path):
        return
    c = read_csv(path)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    keys = []
    for s, b in zip(c["source"], c["bias_V"]):
        if (s, b) not in keys:
            keys.append((s, b))
    for k, (s, b) in enumerate(keys):
        rows = [i for i in range(len(c["source"])) if c["source"][i] == s and c["bias_V"][i] == b]
        rows.append(rows[0])  # the cycle closes: 360 deg is 0 deg
        ph = num([c["phase_deg"][i] for i in rows])
        ph[-1] = 360.0
        col = "C%d" % (k % 10)
        lab = "%s, bias %+g V" % (s, float(b))
        a1.plot(ph, num([c["rate_at_0V_e_per_s"][i] for i in rows]), "o-", ms=3, color=col, label=lab)
        a2.plot(ph, num([c["equilibrium_V"][i] for i in rows]), "o-", ms=3, color=col, label=lab)
        ce = num([c["continuous_equilibrium_V"][rows[0]]])[0]
        if np.isfinite(ce):
            a2.axhline(ce, color=col, ls="--", lw=0.8)
    duty = float(c["duty"][0])
    a1.axhline(0, color="k", lw=0.6)
    a1.set_xlabel("pulse start: injection drive phase (deg)")
    a1.set_ylabel("net electrons leaving the TM at V_TM = 0 (e/s)")
    a1.set_title("rate, LED lit for %.0f %% of each cycle" % (100 * duty))
    a2.set_xlabel("pulse start: injection drive phase (deg)")
    a2.set_ylabel("stable equilibrium nearest 0 V (V)")
    a2.set_title("equilibrium (dashed: continuous light)")
    for a in (a1, a2):
        a.set_xlim(0, 360)
        a.set_xticks(range(0, 361, 60))
    a1.legend(fontsize=7)
    save(fig, "phase_scan.png")


# ---- a slice of the field: the potential and |E| of one mode, the surfaces' traces ----
def field_slice():
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm, TwoSlopeNorm

    meta = json.load(open(os.path.join(D, "slice.json")))
    phi = np.load(os.path.join(D, "slice_phi.npy"))
    emag = np.load(os.path.join(D, "slice_E.npy"))
    h = meta["cell_mm"]
    ext = (meta["u0_mm"], meta["u0_mm"] + meta["nu"] * h, meta["v0_mm"], meta["v0_mm"] + meta["nv"] * h)
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 5.6), layout="constrained")
    lim = float(np.nanmax(np.abs(phi))) if np.any(np.isfinite(phi)) else 1.0
    lim = lim if lim > 0 else 1.0
    cmap = plt.get_cmap("RdBu_r").copy()
    cmap.set_bad("0.85")
    im = axes[0].imshow(phi, origin="lower", extent=ext, cmap=cmap, norm=TwoSlopeNorm(0.0, -lim, lim), interpolation="nearest")
    u = ext[0] + h * (np.arange(meta["nu"]) + 0.5)
    v = ext[2] + h * (np.arange(meta["nv"]) + 0.5)
    if np.any(np.isfinite(phi)):
        axes[0].contour(u, v, phi, levels=np.linspace(-lim, lim, 21), colors="k", linewidths=0.3)
    fig.colorbar(im, ax=axes[0], shrink=0.85, label="potential (V)")
    e = np.where(emag > 0, emag, np.nan)
    cmap2 = plt.get_cmap("magma").copy()
    cmap2.set_bad("0.85")
    top = float(np.nanmax(e)) if np.any(np.isfinite(e)) else 1.0
    im2 = axes[1].imshow(e, origin="lower", extent=ext, cmap=cmap2, norm=LogNorm(vmin=top * 1e-4, vmax=top), interpolation="nearest")
    fig.colorbar(im2, ax=axes[1], shrink=0.85, label="|E| (V/m)")
    colours = {"test_mass": "k", "ground": "0.55", "cap": "tab:green", "bias_pos": "tab:red", "bias_neg": "tab:blue",
               "injection": "tab:orange", "sensing": "tab:purple"}
    for ax in axes:
        for role, colour in colours.items():
            segs = [((a, b), (c, d)) for sg in meta["segments"] if sg["role"] == role for a, b, c, d in [sg["mm"]]]
            if segs:
                lw = 0.6 if role in ("ground", "test_mass") else 1.6
                ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw, label=role.replace("_", " ")))
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_aspect("equal")
        ax.set_xlabel(meta["u_axis"] + " (mm)")
        ax.set_ylabel(meta["v_axis"] + " (mm)")
        ax.grid(False)
    axes[1].legend(fontsize=7, loc="upper right", framealpha=0.85)
    axes[0].set_title("potential", fontsize=9)
    axes[1].set_title("|E| (log scale)", fontsize=9)
    fig.suptitle("slice %s = %g mm: TM at %g V, bias electrodes at ±%g V, all other conductors at 0 V (P%d finite elements)"
                 % (meta["axis"], meta["value_mm"], meta["vtm_V"], meta["bias_V"], meta["order"]), fontsize=9)
    save(fig, "slice.png", tight=False)


def electron_rates(d=None, name="rates.png"):
    """The TM's net charging rate against V_TM per mode: traced through the field (with its
    standard error as a band) and the planar model's, one panel per source."""
    d = d or D
    c = read_csv(os.path.join(d, "rates.csv"))
    if not c["mode"]:
        return
    sources = list(dict.fromkeys(c["source"]))
    fig, axes = plt.subplots(1, len(sources), figsize=(4.2 * len(sources), 3.4), squeeze=False)
    v, r, e, p = num(c["vtm_V"]), num(c["rate_e_per_s"]), num(c["stderr_e_per_s"]), num(c["planar_field_couplings_rate_e_per_s"])
    for ax, src in zip(axes[0], sources):
        for mode, colour in ((src + " +", "tab:red"), (src + " -", "tab:blue")):
            k = np.array([m == mode for m in c["mode"]])
            if not k.any():
                continue
            bias = float(c["bias_V"][int(np.argmax(k))])
            ax.plot(v[k], r[k], color=colour, lw=1.4, label="field, bias %+g V" % bias)
            ax.fill_between(v[k], r[k] - 2 * e[k], r[k] + 2 * e[k], color=colour, alpha=0.25, lw=0)
            ax.plot(v[k], p[k], color=colour, lw=1.0, ls="--", label="planar, bias %+g V" % bias)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(src, fontsize=9)
        ax.set_xlabel("V_TM (V)")
        ax.set_ylabel("net TM charging rate (e/s)")
        ax.legend(fontsize=7)
    fig.suptitle("photoelectrons through the field (band: ±2 standard errors) and the planar model (dashed)", fontsize=9)
    save(fig, name)


def convergence():
    """The objective at every evaluation (its Monte Carlo error as a bar where it has one) with
    the best feasible value so far, and each parameter's value, against the evaluation."""
    meta = json.load(open(os.path.join(D, "optimize.json")))
    c = read_csv(os.path.join(D, "history.csv"))
    k = num(c["evaluation"])
    params = [p["parameter"] for p in meta["parameters"]]
    fig, axes = plt.subplots(1 + len(params), 1, figsize=(7.5, 2.6 + 1.7 * len(params)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    f, e = num(c["objective"]), num(c["objective_stderr"])
    feasible = np.array([v == "yes" for v in c["feasible"]])
    ax = axes[0]
    ax.errorbar(k[feasible], f[feasible], yerr=np.where(np.isfinite(e[feasible]), e[feasible], 0), fmt="o", ms=4, color="tab:blue",
                label="evaluation", capsize=2)
    if (~feasible).any():
        ax.plot(k[~feasible], f[~feasible], "x", ms=5, color="tab:red", label="infeasible")
    ax.step(k, num(c["best_objective"]), where="post", color="k", lw=1.1, label="best feasible so far")
    best = meta["optimum"]["evaluation"]
    ax.plot([best], [meta["optimum"]["objective"]], "*", ms=12, color="tab:orange", label="optimum (evaluation %d)" % best)
    ax.set_ylabel(meta["objective"], fontsize=8)
    ax.set_title("%s %s with %s\n%d evaluations; %s" % (meta["goal"], meta["objective"], meta["algorithm"].upper(), meta["evaluations"], meta["stop"]),
                 fontsize=9)
    ax.legend(fontsize=7)
    for ax, p, pm in zip(axes[1:], params, meta["parameters"]):
        ax.plot(k, num(c[p]), "o-", ms=3, lw=0.8, color="tab:green")
        ax.axhline(meta["optimum"]["x"][params.index(p)], color="tab:orange", lw=0.8, ls="--")
        ax.set_ylim(pm["min"] - 0.03 * (pm["max"] - pm["min"]), pm["max"] + 0.03 * (pm["max"] - pm["min"]))
        ax.set_ylabel(p, fontsize=7)
    axes[-1].set_xlabel("evaluation")
    save(fig, "convergence.png")


def sensitivity():
    """First-order and total Sobol indices per output (one panel each, both plants side by side),
    a bar per input with its 95 % bootstrap interval."""
    path = os.path.join(D, "uncertainty.json")
    if not os.path.exists(path):
        return
    un = json.load(open(path))
    sj = un.get("sensitivity")
    if not sj:
        return
    inputs = [i["parameter"] for i in un["inputs"]]
    plants = [p for p in ("planar", "field") if p in sj]
    outputs = []
    for p in plants:
        for name, ix in sj[p].items():
            if "undefined" not in ix and name not in outputs:
                outputs.append(name)
    if not outputs:
        return
    cols = len(plants)
    lo_all, hi_all = [0.0], [1.0]  # the axis holds every interval (bootstrap intervals reach past [0, 1])
    for p in plants:
        for name in outputs:
            ix = sj[p].get(name)
            if ix and "undefined" not in ix:
                lo_all += ix["first_lo"] + ix["total_lo"]
                hi_all += ix["first_hi"] + ix["total_hi"]
    xlim = (max(-0.5, min(lo_all)) - 0.05, min(1.6, max(hi_all)) + 0.05)
    fig, axes = plt.subplots(len(outputs), cols, figsize=(5.2 * cols, 0.55 + (0.32 * len(inputs) + 0.45) * len(outputs)),
                             squeeze=False, sharex=True)
    y = np.arange(len(inputs))
    h = 0.38
    for r, name in enumerate(outputs):
        for col, p in enumerate(plants):
            ax = axes[r][col]
            ix = sj[p].get(name)
            ax.set_yticks(y)
            ax.set_yticklabels(inputs if col == 0 else [""] * len(inputs), fontsize=7)
            ax.set_xlim(*xlim)
            ax.invert_yaxis()
            if ix is None or "undefined" in ix:
                ax.text(0.5, 0.5, "undefined: " + (ix or {}).get("undefined", "not computed"), ha="center", va="center",
                        fontsize=7, transform=ax.transAxes, wrap=True)
                ax.set_title("%s: %s" % (p, name), fontsize=8)
                continue
            for off, key, colour, label in ((-h / 2, "first", "tab:blue", "first order S"), (h / 2, "total", "tab:orange", "total S_T")):
                v = np.array(ix[key])
                lo, hi = np.array(ix[key + "_lo"]), np.array(ix[key + "_hi"])
                err = np.vstack([np.maximum(v - lo, 0), np.maximum(hi - v, 0)])
                ax.barh(y + off, v, height=h, color=colour, xerr=err, capsize=2, label=label, error_kw={"lw": 0.8})
            ax.axvline(0, color="k", lw=0.5)
            ax.set_title("%s: %s" % (p, name), fontsize=8)
            if r == 0 and col == 0:
                fig.legend(loc="lower center", fontsize=7, ncol=2, bbox_to_anchor=(0.5, 0.0))
    for ax in axes[-1]:
        ax.set_xlabel("Sobol index (95 % bootstrap interval)")
    fig.suptitle("Which inputs matter: %d-row Saltelli design, %d plant evaluations" % (sj["rows"], sj["evaluations"]), fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 1))  # the legend below the panels
    save(fig, "sensitivity.png", tight=False)


if MAP_ONLY:
    illumination_maps(D)
elif OPTIMIZE_ONLY:
    convergence()
elif SENSITIVITY_ONLY:
    sensitivity()
elif ELECTRONS_ONLY:
    electron_rates()
elif SLICE_ONLY:
    field_slice()
elif PHASE_ONLY:
    phase_scan()
else:
    # Every figure is independent: on two or more cores, two worker processes (forked, so the
    # imports are shared) draw them; the files are the same whatever the order.
    # --summary: the actuator, absorption, variation, field and sweep figures only.
    summary = "--summary" in sys.argv[2:]
    serve = "--serve" in sys.argv[2:]
    early = [] if summary else [(illumination_maps, ())]  # the longest first
    early += [(fig2, ()), (fig34, ()), (absorption_bars, ())]

    def late():  # after "go": the scenarios' folders exist by then
        loops = [] if summary else [(closed_loop, ([n],)) for n in scenario_names()]
        loops += [] if summary else [(closed_loop, ([n], True)) for n in scenario_names("sim-field")]
        return [(sweep, ()), (sensitivity, ())] + loops + [(fig7, ())]

    def run(tasks, jobs):
        if jobs > 1:
            import multiprocessing

            with multiprocessing.get_context("fork").Pool(jobs) as pool:
                for r in [pool.apply_async(f, a) for f, a in tasks]:
                    r.get()  # re-raises a worker's exception: the run fails as a serial one would
        else:
            for f, a in tasks:
                f(*a)

    jobs = min(2, os.cpu_count() or 1)
    if serve:
        run(early, 1)  # one core: the study's own stages run meanwhile
        sys.stdout.flush()
        drawn = set()
        for line in sys.stdin:  # "scenario NAME" as each scenario's files are written, then "go"
            line = line.rstrip("\n")
            if line == "go":
                break
            for prefix, sim in (("scenario ", "sim"), ("field ", "sim-field")):
                if line.startswith(prefix) and not summary:
                    name = line[len(prefix):]
                    if name in scenario_names(sim) and (sim, name) not in drawn:
                        closed_loop([name], sim == "sim-field")
                        drawn.add((sim, name))
                        sys.stdout.flush()
        else:
            sys.exit(0)  # stdin ended without "go": the study stopped
        tasks = [t for t in late() if not (t[0] is closed_loop and ("sim-field" if len(t[1]) > 1 else "sim", t[1][0][0]) in drawn)]
    else:
        tasks = early + late()
    if os.path.isfile(os.path.join(D, "electrons", "rates.csv")):  # the field transport beside the planar one
        tasks.append((electron_rates, (os.path.join(D, "electrons"), "electrons_rates.png")))
    run(tasks, jobs)
