"""Hostile inputs from Python: array layouts, nesting, coercions. Each test names the defect it
pins (reliability, third round); run by ctest with the rest of the pytest suite."""
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import photocharge as pc

SRC = Path(os.environ["PHOTOCHARGE_SOURCE"])
ABS = SRC / "examples" / "default-sensor" / "absorption.json"
EMISSION = SRC / "examples" / "emission-paper.toml"


@pytest.fixture(scope="module")
def model():
    return pc.EmissionModel(ABS, EMISSION)


def layouts(rng, base):
    """The same values in many memory layouts: reversed, strided, sliced, transposed, Fortran
    order, a column of a 2-D array, non-native byte order."""
    n = base.size
    yield "contiguous", base, base
    yield "reversed", base[::-1], base[::-1].copy()
    big = rng.uniform(-3, 3, size=3 * n)
    yield "strided", big[::3], big[::3].copy()
    yield "strided-reversed", big[::-3], big[::-3].copy()
    m = rng.uniform(-3, 3, size=(7, 11))
    yield "transposed", m.T, np.ascontiguousarray(m.T)
    yield "fortran", np.asfortranarray(m), m.copy()
    yield "column", m[:, 3], m[:, 3].copy()
    yield "big-endian", base.astype(">f8"), base.astype("<f8")
    yield "int", np.arange(-3, 4), np.arange(-3, 4).astype(float)


def test_rates_do_not_depend_on_the_arrays_memory_layout(model):
    # Defect: forcecast without c_style read reversed/strided/Fortran arrays as if contiguous
    # (wrong rates, a reversed view read past its buffer).
    rng = np.random.default_rng(7)
    src = model.sources[0]
    for trial in range(5):
        base = rng.uniform(-3, 3, size=int(rng.integers(1, 200)))
        for name, arr, contiguous in layouts(rng, base):
            for f in (model.rate_e_per_s, model.dvdt_V_per_s):
                got = f(src, 1.0, arr)
                want = f(src, 1.0, contiguous)
                assert got.shape == contiguous.shape, name
                assert np.array_equal(got, want), f"{name}: {f.__name__}"
                # and the value at a point, evaluated alone
                k = int(rng.integers(0, contiguous.size))
                assert f(src, 1.0, np.array([np.ravel(contiguous)[k]]))[0] == np.ravel(want)[k], name


def test_a_reversed_view_at_the_end_of_a_page_does_not_crash(model):
    # Defect: a reversed view read past the end of its buffer (SIGSEGV at a page boundary).
    import mmap
    page = mmap.PAGESIZE
    buf = mmap.mmap(-1, page)
    a = np.frombuffer(buf, dtype=np.float64)  # exactly one page: the next one is not mapped
    a[:] = np.linspace(-2, 2, a.size)
    got = model.rate_e_per_s(model.sources[0], 0.0, a[::-1])
    want = model.rate_e_per_s(model.sources[0], 0.0, a[::-1].copy())
    assert np.array_equal(got, want)
    del a, got
    buf.close()


@pytest.mark.parametrize("bad", [np.array([1 + 2j, 0.5]), np.array([True, False]), np.array(["a"]), [1, "x"]])
def test_complex_boolean_or_text_potentials_are_refused(model, bad):
    # Defect: complex arrays lost their imaginary part silently.
    with pytest.raises(pc.InputError):
        model.rate_e_per_s(model.sources[0], 1.0, bad)


def test_bad_numbers_are_refused_not_rounded(tmp_path):
    # Defect: photons=1000.7 traced 1000, photons=True traced 1.
    s = pc.Sensor.default()
    for photons in (1000.7, True, "1000", 0, -5, 10**13):
        with pytest.raises(pc.InputError):
            pc.trace(s, photons=photons)
    with pytest.raises(pc.InputError):
        pc.trace(s, photons=1000, threads=1.5)
    with pytest.raises(pc.InputError):
        pc.simulate({}, threads=True)
    assert pc.trace(s, photons=1000.0, threads=1).photons[0] == 1000  # a whole float is a whole number


def self_referencing_dict():
    d = {"a": 1}
    d["self"] = d
    return d


def self_referencing_list():
    lst = [1.0]
    lst.append(lst)
    return {"trace": {"x": lst}}


