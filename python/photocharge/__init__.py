"""photocharge: UV charge management of free-falling test masses, from Python.

The library behind the ``photocharge`` command line, with the same numbers and files:

- :class:`Sensor` -- a sensor from a SENSOR.toml (:meth:`Sensor.load`) or the parametric LPF-like
  generator (:meth:`Sensor.default`); :meth:`Sensor.inspect`, :meth:`Sensor.capacitance`;
- :func:`trace` -- the Monte Carlo UV ray trace, an :class:`Absorption` (ABSORPTION.json) with
  NumPy arrays;
- :class:`EmissionModel` -- the photoemission model on an absorption table: vectorised rates,
  equilibria, the linearised plant (PLANT.json);
- :func:`simulate` -- a closed-loop scenario (SCENARIO.toml or a dict): time series and metrics;
- :func:`run_study` -- the end-to-end study (``photocharge run``).
- :func:`optimize` -- the study's ``[optimize]`` search (``photocharge optimize``).
- :func:`sensitivity` -- Sobol indices over the study's ``[uncertainty]`` inputs (``photocharge sensitivity``).

Units are SI unless a name says otherwise (``bias_V``, ``power_nW``, ``vtm_mV``), as in the
files. Bad input raises :class:`InputError` (a ``ValueError``) with the command line's one-line
message (``file:line:col: what``; a dict given in place of a file is named ``<... dict>`` and
the key path). Long calls release the GIL and stop on Ctrl-C (``KeyboardInterrupt``) without
writing anything.
"""
from __future__ import annotations

import json as _json
import os as _os
import tomllib as _tomllib
import warnings as _warnings
from dataclasses import dataclass as _dataclass
from pathlib import Path as _Path
from typing import Any as _Any, Callable as _Callable, Mapping as _Mapping, Optional as _Optional, Sequence as _Sequence, Union as _Union

import numpy as _np

del annotations  # the __future__ feature stays on; the name is not the package's

from . import _core

__all__ = [
    "Absorption",
    "EmissionModel",
    "Field",
    "InputError",
    "PhotochargeWarning",
    "Sensor",
    "Simulation",
    "StudyResult",
    "default_grs_config",
    "electrons",
    "run_study",
    "optimize",
    "OptimizeResult",
    "sensitivity",
    "SensitivityResult",
    "simulate",
    "sweep",
    "Table",
    "trace",
    "__version__",
]

__version__: str = _core.version

InputError = _core.InputError
InputError.__module__ = "photocharge"
InputError.__doc__ = (
    "Bad input: a file, a key or a value. A ValueError whose message is the command line's "
    "one line, 'file:line:col: what'."
)

PathLike = _Union[str, "_os.PathLike[str]"]
Config = _Union[PathLike, _Mapping[str, _Any]]


class PhotochargeWarning(UserWarning):
    """A check that may be meant (the command line prints it as 'photocharge: warning: ...')."""


def _warn(messages: _Sequence[str]) -> None:
    for m in messages:
        _warnings.warn(m, PhotochargeWarning, stacklevel=3)


def _find_binary() -> _Optional[str]:
    """The photocharge executable beside this package (build tree or installed prefix)."""
    here = _Path(__file__).resolve().parent
    for candidate in (here.parent.parent / "bin" / "photocharge",            # build/<preset>/python/photocharge
                      here.parents[3] / "bin" / "photocharge" if len(here.parents) > 3 else None):  # <prefix>/lib/pythonX.Y/site-packages/photocharge
        if candidate is not None and candidate.is_file() and _os.access(candidate, _os.X_OK):
            return str(candidate)
    return None


# Meshes other than OBJ/PLY are imported by assimp in a helper process (the photocharge binary),
# which guards against importer hangs; without the binary the import runs in this process.
_BINARY = _find_binary()
if _BINARY:
    _core.set_mesh_import_helper(_BINARY)


def _whole(name: str, v: _Any, lo: int, hi: int) -> int:
    """A whole number in [lo, hi]: bool, a fraction or a string is refused, never rounded."""
    if isinstance(v, (bool, _np.bool_)) or not isinstance(v, (int, _np.integer)):
        if isinstance(v, (float, _np.floating)) and float(v).is_integer():
            v = int(v)
        else:
            raise InputError(f"{name} must be a whole number in {lo}..{hi}, not {v!r}")
    if not lo <= int(v) <= hi:
        raise InputError(f"{name} must be a whole number in {lo}..{hi}, not {v!r}")
    return int(v)


def _real(name: str, v: _Any) -> float:
    """A real number: bool, complex and strings are refused."""
    if isinstance(v, (bool, _np.bool_)) or not isinstance(v, (int, float, _np.integer, _np.floating)):
        raise InputError(f"{name} must be a real number, not {v!r}")
    return float(v)


def _real_array(name: str, v: _Any) -> _np.ndarray:
    """Potentials as a C-contiguous float64 array, any layout; complex, boolean or non-numeric
    input is refused rather than cast."""
    a = _np.asarray(v)
    if a.dtype.kind not in "iuf":
        raise InputError(f"{name} must be real numbers (int or float), not dtype {a.dtype}")
    return _np.ascontiguousarray(a, dtype=_np.float64)


def _path(p: PathLike) -> str:
    return _os.fspath(p)


