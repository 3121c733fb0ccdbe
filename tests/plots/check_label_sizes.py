#!/usr/bin/env python3
"""The default sensor's unfolded maps are read at their own size: every text on them (panel and
electrode names, the sources' axis marks, titles, axis labels, tick labels) is at least 8 pt, and
no two names on a map overlap.

plots.py --map runs here with the Agg canvas's pixel read wrapped (plots.py draws each figure and
reads its pixels once, to write it): as each map is written, the texts of its axes are measured
on the figure's own canvas.

    check_label_sizes.py PHOTOCHARGE SOURCE_DIR
"""
import os
import runpy
import shutil
import subprocess
import sys
import tempfile

import matplotlib

matplotlib.use("Agg")
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.text import Annotation  # noqa: E402

MIN_PT = 8.0


def main():
    exe, src = sys.argv[1], sys.argv[2]
    tmp = tempfile.mkdtemp(prefix="photocharge-labels-")
    run = lambda *a: subprocess.run([exe, *a], cwd=tmp, check=True, capture_output=True)
    run("geometry", "--out", "sensor")
    run("trace", "sensor/sensor.toml", "--photons", "20000", "--quiet", "--out", "abs.json")
    # The map's data only (plots.py draws it below, measured).
    run("map", "abs.json", "--sensor", "sensor/sensor.toml", "--out", "map")
    problems, maps = [], []
    original = FigureCanvasAgg.buffer_rgba

    def measured(canvas, *args, **kwargs):
        fig = canvas.figure
        renderer = canvas.get_renderer()
        name = "map %d (%s)" % (len(maps) + 1, fig._suptitle.get_text() if fig._suptitle else "")
        maps.append(name)
        for ax in fig.axes:
            texts = list(ax.texts) + [ax.title, ax.xaxis.label, ax.yaxis.label] + ax.get_xticklabels() + ax.get_yticklabels()
            for t in texts:
                if t.get_text() and t.get_visible() and t.get_fontsize() < MIN_PT:
                    problems.append("%s: '%s' at %.1f pt" % (name, t.get_text(), t.get_fontsize()))
            names = [t for t in ax.texts if t.get_text() and not isinstance(t, Annotation)]
            boxes = [t.get_window_extent(renderer) for t in names]
            for i in range(len(names)):
                for j in range(i + 1, len(names)):
                    if boxes[i].overlaps(boxes[j]):
                        problems.append("%s: '%s' and '%s' overlap" % (name, names[i].get_text(), names[j].get_text()))
        for t in fig.texts:
            if t.get_text() and t.get_fontsize() < MIN_PT:
                problems.append("%s: '%s' at %.1f pt" % (name, t.get_text(), t.get_fontsize()))
        return original(canvas, *args, **kwargs)

    FigureCanvasAgg.buffer_rgba = measured
    sys.argv = ["plots.py", "--map", os.path.join(tmp, "map"), os.path.join(tmp, "figures")]
    try:
        runpy.run_path(os.path.join(src, "apps", "plots", "plots.py"), run_name="__main__")
    finally:
        FigureCanvasAgg.buffer_rgba = original
        shutil.rmtree(tmp, ignore_errors=True)
    if not maps:
        print("no map was drawn")
        return 1
    for p in sorted(set(problems)):
        print(p)
    print("%d maps measured, %d problems" % (len(maps), len(set(problems))))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
