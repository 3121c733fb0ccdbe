#!/usr/bin/env python3
"""The figures plots.py draws on a reused template are those a new figure draws, byte for byte.

plots.py builds the closed-loop figure once per process and the illumination map's figure once
per map, and empties and refills them for every scenario, row and scale. Here every such figure
is drawn twice: among its siblings (on a template that drew others before it) and alone, in a
folder that holds only it (a new figure); the PNG files must be identical.

    check_templates.py PHOTOCHARGE SOURCE_DIR
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

BOX_OBJ = ("o box\nv -10 -10 -10\nv 10 -10 -10\nv 10 10 -10\nv -10 10 -10\nv -10 -10 10\nv 10 -10 10\nv 10 10 10\n"
           "v -10 10 10\nf 1 2 3\nf 1 3 4\nf 5 7 6\nf 5 8 7\nf 1 6 2\nf 1 5 6\nf 2 7 3\nf 2 6 7\nf 3 8 4\nf 3 7 8\n"
           "f 4 5 1\nf 4 8 5\n")
BOX_SENSOR = """[mesh]
file = "box.obj"
unit = "mm"

[materials.black]
reflection = "constant"
reflectance = 0.2
scattering = "lambertian"

[[surfaces]]
name = "box"
body = "housing"
material = "black"

[[sources]]
name = "a"
position_mm = [3.0, -4.0, 0.0]
direction = [0.3, 0.2, -1.0]
profile = "cone"
half_angle_deg = 8.0
center_nm = 250.0
fwhm_nm = 0.0

[[sources]]
name = "b"
position_mm = [0.0, 0.0, 0.0]
direction = [1.0, 0.25, -0.5]
profile = "cone"
half_angle_deg = 20.0
center_nm = 250.0
fwhm_nm = 0.0
"""

failures = []


def run(argv, cwd):
    r = subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit("check_templates: %s failed (%d): %s" % (" ".join(argv), r.returncode, r.stderr[-2000:]))


def same(a, b, what):
    if not os.path.isfile(a) or not os.path.isfile(b):
        failures.append("%s: missing (%s, %s)" % (what, os.path.isfile(a), os.path.isfile(b)))
    elif open(a, "rb").read() != open(b, "rb").read():
        failures.append("%s: the template's figure differs from a new figure's" % what)


def scenario(rng, k, n=9001):
    """A closed loop's time series: reference steps and 2-4 noisy responses of different scales,
    one of them diverging (nan from then on) in every third scenario."""
    t = np.arange(n, dtype=float)
    ref = np.where(t < 3000, -14.0, np.where(t < 6000, -12.0 + 2 * k, -14.0))
    names = ["pid", "smc", "dosmc", "dosmc_tuned"][: 2 + k % 3]
    cols = {"t_s": t, "reference_mV": ref}
    metrics = []
    for j, c in enumerate(names):
        v = ref + (0.05 + 0.3 * j + k) * rng.standard_normal(n) * 10.0 ** (k % 4 - 2)
        diverged = None
        if k % 3 == 0 and j == len(names) - 1:
            diverged = 4000.0 + 100 * k
            v[t >= diverged] = np.nan
        cols[c + ".vtm_mV"] = v
        cols[c + ".error_mV"] = ref - v
        metrics.append({"name": c, "diverged_at_s": diverged})
    return cols, {"controllers": metrics}


def write_scenario(sim, name, cols, metrics):
    d = os.path.join(sim, name)
    os.makedirs(d)
    head = list(cols)
    np.savetxt(os.path.join(d, "timeseries.csv"), np.column_stack([cols[h] for h in head]), delimiter=",",
               header=",".join(head), comments="", fmt="%.10g")
    with open(os.path.join(d, "metrics.json"), "w") as f:
        json.dump(metrics, f)


def main():
    binary, source = sys.argv[1], sys.argv[2]
    plots = os.path.join(source, "apps", "plots", "plots.py")
    py = "/usr/bin/python3"
    work = tempfile.mkdtemp(prefix="photocharge-templates-")
    try:
        # Closed loops: six scenarios in one study folder. On two worker processes at most two of
        # them are a process's first figure; the others are drawn on a used template.
        rng = np.random.default_rng(5)
        names = ["s%d" % k for k in range(6)]
        every = os.path.join(work, "every")
        series = [scenario(rng, k) for k in range(6)]
        for name, (cols, metrics) in zip(names, series):
            write_scenario(os.path.join(every, "sim"), name, cols, metrics)
        run([py, plots, every], work)
        for name, (cols, metrics) in zip(names, series):
            alone = os.path.join(work, "alone-" + name)
            write_scenario(os.path.join(alone, "sim"), name, cols, metrics)
            run([py, plots, alone], work)
            f = "closed_loop_%s.png" % name
            same(os.path.join(every, "figures", f), os.path.join(alone, "figures", f), f)
        # Illumination maps: every row and scale of one map on one figure, against each row alone.
        box = os.path.join(work, "box")
        os.makedirs(box)
        with open(os.path.join(box, "box.obj"), "w") as f:
            f.write(BOX_OBJ)
        with open(os.path.join(box, "s.toml"), "w") as f:
            f.write(BOX_SENSOR)
        run([binary, "trace", "s.toml", "--photons", "20000", "--seed", "4", "--out", "abs.json", "--quiet"], box)
        run([binary, "map", "abs.json", "--sensor", "s.toml", "--out", "m", "--threads", "1"], box)
        run([py, plots, "--map", os.path.join(box, "m"), os.path.join(box, "m")], work)  # this source's plots.py
        meta = json.load(open(os.path.join(box, "m", "map.json")))
        dens, err = np.load(os.path.join(box, "m", "density.npy")), np.load(os.path.join(box, "m", "stderr.npy"))
        if len(meta["rows"]) < 3:
            failures.append("the map has %d rows, not a, b and total" % len(meta["rows"]))
        for row, name in enumerate(meta["rows"]):
            one = os.path.join(work, "map-" + name)
            os.makedirs(one)
            np.save(os.path.join(one, "density.npy"), dens[row: row + 1])
            np.save(os.path.join(one, "stderr.npy"), err[row: row + 1])
            with open(os.path.join(one, "map.json"), "w") as f:
                json.dump(dict(meta, rows=[name]), f)
            run([py, plots, "--map", one, one], work)
            for suffix in ("", "_linear"):
                f = "map_%s%s.png" % (name, suffix)
                same(os.path.join(box, "m", f), os.path.join(one, f), f)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for f in failures:
        print("check_templates:", f, file=sys.stderr)
    if failures:
        sys.exit(1)
    print("check_templates: 6 closed-loop figures and %d map figures drawn on templates equal new figures" % (2 * len(meta["rows"])))


if __name__ == "__main__":
    main()