def _config(c: Config) -> _Union[str, dict]:
    if isinstance(c, _Mapping):
        return dict(c)
    return _os.fspath(c)


def _pandas() -> _Any:
    try:
        import pandas
    except ImportError:
        raise ImportError("to_pandas() needs pandas (Debian: python3-pandas)") from None
    return pandas


class Table:
    """A table of named columns (a CSV the command line writes): :attr:`columns` maps each
    column's name (units in the name, as in the file) to a NumPy array, float where every
    non-empty cell is a number (empty cells NaN), else strings."""

    def __init__(self, columns: _Mapping[str, _Any]) -> None:
        self.columns: dict = dict(columns)

    @classmethod
    def read_csv(cls, path: PathLike) -> "Table":
        """Reads a CSV with one header line (no quoting beyond the command line's own)."""
        import csv
        with open(_path(path), newline="") as f:
            rows = list(csv.reader(f))
        if not rows:
            raise InputError(f"{_path(path)}: empty table")
        head, body = rows[0], rows[1:]
        cols = {}
        for i, h in enumerate(head):
            cells = [r[i] if i < len(r) else "" for r in body]
            try:
                cols[h] = _np.array([float(c) if c != "" else _np.nan for c in cells], dtype=float)
            except ValueError:
                cols[h] = _np.array(cells, dtype=object)
        return cls(cols)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> _np.ndarray:
        return self.columns[name]

    def to_pandas(self) -> _Any:
        """The table as a pandas DataFrame (one column per quantity; needs python3-pandas)."""
        return _pandas().DataFrame(self.columns)

    def __repr__(self) -> str:
        return f"photocharge.Table({len(self)} rows, {len(self.columns)} columns)"


def default_grs_config() -> dict:
    """The built-in LPF-like sensor's generator configuration as a dict (GRS.toml's tables, mm).

    Change entries and pass them to :meth:`Sensor.default`, for example::

        cfg = photocharge.default_grs_config()
        cfg["sources"][0]["elevation_deg"] = 25.0
        sensor = photocharge.Sensor.default(sources=cfg["sources"])
    """
    return _tomllib.loads(_core.default_grs_toml())


class Sensor:
    """A sensor: the mesh, its surfaces (body, electrode role, material) and its UV sources."""

    def __init__(self, core: "_core.Sensor") -> None:
        self._core = core
        _warn(core.warnings())

    @classmethod
    def load(cls, path: PathLike) -> "Sensor":
        """Reads a SENSOR.toml and its mesh (relative paths against the file's folder)."""
        return cls(_core.Sensor.load(_path(path)))

    @classmethod
    def default(cls, **grs_overrides: _Any) -> "Sensor":
        """The parametric LPF-like sensor, built in memory.

        Keyword arguments are GRS.toml's tables (see :func:`default_grs_config`), for example
        ``gaps={"x_mm": 4.5}``, ``mesh={"max_edge_mm": 3}`` or ``sources=[...]``; a list
        (``electrodes``, ``ports``, ``sources``) replaces the default list.
        """
        return cls(_core.Sensor.generate(grs_overrides if grs_overrides else None))

    @property
    def path(self) -> str:
        """The SENSOR.toml (``<Sensor.default>`` for a generated sensor)."""
        return self._core.path

    @property
    def mesh_sha256(self) -> str:
        """SHA-256 of the mesh file (of its OBJ export for a generated sensor)."""
        return self._core.mesh_sha256

    @property
    def grs_config(self) -> _Optional[dict]:
        """The generator configuration of a generated sensor (None for a loaded one)."""
        text = self._core.grs_toml
        return None if text is None else _tomllib.loads(text)

    def inspect(self) -> dict:
        """Surfaces, pairs, the parallel-plate capacitance, sources and mesh checks, as
        ``photocharge inspect --json`` prints them (lengths in m, areas in m^2, C in pF)."""
        return _json.loads(self._core.inspect_json())

    def mesh(self) -> dict:
        """The mesh as arrays: ``vertices_m`` (n x 3), ``triangles`` (m x 3 vertex indices),
        ``triangle_surface`` (m, index into ``surface_names``) and ``surface_names``."""
        return self._core.mesh()

    def save(self, folder: PathLike, format: str = "obj") -> None:
        """Writes a generated sensor as ``folder/sensor.toml`` and ``folder/sensor.<format>``
        (obj | glb | stl, mm), as ``photocharge geometry --out`` does."""
        self._core.save(_path(folder), format)

    def capacitance(self, target_rel_stderr: float = 2e-3, seed: int = 1, threads: int = 0,
                    max_walks: int = 100_000_000,
                    progress: _Optional[_Callable[[float], None]] = None) -> dict:
        """The TM's capacitance to every housing surface from the mesh (walk on spheres): the
        content of CAP.json (``photocharge capacitance``) as a dict. Save it with
        :func:`json.dump` or pass the CLI's CAP.json to :class:`EmissionModel`."""
        return _json.loads(self._core.capacitance_json(_real("target_rel_stderr", target_rel_stderr),
                                                      _whole("seed", seed, 0, 2**63 - 1),
                                                      _whole("threads", threads, 0, 2**31 - 1),
                                                      _whole("max_walks", max_walks, 1, 10**12), progress))

    def field(self, out: PathLike, max_edge_mm: float = 0.0, rim_edge_mm: float = 0.0, order: int = 2,
              threads: int = 0) -> "Field":
        """The sensor's electrostatic field by finite elements, as ``photocharge field``: writes
        ``out.vtu`` and ``out.json`` (``out`` is a stem) and returns them read back as a
        :class:`Field`. ``max_edge_mm`` 0: half the smallest TM-housing gap; ``rim_edge_mm`` 0: a
        quarter of the edge."""
        stem = _path(out)
        for ext in (".json", ".vtu"):
            if stem.endswith(ext):
                stem = stem[: -len(ext)]
        self._core.field_json(stem, _real("max_edge_mm", max_edge_mm), _real("rim_edge_mm", rim_edge_mm),
                              _whole("order", order, 1, 2), _whole("threads", threads, 0, 2**31 - 1))
        return Field.load(stem + ".json")

    def __repr__(self) -> str:
        return f"photocharge.Sensor({self.path!r})"