def deep_dict(n):
    d = {"x": 1}
    for _ in range(n):
        d = {"k": d}
    return d


def deep_list(n):
    v = [1]
    for _ in range(n):
        v = [v]
    return {"mesh": {"x": v}}


@pytest.mark.parametrize("make", [self_referencing_dict, self_referencing_list, lambda: deep_dict(100_000), lambda: deep_list(100_000),
                                  lambda: deep_dict(65)])
def test_cyclic_or_deep_structures_raise_input_error_for_every_entry_point(make, tmp_path):
    # Defect: a self-referencing dict or list, or one nested 1e5 deep, crashed the interpreter.
    value = make()
    with pytest.raises(pc.InputError, match="nested more than 64 levels"):
        pc.simulate(value)
    with pytest.raises(pc.InputError, match="nested more than 64 levels"):
        pc.Sensor.default(**value)
    with pytest.raises(pc.InputError, match="nested more than 64 levels"):
        pc.EmissionModel(ABS, value)


def test_a_shallow_structure_still_reaches_the_readers():
    # The bound is on nesting only: an ordinary bad dict gets the reader's own message.
    with pytest.raises(pc.InputError) as e:
        pc.EmissionModel(ABS, {"photoemission": {"peak_fraction": 2.0}})
    assert "peak_fraction" in str(e.value)


def test_curves_have_the_command_lines_row_limit(model):
    # Defect: EmissionModel.curves had no row limit (1e9 rows: 99 s, then MemoryError).
    t0 = time.monotonic()
    with pytest.raises(pc.InputError, match="5e6"):
        model.curves(biases_V=list(np.linspace(-2, 2, 20)), vmin_V=-5, step_V=2e-5, vmax_V=5)  # 1e7 rows
    with pytest.raises(pc.InputError, match="1000"):
        model.curves(biases_V=list(np.linspace(-1, 1, 1001)), vmin_V=0, step_V=1, vmax_V=1)
    assert time.monotonic() - t0 < 30  # refused before any work, not after it


def test_ctrl_c_during_a_long_rate_evaluation_is_honoured_promptly(model):
    # Defect: Ctrl-C during rate_e_per_s on 2e8 points was honoured only after ~24 s.
    # Not a timing of the evaluation: the interrupted call must end well before the whole
    # evaluation would (measured here first on the same array), so it stopped part-way.
    v = np.linspace(-2, 2, 40_000_000)
    t0 = time.monotonic()
    model.rate_e_per_s(model.sources[0], 1.0, v)
    full = time.monotonic() - t0
    timer = threading.Timer(0.1 * full, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        model.rate_e_per_s(model.sources[0], 1.0, v)
    elapsed = time.monotonic() - t0
    timer.join()
    assert elapsed < 0.6 * full, (elapsed, full)


@pytest.mark.parametrize("value", [
    {"simulation": {"step_s": list(range(1_000_000))}},        # a huge list where a number belongs
    {f"k{i}": i for i in range(100_000)},                       # a huge flat dict
    {"simulation": {"step_s": b"\x00" * 10}},                  # bytes
    {"simulation": {"step_s": object()}},                      # any object
    {"simulation": {"step_s": float("nan")}},                  # not finite
    {"simulation": {"step_s": 1 + 2j}},                        # complex
])
def test_huge_or_strange_structures_raise_input_error_for_every_entry_point(value):
    # No input from Python crashes the interpreter: each entry point that takes a dict answers
    # with InputError.
    with pytest.raises(pc.InputError):
        pc.simulate(value)
    with pytest.raises(pc.InputError):
        pc.Sensor.default(**value)
    with pytest.raises(pc.InputError):
        pc.EmissionModel(ABS, value)


def test_a_key_that_is_not_a_string_is_input_error():
    with pytest.raises(pc.InputError, match="keys must be strings"):
        pc.simulate({1: 2})
    with pytest.raises(pc.InputError, match="keys must be strings"):
        pc.EmissionModel(ABS, {"photoemission": {3: 1.0}})


# --- a FIELD.json and its VTU, written by hand ------------------------------------------------

def _vtu(points, conn, phi, header_bytes=None, garble=False):
    import base64
    import struct

    def arr(typ, name, data, fmt, comps=1):
        raw = struct.pack("<%d%s" % (len(data), fmt), *data)
        n = len(raw) if header_bytes is None else header_bytes
        body = base64.b64encode(struct.pack("<Q", n)).decode() + base64.b64encode(raw).decode()
        if garble:
            body = body[:12] + "!!!!" + body[16:]
        nc = ' NumberOfComponents="%d"' % comps if comps > 1 else ""
        return '<DataArray type="%s" Name="%s"%s format="binary">\n%s\n</DataArray>\n' % (typ, name, nc, body)

    flat = [c for p in points for c in p]
    return ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n'
            '<UnstructuredGrid>\n<FieldData>\n'
            + arr("Int64", "boundary_faces", [1, 2, 3, 0, 2, 3, 0, 1, 3, 0, 1, 2], "q", 3) + arr("Int32", "boundary_marker", [0, 0, 0, 0], "i")
            + '</FieldData>\n<Piece NumberOfPoints="%d" NumberOfCells="1">\n<Points>\n' % len(points)
            + arr("Float64", "Points", flat, "d", 3) + "</Points>\n<Cells>\n"
            + arr("Int64", "connectivity", conn, "q") + arr("Int64", "offsets", [4], "q") + arr("UInt8", "types", [10], "B")
            + "</Cells>\n<PointData>\n" + arr("Float64", "phi_test_mass", phi, "d")
            + "</PointData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


def _field_files(tmp_path, vtu_text):
    (tmp_path / "f.vtu").write_text(vtu_text)
    (tmp_path / "f.json").write_text(json.dumps({"schema": "photocharge.field/1", "mesh_file": "f.vtu", "order": 1,
                                                 "conductors": [{"name": "test_mass", "role": "test_mass"}],
                                                 "surface_count": 1, "mesh": {"caps": 0},
                                                 "capacitance": {"C_T_pF": 1.0, "maxwell_pF": [[1.0]]}}))
    return tmp_path / "f.json"


TET = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]


