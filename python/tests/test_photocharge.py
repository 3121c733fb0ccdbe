"""photocharge from Python: the same numbers and files as the command line, errors as InputError,
Ctrl-C without partial files. Run by ctest (PYTHONPATH = the build's python folder,
PHOTOCHARGE_BIN = the binary, PHOTOCHARGE_SOURCE = the source tree)."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import photocharge as pc

BIN = os.environ["PHOTOCHARGE_BIN"]
SRC = Path(os.environ["PHOTOCHARGE_SOURCE"])
EXAMPLES = SRC / "examples"
ABS = EXAMPLES / "default-sensor" / "absorption.json"
CAP = EXAMPLES / "default-sensor" / "capacitance.json"
EMISSION = EXAMPLES / "emission-paper.toml"

# Fields of ABSORPTION.json and metrics.json that are measured times.
TIMING = {"wall_time_s", "rays_per_s", "photons_per_s"}


def cli(*args, cwd=None, check=True):
    r = subprocess.run([BIN, *map(str, args)], capture_output=True, text=True, cwd=cwd)
    if check and r.returncode != 0:
        raise AssertionError(f"photocharge {' '.join(map(str, args))} failed ({r.returncode}): {r.stderr}")
    return r


def strip_timing(j):
    if isinstance(j, dict):
        return {k: strip_timing(v) for k, v in j.items() if k not in TIMING}
    if isinstance(j, list):
        return [strip_timing(v) for v in j]
    return j


@pytest.fixture(scope="module")
def sensor_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("sensor")
    cli("geometry", "--out", d)
    return d


def test_version_matches_the_binary():
    assert cli("--version").stdout.strip().endswith(pc.__version__)


def test_every_public_function_has_a_docstring():
    for name in pc.__all__:
        obj = getattr(pc, name)
        if callable(obj):
            assert obj.__doc__ and len(obj.__doc__.strip()) > 20, name
    for cls in (pc.Sensor, pc.Absorption, pc.EmissionModel, pc.Field):
        for name, member in vars(cls).items():
            if not name.startswith("_") and callable(getattr(member, "__func__", member)):
                assert getattr(cls, name).__doc__, f"{cls.__name__}.{name}"


# --- trace ---------------------------------------------------------------------------------

def test_trace_writes_the_cli_table_for_the_same_seed(sensor_dir, tmp_path):
    sensor_toml = sensor_dir / "sensor.toml"
    cli("trace", sensor_toml, "--photons", 20000, "--seed", 7, "--threads", 2, "--quiet", "--out", tmp_path / "cli.json")
    s = pc.Sensor.load(str(sensor_toml))
    a = pc.trace(s, photons=20000, seed=7, threads=2)
    a.save(tmp_path / "py.json")
    cli_j = json.loads((tmp_path / "cli.json").read_text())
    py_j = json.loads((tmp_path / "py.json").read_text())
    assert strip_timing(py_j) == strip_timing(cli_j)
    # Everything but the measured times is the same text.
    assert py_j["provenance"]["seed"] == 7
    # Same numbers on one thread (counter-based randomness, chunk-ordered reduction).
    b = pc.trace(s, photons=20000, seed=7, threads=1)
    assert np.array_equal(a.surface_absorbed, b.surface_absorbed)
    assert np.array_equal(a.pair_tm_spectrum, b.pair_tm_spectrum)
    # The arrays are the JSON's numbers.
    src = cli_j["sources"][0]
    for e in src["surfaces"]:
        assert a.fraction(src["name"], e["name"]) == e["absorbed"]
    assert np.allclose(a.pair_tm_spectrum.sum(axis=2), a.pair_tm_absorbed, rtol=1e-12, atol=1e-15)
    # Energy: absorbed + escaped + terminated = emitted (each source) in expectation; Russian
    # roulette (weights below 1e-4 survive with probability 1/2 at twice the weight) moves each
    # photon's total by less than 1e-4 with zero mean, so the mean over N photons is within
    # 10 x 1e-4 / sqrt(N) (far beyond 5 sigma).
    for s_ in cli_j["sources"]:
        total = s_["test_mass_absorbed"] + s_["housing_absorbed"] + s_["escaped"] + s_["terminated"]
        assert abs(total - 1) < 10 * 1e-4 / math.sqrt(s_["photons"])
    # Loaded back, the table is the same object.
    c = pc.Absorption.load(tmp_path / "py.json")
    assert np.array_equal(c.surface_absorbed, a.surface_absorbed)
    assert c.table("csv") == cli("table", tmp_path / "cli.json", "--format", "csv").stdout


def test_triangle_map_sums_to_the_surface_fractions(tmp_path):
    s = pc.Sensor.default()
    a = pc.trace(s, photons=20000, seed=3, threads=2, triangle_map=True)
    mesh = s.mesh()
    tri = a.triangle_absorbed
    assert tri.shape == (len(a.sources), len(mesh["triangles"]))
    for k in range(len(a.sources)):
        per_surface = np.bincount(mesh["triangle_surface"], weights=tri[k], minlength=len(mesh["surface_names"]))
        for i, name in enumerate(mesh["surface_names"]):
            assert per_surface[i] == pytest.approx(a.fraction(a.sources[k], name), rel=1e-9, abs=1e-12)


def test_progress_is_called_and_its_exception_stops_the_trace():
    s = pc.Sensor.default()
    seen = []
    pc.trace(s, photons=50000, seed=1, threads=1, progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0) and all(0 <= f <= 1 for f in seen)
    # A longer trace of few chunks: told at least every 2 %, never backwards.
    seen = []
    a = pc.trace(s, photons=300_000, seed=1, threads=2, progress=seen.append)
    steps = np.diff([0.0] + seen)
    assert len(seen) >= 50 and steps.max() <= 0.02 + 1e-12 and steps.min() >= 0, (len(seen), steps.max())
    assert seen[-1] == pytest.approx(1.0)
    # ... and the table is the one traced without a progress callback.
    assert a.data["sources"] == pc.trace(s, photons=300_000, seed=1, threads=2).data["sources"]

    def stop(f):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        pc.trace(s, photons=2_000_000, seed=1, threads=1, progress=stop)


# --- sensor --------------------------------------------------------------------------------

def test_default_sensor_overrides_and_inspect(sensor_dir):
    cli_j = json.loads(cli("inspect", sensor_dir / "sensor.toml", "--json").stdout)
    loaded = pc.Sensor.load(sensor_dir / "sensor.toml").inspect()
    assert loaded == cli_j
    wide = pc.Sensor.default(gaps={"x_mm": 4.5}).inspect()
    gaps = {p["housing"]: p["gap_m"] for p in wide["pairs"]}
    assert gaps["x_pos_sense_1"] == pytest.approx(4.5e-3, rel=1e-12)
    assert wide["checks"]["test_mass_closed"] and wide["checks"]["self_intersections"] == 0
    # An LED angle changed through the generator's own dict.
    cfg = pc.default_grs_config()
    cfg["sources"][0]["elevation_deg"] = 30.0
    tilted = pc.Sensor.default(sources=cfg["sources"])
    assert tilted.grs_config["sources"][0]["elevation_deg"] == 30.0
    assert tilted.inspect()["sources"][0]["direction"] != wide["sources"][0]["direction"]


def _box_in_box(tmp_path, name, dx_mm):
    """A 20 mm cube TM shifted dx_mm along x in a 28 mm cube housing, as OBJ + SENSOR.toml."""
    faces = [(1, 3, 2), (1, 4, 3), (5, 6, 7), (5, 7, 8), (1, 2, 6), (1, 6, 5),
             (2, 3, 7), (2, 7, 6), (3, 4, 8), (3, 8, 7), (4, 1, 5), (4, 5, 8)]
    lines = []
    for body, h, x0, base, inward in (("tm", 10.0, dx_mm, 0, False), ("box", 14.0, 0.0, 8, True)):
        lines.append(f"o {body}")
        for k in range(8):
            x = h if k in (1, 2, 5, 6) else -h
            y = h if k in (2, 3, 6, 7) else -h
            z = h if k >= 4 else -h
            lines.append(f"v {x + x0} {y} {z}")
        for a, b, c in faces:
            lines.append(f"f {base + a} {base + (c if inward else b)} {base + (b if inward else c)}")
    (tmp_path / f"{name}.obj").write_text("\n".join(lines) + "\n")
    (tmp_path / f"{name}.toml").write_text(textwrap.dedent(f"""\
        [mesh]
        file = "{name}.obj"
        unit = "mm"
        [materials.gold]
        reflection = "fresnel"
        optical_constants = "Au-JC1972"
        [[surfaces]]
        name = "tm"
        body = "test_mass"
        material = "gold"
        [[surfaces]]
        name = "box"
        body = "housing"
        electrode = "bias_pos"
        material = "gold"
        """))
    return tmp_path / f"{name}.toml"


def test_the_sensor_checks_of_the_command_line_refuse_a_test_mass_touching_its_housing(tmp_path):
    assert len(pc.Sensor.load(_box_in_box(tmp_path, "free", 3.0)).inspect()["pairs"]) == 1  # the one housing surface
    touching = _box_in_box(tmp_path, "touch", 3.9995)
    with pytest.raises(pc.InputError, match="touches the housing: their closest approach is 0.5 um"):
        pc.Sensor.load(touching).inspect()
    assert cli("inspect", touching, check=False).returncode == 2


def test_capacitance_equals_the_cli(sensor_dir, tmp_path):
    cli("capacitance", sensor_dir / "sensor.toml", "--target-stderr", 0.05, "--seed", 3, "--threads", 2, "--quiet", "--out", tmp_path / "cap.json")
    want = json.loads((tmp_path / "cap.json").read_text())
    got = pc.Sensor.load(sensor_dir / "sensor.toml").capacitance(target_rel_stderr=0.05, seed=3, threads=1)
    def strip(j):  # the measured time and the thread count (the numbers do not depend on it)
        if isinstance(j, dict):
            return {k: strip(v) for k, v in j.items() if k not in ("wall_s", "threads")}
        return [strip(v) for v in j] if isinstance(j, list) else j

    assert strip(got) == strip(want)
    # The field C_T exceeds the parallel-plate sum (fringe fields) by well under half of it.
    assert 1.0 < got["C_T_pF"] / got["parallel_plate_pF"] < 1.5
    with pytest.raises(pc.InputError, match="target-stderr"):
        pc.Sensor.default().capacitance(target_rel_stderr=0.9)


def test_save_writes_what_the_geometry_command_writes(tmp_path):
    pc.Sensor.default().save(tmp_path / "s")
    cli("geometry", "--out", tmp_path / "c")
    for f in ("sensor.toml", "sensor.obj"):
        assert (tmp_path / "s" / f).read_bytes() == (tmp_path / "c" / f).read_bytes()
    with pytest.raises(ValueError, match="only a generated sensor"):
        pc.Sensor.load(tmp_path / "s" / "sensor.toml").save(tmp_path / "t")


# --- errors --------------------------------------------------------------------------------

def test_bad_inputs_raise_input_error_with_the_cli_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[mesh]\nfile = \"sensor.obj\"\nunit = 3\n")
    r = cli("inspect", bad, check=False)
    assert r.returncode == 2
    with pytest.raises(pc.InputError) as e:
        pc.Sensor.load(bad)
    assert isinstance(e.value, ValueError)
    assert r.stderr.strip() == f"photocharge: error: {e.value}"
    assert f"{bad}:3:" in str(e.value)

    with pytest.raises(pc.InputError, match=r"<Sensor.default>.*gaps.x_mm: must be positive"):
        pc.Sensor.default(gaps={"x_mm": -1.0})
    with pytest.raises(pc.InputError, match="unknown key"):
        pc.Sensor.default(gaps={"x_millimetres": 4.0})
    with pytest.raises(pc.InputError, match="photons must be a whole number"):
        pc.trace(pc.Sensor.default(), photons=0)
    with pytest.raises(pc.InputError, match="seed"):
        pc.trace(pc.Sensor.default(), photons=10, seed=-1)


def test_bad_values_in_dicts_and_arrays(tmp_path):
    m = pc.EmissionModel(ABS, EMISSION, capacitance=CAP)
    with pytest.raises(pc.InputError, match="vtm_V must be finite"):
        m.rate_e_per_s("led_tm", 1.0, np.array([0.0, np.nan]))
    with pytest.raises(pc.InputError, match="is not a source"):
        m.rate_e_per_s("nope", 1.0, [0.0])
    cfg = tomllib.loads(EMISSION.read_text())
    cfg["photoemission"]["peak_fraction"] = 1.5
    with pytest.raises(pc.InputError, match=r"<emission dict>.*peak_fraction"):
        pc.EmissionModel(ABS, cfg, capacitance=CAP)
    cfg["photoemission"]["peak_fraction"] = object()
    with pytest.raises(pc.InputError, match="unsupported value"):
        pc.EmissionModel(ABS, cfg, capacitance=CAP)
    with pytest.raises(pc.InputError, match="not finite|finite"):
        pc.save_json(tmp_path / "x.json", {"a": float("inf")})
    assert not (tmp_path / "x.json").exists()


# --- emission ------------------------------------------------------------------------------

def test_rates_equal_the_cli_curves_and_are_vectorised(tmp_path):
    cli("emission", ABS, "--config", EMISSION, "--capacitance", CAP, "--bias", "-1,1", "--vtm", "-2:0.5:2", "--out", tmp_path)
    m = pc.EmissionModel(ABS, EMISSION, capacitance=CAP)
    lines = (tmp_path / "curves.csv").read_text().splitlines()
    header = lines[0].split(",")
    col = {h: i for i, h in enumerate(header)}
    rate_key = next(h for h in header if h.startswith("rate"))
    for line in lines[1:]:
        f = line.split(",")
        got = m.rate_e_per_s(f[col["source"]], float(f[col["bias_V"]]), [float(f[col["vtm_V"]])])[0]
        want = float(f[col[rate_key]])
        assert got == pytest.approx(want, rel=1e-8, abs=1e-6)
    v = np.linspace(-3, 3, 6000).reshape(3, -1)
    r = m.rate_e_per_s("led_eh", -1.0, v)
    assert r.shape == v.shape
    assert np.array_equal(r.ravel(), np.array([m.rate_e_per_s("led_eh", -1.0, [x])[0] for x in v.ravel()]))
    # dV/dt = e rate / C_T.
    d = m.dvdt_V_per_s("led_eh", -1.0, v)
    assert np.allclose(d, r * 1.602176634e-19 / (m.capacitance_pF * 1e-12), rtol=1e-14, atol=0)
    # Linear in the power.
    half = m.rate_e_per_s("led_eh", -1.0, v, power_nW=m.power_nW("led_eh") / 2)
    assert np.allclose(half, r / 2, rtol=1e-12, atol=1e-9)


def test_equilibria_are_zeros_of_the_rate(tmp_path):
    m = pc.EmissionModel(ABS, EMISSION, capacitance=CAP)
    eqs = m.equilibria("led_tm", 1.0)
    assert eqs, "led_tm at +1 V has an equilibrium in +-5 V"
    for e in eqs:
        v = e["vtm_V"]
        r = m.rate_e_per_s("led_tm", 1.0, [v - 1e-3, v, v + 1e-3])
        scale = np.abs(m.rate_e_per_s("led_tm", 1.0, np.linspace(-5, 5, 101))).max()
        assert abs(r[1]) < 1e-6 * scale
        assert (r[2] - r[0] < 0) == e["stable"]


def test_linearize_writes_the_cli_plant(tmp_path):
    cli("linearize", ABS, "--config", EMISSION, "--capacitance", CAP, "--out", tmp_path / "cli.json")
    m = pc.EmissionModel(str(ABS), str(EMISSION), capacitance=str(CAP))
    pc.save_json(tmp_path / "py.json", m.linearize())
    assert (tmp_path / "py.json").read_bytes() == (tmp_path / "cli.json").read_bytes()
    # A dict in place of the file: the same plant (its name aside).
    d = m.linearize()
    e = pc.EmissionModel(str(ABS), tomllib.loads(EMISSION.read_text()), capacitance=str(CAP)).linearize()
    assert e["actuator"] == d["actuator"] and e["modes"] == d["modes"]


# --- closed loop ---------------------------------------------------------------------------

def scenario_dict(path):
    """A SCENARIO.toml as a dict with its relative paths made absolute."""
    d = tomllib.loads(path.read_text())
    base = path.parent

    def fix(t):
        for k, v in t.items():
            if isinstance(v, str) and (v.endswith(".json") or v.endswith(".toml")):
                t[k] = str((base / v).resolve())
            elif isinstance(v, dict):
                fix(v)
            elif isinstance(v, list):
                for x in v:
                    if isinstance(x, dict):
                        fix(x)

    fix(d)
    return d


@pytest.mark.parametrize("scenario", ["paper/normal-noisy.toml", "photoemission/disturbance.toml"])
def test_simulate_equals_the_cli(scenario, tmp_path):
    path = EXAMPLES / scenario
    d = scenario_dict(path)
    d["simulation"]["duration_s"] = 1200.0  # two reference steps; the same for both
    short = tmp_path / "short.toml"
    # Written as TOML for the CLI by the test: keys and values as in the dict.
    short.write_text(to_toml(d))
    cli("simulate", short, "--out", tmp_path / "cli")
    r = pc.simulate(d, out=tmp_path / "py")
    cli_m = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    py_m = json.loads((tmp_path / "py" / "metrics.json").read_text())
    for j in (cli_m, py_m, r.metrics):
        j["provenance"].pop("scenario")
    assert strip_timing(py_m) == strip_timing(cli_m)
    assert strip_timing(r.metrics) == strip_timing(cli_m)
    assert (tmp_path / "py" / "timeseries.csv").read_bytes() == (tmp_path / "cli" / "timeseries.csv").read_bytes()
    lines = (tmp_path / "cli" / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(x) for x in l.split(",")] for l in lines[1:]])
    assert set(header) == set(r.series)
    for i, h in enumerate(header):
        assert np.allclose(r.series[h], rows[:, i], rtol=1e-8, atol=1e-12), h
    assert r.controller("dosmc")["type"] == "dosmc"


def to_toml(d, prefix=""):
    """Enough TOML for the scenarios above (tables, arrays of tables, numbers, strings)."""
    out, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v))
        else:
            out.append(f"{k} = {json.dumps(v)}")
    for k, v in tables:
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.append(f"\n[{name}]")
            out.append(to_toml(v, name + "."))
        else:
            for item in v:
                out.append(f"\n[[{name}]]")
                out.append(to_toml(item, name + "."))
    return "\n".join(out)


def test_an_ensemble_from_python_equals_the_cli(tmp_path):
    d = scenario_dict(EXAMPLES / "paper" / "normal-noisy.toml")
    d["simulation"]["duration_s"] = 200.0
    d["reference"]["hold_s"] = 50.0
    d["ensemble"] = {"seeds": 4}
    (tmp_path / "e.toml").write_text(to_toml(d))
    cli("simulate", tmp_path / "e.toml", "--out", tmp_path / "cli", "--threads", 1)
    want = json.loads((tmp_path / "cli" / "metrics.json").read_text())["ensemble"]
    got = pc.simulate(d, threads=2).metrics["ensemble"]
    assert got == want
    assert got["seeds"] == [1, 2, 3, 4]


def test_simulate_takes_the_objects_the_module_returns_and_writes_nothing(tmp_path, monkeypatch):
    # The file-based call: the photoemission scenario on the example's files, shortened.
    d = scenario_dict(EXAMPLES / "photoemission" / "disturbance.toml")
    d["simulation"]["duration_s"] = 1200.0
    by_files = pc.simulate(d)
    # The same with objects: the Absorption, an EmissionModel (with its CAP.json) and its
    # linearisation in place of absorption.json, the emission config and plant.json.
    absorption = pc.Absorption.load(ABS)
    model = pc.EmissionModel(absorption, d["plant"]["emission"], capacitance=d["plant"]["capacitance"])
    plant_file = next(c["model"] for c in d["controllers"] if "model" in c)
    plant = json.loads(Path(plant_file).read_text())
    # With plant=model the controllers' model is the model's own linearisation: its file-based twin.
    files = tmp_path / "files"
    files.mkdir()
    pc.save_json(files / "lin.json", model.linearize())
    own = scenario_dict(EXAMPLES / "photoemission" / "disturbance.toml")
    own["simulation"]["duration_s"] = 1200.0
    for c in own["controllers"]:
        if "model" in c:
            c["model"] = str(files / "lin.json")
    by_own_files = pc.simulate(own)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    bare = dict(d, plant={k: v for k, v in d["plant"].items() if k not in ("absorption", "emission", "capacitance")})
    for kwargs, want in (({"absorption": absorption, "emission": model, "plant": plant}, by_files),
                         ({"plant": model}, by_own_files),
                         ({"absorption": absorption, "emission": d["plant"]["emission"], "capacitance": json.loads(CAP.read_text()),
                           "plant": plant}, by_files)):
        r = pc.simulate(bare, **kwargs)
        assert r.metrics["controllers"] == want.metrics["controllers"], sorted(kwargs)
        assert r.metrics["actuator_authority"] == want.metrics["actuator_authority"]
        for name, series in want.series.items():
            assert np.array_equal(r.series[name], series), name
    # ... or as values in the scenario dict itself.
    e = dict(d, plant=dict(d["plant"], absorption=absorption))
    assert pc.simulate(e).metrics["controllers"] == by_files.metrics["controllers"]
    assert list(cwd.iterdir()) == []  # nothing written without out=


def test_tables_and_series_convert_to_pandas_frames_with_units_in_their_names(tmp_path):
    import pandas as pd  # required in the tests (Debian python3-pandas); optional for the module
    a = pc.Absorption.load(ABS)
    f = a.to_pandas()
    assert isinstance(f, pd.DataFrame) and list(f["source"]) == a.sources
    assert np.array_equal(f["escaped_fraction"].to_numpy(), a.escaped)
    for name in a.surfaces:
        assert np.array_equal(f[f"{name}.absorbed_fraction"].to_numpy(), a.surface_absorbed[:, a.surfaces.index(name)])
    d = scenario_dict(EXAMPLES / "paper" / "normal.toml")
    d["simulation"]["duration_s"] = 600.0
    sim = pc.simulate(d)
    s = sim.to_pandas()
    assert list(s.columns) == list(sim.series) and "t_s" in s.columns and "reference_mV" in s.columns
    assert np.array_equal(s["t_s"].to_numpy(), sim.series["t_s"])
    csv = tmp_path / "t.csv"
    csv.write_text("point,C_T_pF,closed_loop\n0,35.5,ok\n1,,failed: x\n")
    t = pc.Table.read_csv(csv).to_pandas()
    assert t["C_T_pF"].iloc[0] == 35.5 and math.isnan(t["C_T_pF"].iloc[1]) and t["closed_loop"].iloc[1] == "failed: x"


def test_the_public_namespace_is_the_documented_api():
    public = {n for n in dir(pc) if not n.startswith("_")}
    for leaked in ("np", "json", "os", "tomllib", "warnings", "Any", "Optional", "Path", "dataclass"):
        assert leaked not in public, leaked
    assert set(pc.__all__) - {"__version__"} <= public
    assert public - set(pc.__all__) <= {"PathLike", "Config"}, public - set(pc.__all__)


def test_a_scenario_error_names_the_dict_key():
    d = scenario_dict(EXAMPLES / "paper" / "normal.toml")
    d["simulation"]["step_s"] = -1.0
    with pytest.raises(pc.InputError, match=r"<scenario dict>: .*step_s"):
        pc.simulate(d)


# --- Ctrl-C --------------------------------------------------------------------------------

def run_and_interrupt(code, after_s, tmp_path):
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent(code))
    env = dict(os.environ, PYTHONPATH=str(Path(pc.__file__).resolve().parent.parent))
    p = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    # Wait for the child to say it started the long call, then interrupt it.
    line = p.stdout.readline()
    assert line.strip() == "started", line + p.stderr.read()
    time.sleep(after_s)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    return p.returncode, out, err, time.monotonic() - t0


def test_keyboard_interrupt_during_trace_leaves_no_files(tmp_path):
    code = """
        import photocharge as pc, sys
        s = pc.Sensor.default()
        print("started", flush=True)
        try:
            a = pc.trace(s, photons=200_000_000, seed=1, threads=2)
            a.save("absorption.json")
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(3)
    """
    rc, out, err, dt = run_and_interrupt(code, 1.0, tmp_path)
    assert rc == 3 and "interrupted" in out, err
    assert dt < 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["child.py"]


def test_keyboard_interrupt_during_a_study_leaves_no_folder(tmp_path):
    code = """
        import photocharge as pc, sys
        print("started", flush=True)
        try:
            pc.run_study(None, "results")
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(3)
    """
    rc, out, err, dt = run_and_interrupt(code, 2.0, tmp_path)
    assert rc == 3 and "interrupted" in out, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["child.py"]


# --- README --------------------------------------------------------------------------------

def test_the_readme_python_snippet_runs_and_prints_what_the_readme_shows(tmp_path):
    snippet = subprocess.run([sys.executable, str(SRC / "tests" / "install" / "snippet.py"), str(SRC / "docs" / "tutorials" / "python.md"), "From Python", "python"],
                             capture_output=True, text=True, check=True).stdout
    env = dict(os.environ, PYTHONPATH=str(Path(pc.__file__).resolve().parent.parent))
    r = subprocess.run([sys.executable, "-c", snippet], cwd=SRC, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    shown = subprocess.run([sys.executable, str(SRC / "tests" / "install" / "snippet.py"), str(SRC / "docs" / "tutorials" / "python.md"), "From Python", "text"],
                           capture_output=True, text=True, check=True).stdout
    def lines(t):
        return [l.rstrip() for l in t.splitlines()]

    assert lines(r.stdout) == lines(shown)


def test_run_study_returns_its_paths_and_equals_the_cli(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text("[trace]\nphotons = 20000\nseed = 2\n[emission]\nbias_V = [-1.0, 1.0]\n"
                     "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n")
    r = pc.run_study(study, tmp_path / "py", threads=2)
    assert r.report.is_file() and r.study_json.is_file() and r.figures.is_dir()
    cli("run", study, "--out", tmp_path / "cli", "--threads", 2)
    py_abs = json.loads((r.folder / "absorption.json").read_text())
    cli_abs = json.loads((tmp_path / "cli" / "absorption.json").read_text())
    for j, folder in ((py_abs, "py"), (cli_abs, "cli")):  # the sensor lies in each study's own folder
        assert j["provenance"].pop("sensor").startswith(str(tmp_path / folder))
    assert strip_timing(py_abs) == strip_timing(cli_abs)
    assert r.summary()["stages"]


def test_optimize_returns_its_history_and_equals_the_cli(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text("[trace]\nphotons = 20000\nseed = 4\n[field]\ntransport = \"planar\"\n"
                     "[scenarios]\nlinear = []\nphotoemission = []\n"
                     "[optimize]\nobjective = \"led_tm.tm_absorbed\"\nphotons = 20000\nmax_evaluations = 4\n"
                     "[[optimize.parameter]]\nparameter = \"geometry.sources[led_tm].elevation_deg\"\n"
                     "min = 10.0\nmax = 50.0\nstart = 18.0\n")
    r = pc.optimize(study, tmp_path / "py", threads=2)
    s = r.summary()
    assert s["evaluations"] == len(r.history.columns["evaluation"]) <= 4
    assert r.report.is_file()
    cli("optimize", study, "--out", tmp_path / "cli", "--threads", 2, "--figures", "none")
    c = json.loads((tmp_path / "cli" / "optimize.json").read_text())
    assert c["optimum"] == s["optimum"] and c["start"] == s["start"]
    best = max(r.history.columns["objective"])
    assert s["optimum"]["objective"] == best
    with pytest.raises(pc.InputError, match="has no \\[optimize\\] table"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[trace]\nphotons = 1000\n")
        pc.optimize(bad, tmp_path / "bad")


def test_sensitivity_returns_the_indices_table_and_equals_the_cli(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text("[trace]\nphotons = 20000\nseed = 4\n[field]\ntransport = \"planar\"\n"
                     "[scenarios]\nlinear = []\nphotoemission = []\n"
                     "[uncertainty]\nsamples = 16\n"
                     "[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\n"
                     "distribution = \"normal\"\nmean = 105.0\nsd = 5.0\n"
                     "[[uncertainty.input]]\nparameter = \"emission.sources.led_tm.power_nW\"\n"
                     "distribution = \"normal\"\nmean = 80.0\nsd = 5.0\n")
    r = pc.sensitivity(study, tmp_path / "py", threads=2)
    t = r.indices.columns
    rows = [i for i, (o, inp) in enumerate(zip(t["output"], t["input"])) if o == "rho_neg_mV_per_s" and inp.endswith("led_tm.power_nW")]
    assert len(rows) == 1 and float(t["total"][rows[0]]) == 0.0  # rho- does not depend on led_tm's power
    cli("sensitivity", study, "--out", tmp_path / "cli", "--threads", 2, "--figures", "none")
    assert (tmp_path / "cli" / "sensitivity.csv").read_text() == (tmp_path / "py" / "sensitivity.csv").read_text()
    assert r.summary()["sensitivity"]["rows"] == 16


# --- field ---------------------------------------------------------------------------------

def test_field_matches_the_cli_and_evaluates_the_basis(sensor_dir, tmp_path):
    cli("field", sensor_dir / "sensor.toml", "--max-edge-mm", 2.9, "--out", tmp_path / "cli")
    f = pc.Sensor.load(sensor_dir / "sensor.toml").field(tmp_path / "py", max_edge_mm=2.9)
    cli_json = json.loads((tmp_path / "cli.json").read_text())
    # The same numbers as the command line (only the timings and paths differ).
    assert f.json["capacitance"] == cli_json["capacitance"]
    assert f.conductors[0] == "test_mass" and f.roles["test_mass"] == "test_mass"
    assert len(f.conductors) == len(cli_json["conductors"])
    assert f.maxwell_pF.shape == (len(f.conductors),) * 2
    assert f.C_T_pF == cli_json["capacitance"]["C_T_pF"]
    nodes, cells, basis = f.nodes_m, f.cells, f.basis
    assert nodes.shape == (cli_json["mesh"]["nodes"], 3) and cells.shape == (cli_json["mesh"]["tetrahedra"], 10)
    # At the nodes the interpolation returns the nodal values; combinations are linear.
    pts = nodes[cells[::997, 4]]  # edge midpoints of some cells
    tm = basis["test_mass"][cells[::997, 4]]
    np.testing.assert_allclose(f.potential(pts, {"test_mass": 1.0}), tm, rtol=0, atol=1e-9)
    other = f.conductors[1]
    both = f.potential(pts, {"test_mass": 2.0, other: -1.0})
    np.testing.assert_allclose(both, 2 * tm - basis[other][cells[::997, 4]], rtol=0, atol=1e-9)
    e = f.field(pts, [1.0] + [0.0] * (len(f.conductors) - 1))
    assert e.shape == (len(pts), 3) and np.all(np.isfinite(e))
    # Inside the TM (the origin) is outside the gap: NaN.
    assert math.isnan(f.potential([[0.0, 0.0, 0.0]], {"test_mass": 1.0})[0])
    with pytest.raises(pc.InputError, match="unknown conductor"):
        f.potential(pts, {"nope": 1.0})
    with pytest.raises(pc.InputError, match="one potential per conductor"):
        f.potential(pts, [1.0])
    with pytest.raises(pc.InputError, match=r"\(n, 3\)|points"):
        f.potential(np.zeros((2, 2)), {"test_mass": 1.0})


# --- electrons -----------------------------------------------------------------------------

def test_electrons_match_the_cli_and_return_arrays(sensor_dir, tmp_path):
    cli("trace", sensor_dir / "sensor.toml", "--photons", 20000, "--out", tmp_path / "abs.json")
    cli("field", sensor_dir / "sensor.toml", "--order", 1, "--out", tmp_path / "f")
    config = EMISSION
    cli("electrons", tmp_path / "abs.json", "--field", tmp_path / "f.json", "--config", config, "--electrons", 2000,
        "--vtm", "-1,0,1", "--out", tmp_path / "cli")
    e = pc.electrons(tmp_path / "abs.json", tmp_path / "f.json", config, tmp_path / "py", electrons=2000, vtm_V=[-1, 0, 1],
                     threads=1)
    assert e["rate_e_per_s"].shape == (len(e["modes"]), 3) == e["stderr_e_per_s"].shape == e["planar_field_couplings_rate_e_per_s"].shape == e["discretisation_e_per_s"].shape
    assert e["modes"][:2] == ["led_tm +", "led_tm -"] and list(e["bias_V"][:2]) == [1.0, -1.0]
    # The numbers rates.csv holds (written by the command line on all cores: the same to the digit).
    rows = list(csv.DictReader(open(tmp_path / "cli" / "rates.csv")))
    assert len(rows) == e["rate_e_per_s"].size
    for r in rows:
        i, j = e["modes"].index(r["mode"]), [-1.0, 0.0, 1.0].index(float(r["vtm_V"]))
        assert float(r["rate_e_per_s"]) == pytest.approx(e["rate_e_per_s"][i, j], rel=1e-9, abs=1e-6)
    assert (tmp_path / "py" / "rates.csv").read_text() == (tmp_path / "cli" / "rates.csv").read_text()
    assert set(e["fates"]) == set(e["modes"]) and e["summary"]["schema"] == "photocharge.electrons/1"
    # One mode alone: that mode's row of the full run, to the digit; its source named.
    one = pc.electrons(tmp_path / "abs.json", tmp_path / "f.json", config, electrons=2000, vtm_V=[-1, 0, 1], modes=["led_eh -"])
    assert one["modes"] == ["led_eh -"] and one["sources"] == ["led_eh"]
    assert list(one["rate_e_per_s"][0]) == list(e["rate_e_per_s"][e["modes"].index("led_eh -")])
    with pytest.raises(pc.InputError, match="no mode 'led_eh'"):
        pc.electrons(tmp_path / "abs.json", tmp_path / "f.json", config, electrons=200, modes=["led_eh"])
    with pytest.raises(pc.InputError, match="increase"):
        pc.electrons(tmp_path / "abs.json", tmp_path / "f.json", config, electrons=200, vtm_V=[1, 0])


def test_in_memory_objects_stand_in_for_their_files(tmp_path):
    # The CAP.json dict Sensor.capacitance() returns is a capacitance as its file is.
    cap = json.loads(CAP.read_text())
    from_dict = pc.EmissionModel(ABS, EMISSION, capacitance=cap)
    from_file = pc.EmissionModel(ABS, EMISSION, capacitance=CAP)
    assert from_dict.capacitance_pF == from_file.capacitance_pF
    assert list(from_dict.rate_e_per_s("led_tm", 1.0, [0.0, 0.3])) == list(from_file.rate_e_per_s("led_tm", 1.0, [0.0, 0.3]))
    bad = dict(cap, C_T_pF=-1.0)
    with pytest.raises(pc.InputError, match=r"<capacitance dict>.*C_T_pF"):
        pc.EmissionModel(ABS, EMISSION, capacitance=bad)
    # A model built from pathlib.Path inputs drives a simulation as one built from strings.
    scenario = scenario_dict(EXAMPLES / "photoemission" / "normal.toml")
    scenario["simulation"]["duration_s"] = 20.0
    by_path = pc.simulate(scenario, plant=pc.EmissionModel(Path(ABS), Path(EMISSION), capacitance=Path(CAP)))
    by_str = pc.simulate(scenario, plant=pc.EmissionModel(str(ABS), str(EMISSION), capacitance=str(CAP)))
    assert by_path.metrics["controllers"] == by_str.metrics["controllers"]