class Field:
    """A sensor's field (FIELD.json, photocharge.field/1, with FIELD.vtu beside it): the basis
    potential of each conductor (that conductor at 1 V, every other at 0 V; the housing's ground
    surfaces at 0 V) on the nodes of a tetrahedral mesh of the gap, and the Maxwell capacitance
    matrix. Any field of the sensor is the basis combined with the conductors' potentials."""

    def __init__(self, core: "_core.Field") -> None:
        self._core = core
        self._json = _json.loads(core.json)
        self._arrays: _Optional[dict] = None

    @classmethod
    def load(cls, path: PathLike) -> "Field":
        """Reads FIELD.json and the VTU it names."""
        return cls(_core.Field(_path(path)))

    @property
    def json(self) -> dict:
        """FIELD.json as a dict."""
        return self._json

    @property
    def conductors(self) -> list[str]:
        """The conductors' names in basis order (the TM first)."""
        return [n for n, _ in self._core.conductors]

    @property
    def roles(self) -> dict[str, str]:
        """Each conductor's role: ``test_mass`` or its electrode role."""
        return {n: r for n, r in self._core.conductors}

    @property
    def maxwell_pF(self) -> _np.ndarray:
        """The Maxwell capacitance matrix (conductors x conductors, pF)."""
        return _np.array(self._json["capacitance"]["maxwell_pF"], dtype=float)

    @property
    def C_T_pF(self) -> float:
        """The TM's capacitance to everything (pF)."""
        return float(self._json["capacitance"]["C_T_pF"])

    def _load_arrays(self) -> dict:
        if self._arrays is None:
            self._arrays = self._core.arrays()
        return self._arrays

    @property
    def nodes_m(self) -> _np.ndarray:
        """The mesh's nodes (n x 3, m): the vertices, then (P2) the edges' midpoints."""
        return self._load_arrays()["nodes_m"]

    @property
    def cells(self) -> _np.ndarray:
        """The cells' nodes (m x 4 for P1, m x 10 for P2, VTK's node order)."""
        return self._load_arrays()["cells"]

    @property
    def basis(self) -> dict[str, _np.ndarray]:
        """Per conductor, its basis potential at the nodes (V per V)."""
        return self._load_arrays()["basis"]

    def _volts(self, volts: _Union[_Mapping[str, float], _Sequence[float]]) -> list[float]:
        names = self.conductors
        if isinstance(volts, _Mapping):
            unknown = sorted(set(volts) - set(names))
            if unknown:
                raise InputError(f"unknown conductor(s) {unknown}: the field has {names}")
            return [_real(f"volts[{n!r}]", volts.get(n, 0.0)) for n in names]
        v = [_real(f"volts[{i}]", x) for i, x in enumerate(volts)]
        if len(v) != len(names):
            raise InputError(f"one potential per conductor is needed ({len(names)}: {names}), not {len(v)}")
        return v

    @staticmethod
    def _points(points_m: _Any) -> _np.ndarray:
        a = _real_array("points_m", points_m)
        if a.ndim == 1 and a.size == 3:
            a = a.reshape(1, 3)
        if a.ndim != 2 or a.shape[1] != 3:
            raise InputError(f"points_m must be an (n, 3) array of metres, not shape {a.shape}")
        return a

    def potential(self, points_m: _Any, volts: _Union[_Mapping[str, float], _Sequence[float]]) -> _np.ndarray:
        """The potential (V) at points (n x 3, m) for the conductors' potentials (a mapping from
        name to V, absent ones 0, or one value per conductor); NaN outside the gap."""
        return self._core.potential(self._points(points_m), self._volts(volts))

    def field(self, points_m: _Any, volts: _Union[_Mapping[str, float], _Sequence[float]]) -> _np.ndarray:
        """E = -grad(potential) (n x 3, V/m) at points (n x 3, m); NaN outside the gap."""
        return self._core.field(self._points(points_m), self._volts(volts))

    def __repr__(self) -> str:
        return f"photocharge.Field({len(self.conductors)} conductors, C_T = {self.C_T_pF:.4g} pF)"