def test_a_hand_written_p1_field_interpolates_linearly(tmp_path):
    f = pc.Field.load(_field_files(tmp_path, _vtu(TET, [0, 1, 2, 3], [1.0, 0.0, 0.5, 0.25])))
    # phi = 1 - x - 0.5 y - 0.75 z: linear, exact in P1; E = (1, 0.5, 0.75).
    p = np.array([[0.1, 0.2, 0.3], [0.25, 0.25, 0.25]])
    np.testing.assert_allclose(f.potential(p, [1.0]), 1 - p[:, 0] - 0.5 * p[:, 1] - 0.75 * p[:, 2], atol=1e-14)
    np.testing.assert_allclose(f.field(p, {"test_mass": 2.0}), np.tile([2.0, 1.0, 1.5], (2, 1)), atol=1e-13)
    assert np.isnan(f.potential([2.0, 2.0, 2.0], [1.0])[0])


@pytest.mark.parametrize("what, kw", [
    ("a header longer than the file", {"header_bytes": 10**9}),
    ("a header shorter than its data", {"header_bytes": 8}),
    ("garbage in the base64", {"garble": True}),
])
def test_a_corrupt_vtu_raises_input_error(tmp_path, what, kw):
    with pytest.raises(pc.InputError):
        pc.Field.load(_field_files(tmp_path, _vtu(TET, [0, 1, 2, 3], [1.0, 0.0, 0.5, 0.25], **kw)))


def test_a_vtu_cell_naming_a_missing_point_or_a_json_naming_another_folder_raises(tmp_path):
    with pytest.raises(pc.InputError, match="does not exist"):
        pc.Field.load(_field_files(tmp_path, _vtu(TET, [0, 1, 2, 7], [1.0, 0.0, 0.5, 0.25])))
    j = _field_files(tmp_path, _vtu(TET, [0, 1, 2, 3], [1.0, 0.0, 0.5, 0.25]))
    d = json.loads(j.read_text())
    d["mesh_file"] = "../etc/f.vtu"
    j.write_text(json.dumps(d))
    with pytest.raises(pc.InputError, match="beside"):
        pc.Field.load(j)
    d["mesh_file"] = "f.vtu"
    d["schema"] = "photocharge.capacitance/1"
    j.write_text(json.dumps(d))
    with pytest.raises(pc.InputError, match="field/1"):
        pc.Field.load(j)
