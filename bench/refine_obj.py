#!/usr/bin/env python3
"""Refines a triangle OBJ by midpoint subdivision: every triangle becomes four, K times.

    python3 bench/refine_obj.py IN.obj OUT.obj K

The geometry is unchanged (new vertices lie on the old edges, shared between the two triangles
of an edge, so closed parts stay closed) and every group (`g`/`o` line) keeps its name and its
faces: a SENSOR.toml that names the parts works on the refined mesh. Used for the tracer's
scale check (README "Performance" of `photocharge trace`): 16 712 triangles of the default
sensor -> 267 392 (K = 2) -> 1 069 568 (K = 3).
"""
import sys


def main():
    src, dst, k = sys.argv[1], sys.argv[2], int(sys.argv[3])
    verts, items = [], []  # items: ("g", line) or ("f", (a, b, c)) with 0-based indices
    with open(src) as f:
        for line in f:
            p = line.split()
            if not p:
                continue
            if p[0] == "v":
                verts.append(tuple(float(x) for x in p[1:4]))
            elif p[0] == "f":
                idx = [int(x.split("/")[0]) for x in p[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                for j in range(1, len(idx) - 1):  # fan-triangulate polygons
                    items.append(("f", (idx[0], idx[j], idx[j + 1])))
            elif p[0] in ("g", "o"):
                items.append(("g", line.rstrip("\n")))
    for _ in range(k):
        mid = {}

        def m(a, b):
            key = (a, b) if a < b else (b, a)
            if key not in mid:
                va, vb = verts[a], verts[b]
                verts.append(tuple(0.5 * (x + y) for x, y in zip(va, vb)))
                mid[key] = len(verts) - 1
            return mid[key]

        out = []
        for kind, val in items:
            if kind == "g":
                out.append((kind, val))
                continue
            a, b, c = val
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            out += [("f", (a, ab, ca)), ("f", (ab, b, bc)), ("f", (ca, bc, c)), ("f", (ab, bc, ca))]
        items = out
    with open(dst, "w") as f:
        f.write("# refined by bench/refine_obj.py from %s (%d subdivisions)\n" % (src, k))
        for v in verts:
            f.write("v %.9g %.9g %.9g\n" % v)
        for kind, val in items:
            f.write(val + "\n" if kind == "g" else "f %d %d %d\n" % (val[0] + 1, val[1] + 1, val[2] + 1))
    print("%s: %d triangles" % (dst, sum(1 for kind, _ in items if kind == "f")))


if __name__ == "__main__":
    main()