class Absorption:
    """An absorption table (ABSORPTION.json, photocharge.absorption/1): per source the fractions
    of its emitted power absorbed by each surface and each (TM, housing) pair, with batch-means
    standard errors and per-wavelength spectra.

    Arrays (rows are :attr:`sources`): :attr:`surface_absorbed`, :attr:`surface_stderr`
    (columns :attr:`surfaces`), :attr:`pair_tm_absorbed`, :attr:`pair_housing_absorbed` and
    their stderrs (columns :attr:`pairs`), :attr:`pair_tm_spectrum` (sources x pairs x
    wavelength bins :attr:`wavelength_nm`), :attr:`test_mass_absorbed`,
    :attr:`housing_absorbed`, :attr:`escaped`; :attr:`triangle_absorbed` (sources x
    triangles, fractions) when traced with ``triangle_map=True``. :attr:`data` is the JSON.
    """

    def __init__(self, text: str, name: str = "<Absorption>",
                 triangle_absorbed: _Optional[_np.ndarray] = None) -> None:
        _core.absorption_check(text, name)
        self._text = text
        self.name = name
        self.data: dict = _json.loads(text)
        self.triangle_absorbed: _Optional[_np.ndarray] = triangle_absorbed
        src = self.data["sources"]
        self.sources: list[str] = [s["name"] for s in src]
        self.surfaces: list[str] = [s["name"] for s in self.data["surfaces"]]
        self.pairs: list[str] = [p["housing"] for p in self.data["pairs"]]
        self.wavelength_nm = _np.asarray(self.data["wavelength_bins_nm"], dtype=float)

        def table(key_list: str, key: str, order: list[str], name_key: str) -> _np.ndarray:
            out = _np.zeros((len(src), len(order)))
            index = {n: i for i, n in enumerate(order)}
            for r, s in enumerate(src):
                for e in s[key_list]:
                    out[r, index[e[name_key]]] = e[key]
            return out

        self.surface_absorbed = table("surfaces", "absorbed", self.surfaces, "name")
        self.surface_stderr = table("surfaces", "stderr", self.surfaces, "name")
        self.pair_tm_absorbed = table("pairs", "tm_absorbed", self.pairs, "housing")
        self.pair_housing_absorbed = table("pairs", "housing_absorbed", self.pairs, "housing")
        self.pair_tm_stderr = table("pairs", "tm_stderr", self.pairs, "housing")
        self.pair_housing_stderr = table("pairs", "housing_stderr", self.pairs, "housing")
        nb = len(self.wavelength_nm)
        self.pair_tm_spectrum = _np.zeros((len(src), len(self.pairs), nb))
        self.pair_housing_spectrum = _np.zeros((len(src), len(self.pairs), nb))
        pindex = {n: i for i, n in enumerate(self.pairs)}
        for r, s in enumerate(src):
            for p in s["pairs"]:
                self.pair_tm_spectrum[r, pindex[p["housing"]]] = p["tm_spectrum"]
                self.pair_housing_spectrum[r, pindex[p["housing"]]] = p["housing_spectrum"]
        self.test_mass_absorbed = _np.array([s["test_mass_absorbed"] for s in src])
        self.test_mass_stderr = _np.array([s["test_mass_stderr"] for s in src])
        self.housing_absorbed = _np.array([s["housing_absorbed"] for s in src])
        self.housing_stderr = _np.array([s["housing_stderr"] for s in src])
        self.escaped = _np.array([s["escaped"] for s in src])
        self.photons = _np.array([s["photons"] for s in src], dtype=_np.int64)

    @classmethod
    def load(cls, path: PathLike) -> "Absorption":
        """Reads and validates an ABSORPTION.json (as ``photocharge emission`` does)."""
        p = _path(path)
        return cls(_core.absorption_load(p), p)

    def save(self, path: PathLike) -> None:
        """Writes the table as ABSORPTION.json, byte for byte what ``photocharge trace --out``
        writes for the same inputs (atomically: a failure leaves no partial file)."""
        _core.write_json(_path(path), self._text, self.name)

    def table(self, format: str = "md") -> str:
        """The review tables as ``photocharge table`` prints them: md | csv | split."""
        return _core.absorption_tables(self._text, format)

    def to_pandas(self) -> _Any:
        """One row per source: ``source``, ``photons``, ``test_mass_absorbed_fraction``,
        ``test_mass_stderr_fraction``, ``housing_absorbed_fraction``, ``housing_stderr_fraction``,
        ``escaped_fraction`` and ``<surface>.absorbed_fraction`` per surface (fractions of the
        source's emitted power; needs python3-pandas)."""
        cols = {"source": self.sources, "photons": self.photons,
                "test_mass_absorbed_fraction": self.test_mass_absorbed, "test_mass_stderr_fraction": self.test_mass_stderr,
                "housing_absorbed_fraction": self.housing_absorbed, "housing_stderr_fraction": self.housing_stderr,
                "escaped_fraction": self.escaped}
        for j, name in enumerate(self.surfaces):
            cols[f"{name}.absorbed_fraction"] = self.surface_absorbed[:, j]
        return _pandas().DataFrame(cols)

    def fraction(self, source: str, surface: str) -> float:
        """The fraction of ``source``'s emitted power absorbed by ``surface``."""
        return float(self.surface_absorbed[self.sources.index(source), self.surfaces.index(surface)])

    def __repr__(self) -> str:
        return f"photocharge.Absorption({self.name!r}, sources={self.sources})"


