"""Hostile inputs from Python: array layouts, nesting, coercions. Each test names the defect it
pins (reliability, third round); run by ctest with the rest of the pytest suite."""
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