def trace(sensor: Sensor, photons: int = 1_000_000, seed: int = 1, threads: int = 0,
          target_stderr: float = 0.0, max_photons: int = 100_000_000, triangle_map: bool = False,
          progress: _Optional[_Callable[[float], None]] = None) -> Absorption:
    """Monte Carlo UV ray trace of every source of ``sensor`` (``photocharge trace``).

    ``photons`` per source; the same ``seed`` gives the same table for any ``threads`` (0 = all
    cores). ``target_stderr`` > 0 traces on (up to ``max_photons`` per source) until every
    surface absorbing > 1 % has a standard error below it. ``triangle_map`` keeps the
    per-triangle absorbed fractions (:attr:`Absorption.triangle_absorbed`). ``progress`` is
    called with the fraction done (an exception it raises stops the trace).
    """
    if not isinstance(sensor, Sensor):
        raise TypeError("trace: sensor must be a photocharge.Sensor")
    if isinstance(seed, bool) or not isinstance(seed, (int, _np.integer)) or not 0 <= seed <= 2**63 - 1:
        raise InputError("seed must be a whole number in 0..9223372036854775807")
    text, tri = _core.trace(sensor._core, _whole("photons", photons, 1, 10**12), int(seed),
                            _whole("threads", threads, 0, 2**31 - 1), _real("target_stderr", target_stderr),
                            _whole("max_photons", max_photons, 1, 10**12), bool(triangle_map), progress)
    a = Absorption(text, "<trace>", tri)
    _warn(_core.absorption_warnings(text))
    return a


class EmissionModel:
    """The photoemission model (paper eqs. 1-30 and the physics beyond) on an absorption table.

    ``config`` is an EMISSION.toml path or a dict of its tables (relative paths in a dict are
    against the current folder); ``capacitance`` a CAP.json (``photocharge capacitance``) for the
    field C_T and the TM's couplings (without it: the parallel-plate estimates, with a warning),
    or the dict :meth:`Sensor.capacitance` returns.
    """

    def __init__(self, absorption: _Union[Absorption, PathLike], config: Config,
                 capacitance: _Union[_Mapping[str, _Any], PathLike, None] = None) -> None:
        if not isinstance(absorption, Absorption):
            absorption = Absorption.load(absorption)
        self.absorption = absorption
        self._config = config
        self._capacitance = capacitance
        cap = capacitance if capacitance is None or isinstance(capacitance, _Mapping) else _path(capacitance)
        self._core = _core.EmissionModel(absorption._text, absorption.name, _config(config),
                                         dict(cap) if isinstance(cap, _Mapping) else cap)
        _warn(self._core.warnings)

    @property
    def sources(self) -> list[str]:
        return list(self._core.sources)

    @property
    def capacitance_pF(self) -> float:
        """C_T used by the model (pF)."""
        return self._core.capacitance_pF

    def power_nW(self, source: str) -> float:
        """The configured power of a source (nW)."""
        return self._core.power_nW(source)

    def rate_e_per_s(self, source: str, bias_V: float, vtm_V: _Any,
                     power_nW: _Optional[float] = None) -> _np.ndarray:
        """Net charging rate of the TM (elementary charges per second; positive charges it
        positively) at every TM potential in ``vtm_V`` (V, any shape), for ``source`` at its
        configured power (or ``power_nW``) and the electrode bias ``bias_V``. Vectorised: one
        C++ loop, the GIL released."""
        return self._core.evaluate(source, _real("bias_V", bias_V), _real_array("vtm_V", vtm_V),
                                   None if power_nW is None else _real("power_nW", power_nW), False)

    def dvdt_V_per_s(self, source: str, bias_V: float, vtm_V: _Any,
                     power_nW: _Optional[float] = None) -> _np.ndarray:
        """dV_TM/dt (V/s) = e * rate / C_T at every potential in ``vtm_V``."""
        return self._core.evaluate(source, _real("bias_V", bias_V), _real_array("vtm_V", vtm_V),
                                   None if power_nW is None else _real("power_nW", power_nW), True)

    def equilibria(self, source: str, bias_V: float, vmin_V: float = -5.0, vmax_V: float = 5.0,
                   step_V: float = 0.01, power_nW: _Optional[float] = None) -> list[dict]:
        """Every potential in [vmin_V, vmax_V] where the rate vanishes: dicts with ``vtm_V``,
        ``stable`` (slope < 0) and ``slope_per_s`` (d(dV/dt)/dV)."""
        return self._core.equilibria(source, float(bias_V), float(vmin_V), float(step_V), float(vmax_V), power_nW)

    def curves(self, sources: _Optional[_Sequence[str]] = None, biases_V: _Sequence[float] = (-4, -3, -2, -1, 0, 1, 2, 3, 4),
               vmin_V: float = -5.0, step_V: float = 0.01, vmax_V: float = 5.0) -> tuple[str, list]:
        """The discharge curves as ``photocharge emission`` writes them: curves.csv's text and
        equilibria.json's ``equilibria`` list."""
        r = _json.loads(self._core.curves_json(list(sources) if sources else self.sources, [float(b) for b in biases_V],
                                              float(vmin_V), float(step_V), float(vmax_V)))
        return r["csv"], r["equilibria"]

    def linearize(self, vtm_V: float = 0.0, max_power_nW: float = 0.0) -> dict:
        """The linearised actuator modes and the switching-principle summary at ``vtm_V``: the
        content of PLANT.json (``photocharge linearize``); ``max_power_nW`` > 0 adds the
        authority at that LED power cap. Save it with :func:`save_json` for a scenario."""
        return _json.loads(self._core.linearize_json(float(vtm_V), float(max_power_nW)))


def save_json(path: PathLike, content: _Mapping[str, _Any]) -> None:
    """Writes a dict as the command line writes its JSON files (PLANT.json, CAP.json): one-space
    indent, every number checked finite, atomically."""
    try:
        text = _json.dumps(content, allow_nan=False)
    except ValueError as e:
        raise InputError(f"{_path(path)}: {e} (every number must be finite)") from None
    _core.write_json(_path(path), text, _path(path))


__all__.append("save_json")


@_dataclass
class Simulation:
    """A closed-loop run: ``series`` maps timeseries.csv's column names (``t_s``,
    ``reference_mV``, ``<controller>.vtm_mV``, ``.u_mV_per_s``, ``.error_mV``,
    ``.fhat_mV_per_s``, ``charging_e_per_s``, ``uv_power``, ``quantum_yield``) to NumPy arrays;
    ``metrics`` is metrics.json's content."""

    series: dict
    metrics: dict

    def to_pandas(self) -> _Any:
        """The time series as a pandas DataFrame, one column per timeseries.csv column (``t_s``,
        ``reference_mV``, ``<controller>.vtm_mV``, ...; needs python3-pandas)."""
        return _pandas().DataFrame(self.series)

    def controller(self, name: str) -> dict:
        """The metrics of one controller."""
        for c in self.metrics["controllers"]:
            if c["name"] == name:
                return c
        raise KeyError(name)


def _scenario_tables(scenario: Config) -> dict:
    """A scenario as a dict whose file references are absolute (a SCENARIO.toml's are against
    its folder), ready for objects to be put in place of its files."""
    if isinstance(scenario, _Mapping):
        d = {k: (dict(v) if isinstance(v, _Mapping) else list(v) if isinstance(v, list) else v) for k, v in scenario.items()}
        base = _Path.cwd()
    else:
        path = _Path(_path(scenario))
        try:
            with open(path, "rb") as f:
                d = _tomllib.load(f)
        except (OSError, _tomllib.TOMLDecodeError, UnicodeDecodeError):
            _core.simulate(str(path), None, 1)  # the command line's own error for this file
            raise
        base = path.parent

    def absolute(v: _Any) -> _Any:
        return str(base / v) if isinstance(v, (str, _os.PathLike)) and not _Path(v).is_absolute() else v

    plant = d.get("plant")
    if isinstance(plant, dict):
        for key in ("absorption", "emission", "capacitance"):
            if key in plant:
                plant[key] = absolute(plant[key])
    if isinstance(d.get("controllers"), list):
        d["controllers"] = [dict(c) if isinstance(c, _Mapping) else c for c in d["controllers"]]
        for c in d["controllers"]:
            if isinstance(c, dict) and "model" in c:
                c["model"] = absolute(c["model"])
    for name, table in list(d.items()):
        if isinstance(table, _Mapping):
            for k, v in table.items():
                if isinstance(v, _Mapping) and "file" in v:
                    table = d[name] = dict(table)
                    table[k] = dict(v, file=absolute(v["file"]))
    return d


def _materialise(d: dict, folder: _Path) -> None:
    """Writes the in-memory objects of a scenario dict (Absorption, EmissionModel, a CAP.json or
    PLANT.json dict, an emission config dict) into ``folder`` and names them by path."""
    plant = d.get("plant")
    if isinstance(plant, dict):
        em = plant.get("emission")
        if isinstance(em, EmissionModel):
            plant.setdefault("absorption", em.absorption)
            if em._capacitance is not None:
                plant.setdefault("capacitance", em._capacitance)
            plant["emission"] = em._config
        for key, name in (("absorption", "absorption.json"), ("emission", "emission.toml"), ("capacitance", "capacitance.json")):
            v = plant.get(key)
            target = folder / name
            if isinstance(v, Absorption):
                target.write_text(v._text)
            elif isinstance(v, _Mapping) and key == "emission":
                target.write_text(_core.toml_text(dict(v), "scenario.plant.emission"))
            elif isinstance(v, _Mapping):
                target.write_text(_json.dumps(v, allow_nan=False))
            else:
                if isinstance(v, _os.PathLike):  # a pathlib.Path the model was built with
                    plant[key] = _path(v)
                continue
            plant[key] = str(target)
    for i, c in enumerate(d.get("controllers") or []):
        if not isinstance(c, dict):
            continue
        m = c.get("model")
        if isinstance(m, EmissionModel):
            m = m.linearize()
        if isinstance(m, _Mapping):
            target = folder / f"plant-{i}.json"
            target.write_text(_json.dumps(m, allow_nan=False))
            c["model"] = str(target)


def _modes(modes: _Optional[_Sequence[str]]) -> list:
    if modes is None:
        return []
    if isinstance(modes, str) or not all(isinstance(m, str) for m in modes):
        raise InputError("modes: a list of mode names such as 'led_tm +'")
    return list(modes)


def electrons(absorption: PathLike, field: PathLike, config: PathLike, out: _Optional[PathLike] = None, *,
              electrons: _Optional[int] = None, vtm_V: _Optional[_Sequence[float]] = None, seed: _Optional[int] = None,
              threads: int = 0, sensor: _Optional[PathLike] = None, trajectories: int = 200,
              modes: _Optional[_Sequence[str]] = None) -> dict:
    """Photoelectrons through the sensor's field, as ``photocharge electrons``: the trace of the
    ABSORPTION.json rerun with every absorption recorded, electrons launched from those points
    (yields, energy and angular laws of the EMISSION.toml) and flown through the FIELD.json's
    basis, per mode (source, bias sign) and V_TM. Returns a dict of arrays: ``vtm_V`` (n),
    ``modes`` and ``sources`` (names, m), ``bias_V`` (m), ``rate_e_per_s``, ``stderr_e_per_s`` and
    ``planar_field_couplings_rate_e_per_s`` (m x n), ``fates`` (per mode name: the rows of fates.csv as dicts) and
    ``summary`` (electrons.json as a dict). With ``out`` the folder is written as the command
    line writes it. ``electrons`` (per source) and ``seed`` default to the config's
    ``[electrons]``; ``vtm_V`` to -2:0.1:2 V; ``sensor`` to the one FIELD.json names; ``modes``
    (names such as ``"led_tm +"``) to every source at both bias signs."""
    grid = list(vtm_V) if vtm_V is not None else [round(-2.0 + 0.1 * i, 12) for i in range(41)]
    grid = [_real("vtm_V", v) for v in grid]
    d = _core.electrons(_path(absorption), _path(field), _path(config), _path(sensor) if sensor is not None else "",
                        _path(out) if out is not None else "",
                        _whole("electrons", electrons, 100, 10**9) if electrons is not None else 0, grid,
                        _whole("seed", seed, 0, 2**53) if seed is not None else -1, _whole("threads", threads, 0, 2**31 - 1),
                        _whole("trajectories", trajectories, 0, 100000), _modes(modes))
    summary = _json.loads(d["summary"])
    return {"vtm_V": d["vtm_V"], "modes": list(d["modes"]), "sources": list(d["sources"]), "bias_V": d["bias_V"],
            "rate_e_per_s": d["rate_e_per_s"], "stderr_e_per_s": d["stderr_e_per_s"],
            "planar_field_couplings_rate_e_per_s": d["planar_field_couplings_rate_e_per_s"],
            "discretisation_e_per_s": d["discretisation_e_per_s"],
            "fates": {m["mode"]: m["fates"] for m in summary["modes"]}, "summary": summary}


def simulate(scenario: Config, out: _Optional[PathLike] = None, threads: int = 0, *,
             absorption: _Union[Absorption, PathLike, None] = None,
             emission: _Union[EmissionModel, Config, None] = None,
             capacitance: _Union[_Mapping[str, _Any], PathLike, None] = None,
             plant: _Union[EmissionModel, _Mapping[str, _Any], PathLike, None] = None) -> Simulation:
    """Runs a closed-loop scenario (``photocharge simulate``): a SCENARIO.toml path or a dict of
    its tables (relative paths in a dict against the current folder). With ``out``, also writes
    timeseries.csv and metrics.json there, as the command line does; without it nothing is
    written. With ``[ensemble] seeds = N`` the N noise realisations run on ``threads`` workers
    (0 = all cores); ``series`` is the first (the scenario's seed) and ``metrics["ensemble"]``
    holds every metric's mean, std and 5/50/95 % quantiles.

    The objects this module returns stand in for the scenario's files, as keywords or as values
    in the dict: ``absorption`` (an :class:`Absorption`: ``[plant] absorption``), ``emission``
    (an :class:`EmissionModel`, which brings its table, config and capacitance, or an emission
    config), ``capacitance`` (a CAP.json dict from :meth:`Sensor.capacitance` or a path), and
    ``plant``: an :class:`EmissionModel` (the physical plant, and its linearisation as the model
    of every controller that names one) or a PLANT.json dict from
    :meth:`EmissionModel.linearize` (the controllers' model)."""
    threads = _whole("threads", threads, 0, 2**31 - 1)
    given = {"absorption": absorption, "emission": emission, "capacitance": capacitance}
    objects = any(v is not None for v in (absorption, emission, capacitance, plant))

    def has_object(v: _Any) -> bool:
        if isinstance(v, (Absorption, EmissionModel)):
            return True
        if isinstance(v, _Mapping):
            return any(has_object(x) for x in v.values())
        if isinstance(v, list):
            return any(has_object(x) for x in v)
        return False

    if isinstance(scenario, _Mapping):
        objects = objects or has_object(scenario.get("plant")) or has_object(scenario.get("controllers"))
    if not objects:
        series, metrics, warns = _core.simulate(_config(scenario), None if out is None else _path(out), threads)
        _warn(warns)
        return Simulation(series, _json.loads(metrics))
    d = _scenario_tables(scenario)
    table = d.setdefault("plant", {})
    if not isinstance(table, dict):
        raise InputError("scenario.plant: expected a table")
    if isinstance(plant, EmissionModel):
        given["emission"] = given["emission"] or plant
    for key, v in given.items():
        if v is not None:
            table[key] = v if isinstance(v, (Absorption, EmissionModel, _Mapping)) else _path(v)
    if plant is not None:
        model = plant if isinstance(plant, (EmissionModel, _Mapping)) else _path(plant)
        for c in d.get("controllers") or []:
            if isinstance(c, dict) and "model" in c:
                c["model"] = model
    import tempfile  # only here: the scratch folder of the objects' files, gone after the run
    with tempfile.TemporaryDirectory(prefix="photocharge-simulate-") as tmp:
        _materialise(d, _Path(tmp))
        series, metrics, warns = _core.simulate(d, None if out is None else _path(out), threads)
    _warn(warns)
    return Simulation(series, _json.loads(metrics))


@_dataclass
class StudyResult:
    """Where a study put its results."""

    folder: _Path
    report: _Path
    study_json: _Path
    figures: _Path

    def summary(self) -> dict:
        """study.json's content."""
        return _json.loads(self.study_json.read_text())

    def sweep(self) -> _Optional[Table]:
        """sweep/sweep.csv as a :class:`Table` (None for a study without [[sweep]] blocks)."""
        p = self.folder / "sweep" / "sweep.csv"
        return Table.read_csv(p) if p.exists() else None


def run_study(study: _Optional[PathLike] = None, out: PathLike = "photocharge-results", threads: int = 0) -> StudyResult:
    """The end-to-end study (``photocharge run``): a STUDY.toml, or None for the built-in study on
    the default sensor, into the folder ``out`` (replaced only when the run completes)."""
    rc = _core.run_study(None if study is None else _path(study), _path(out), _whole("threads", threads, 0, 2**31 - 1))
    if rc != 0:
        raise RuntimeError(f"photocharge run ended with status {rc}")
    folder = _Path(out)
    return StudyResult(folder, folder / "report.md", folder / "study.json", folder / "figures")


@_dataclass
class OptimizeResult:
    """What ``photocharge optimize`` found and where it put it."""

    folder: _Path
    report: _Path
    optimize_json: _Path
    history: Table

    def summary(self) -> dict:
        """optimize.json's content: the start, the optimum (``x``, ``objective`` and its error),
        the evaluations and why the search stopped."""
        return _json.loads(self.optimize_json.read_text())


def optimize(study: PathLike, out: PathLike = "photocharge-optimum", threads: int = 0) -> OptimizeResult:
    """The study's ``[optimize]`` search (``photocharge optimize``) into the folder ``out``
    (replaced only when the search completes); ``history`` is history.csv (one row per
    evaluation: the parameters, the objective, feasibility, the best so far and the point's
    sweep.csv columns)."""
    rc = _core.run_optimize(_path(study), _path(out), _whole("threads", threads, 0, 2**31 - 1))
    if rc != 0:
        raise RuntimeError(f"photocharge optimize ended with status {rc}")
    folder = _Path(out)
    return OptimizeResult(folder, folder / "report.md", folder / "optimize.json", Table.read_csv(folder / "history.csv"))


@_dataclass
class SensitivityResult:
    """What ``photocharge sensitivity`` computed and where it put it."""

    folder: _Path
    report: _Path
    uncertainty_json: _Path
    indices: Table

    def summary(self) -> dict:
        """uncertainty.json's content (the intervals, and ``sensitivity``: the indices per plant and output)."""
        return _json.loads(self.uncertainty_json.read_text())


def sensitivity(study: PathLike, out: PathLike = "photocharge-sensitivity", threads: int = 0) -> SensitivityResult:
    """First-order and total Sobol indices of the plants' numbers (and of the ``[uncertainty]``
    scenario's steady errors) over the study's ``[uncertainty]`` inputs (``photocharge
    sensitivity``), into the folder ``out``; ``indices`` is sensitivity.csv (one row per plant,
    output and input, with the 95 % bootstrap intervals)."""
    rc = _core.run_sensitivity(_path(study), _path(out), _whole("threads", threads, 0, 2**31 - 1))
    if rc != 0:
        raise RuntimeError(f"photocharge sensitivity ended with status {rc}")
    folder = _Path(out)
    return SensitivityResult(folder, folder / "report.md", folder / "uncertainty.json", Table.read_csv(folder / "sensitivity.csv"))


def sweep(study: PathLike, out: PathLike = "photocharge-results", threads: int = 0) -> Table:
    """Runs a STUDY.toml with ``[[sweep]]`` blocks (``photocharge run``) into ``out`` and returns
    its sweep table (sweep/sweep.csv: one row per point, one column per quantity, the points
    that meet ``[sweeps] requirement_mV`` and the best point per criterion marked)."""
    p = _path(study)
    try:
        with open(p, "rb") as f:
            has_sweep = "sweep" in _tomllib.load(f)
    except (OSError, _tomllib.TOMLDecodeError, UnicodeDecodeError):
        has_sweep = True  # the study's own reading says what is wrong
    if not has_sweep:
        raise InputError(f"{p}: the study has no [[sweep]] block")
    table = run_study(p, out, threads).sweep()
    assert table is not None
    return table
