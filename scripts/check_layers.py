#!/usr/bin/env python3
"""The dependency rule of docs/DESIGN.md ("Modules"), checked against the code's own includes.

Each module may include its own headers, `common`, and the modules below it in the table
ALLOWED (which is the module table of DESIGN.md); a quoted include that is not of the form
"photocharge/<module>/..." must name a header of the including module itself (a private
header of another module is not part of its API). Prints one line per violation and exits 1
when there is any; run by ctest (Layers.IncludesFollowTheModuleTable).

Usage: check_layers.py [SOURCE_DIR]
"""
import re
import sys
from pathlib import Path

# module (its folder) -> the modules it may include (besides itself and common). A module's name
# is its folder's last part; its headers are photocharge/<name>/...
PHYSICS = {"geometry", "raytrace", "electrostatics", "emission", "photoelectrons", "control", "exploration"}
ALLOWED = {
    "common": set(),
    "geometry": set(),
    "raytrace": {"geometry"},
    "electrostatics": {"geometry", "raytrace"},
    "emission": {"geometry"},
    "photoelectrons": {"electrostatics", "emission", "geometry"},
    "control": {"emission", "geometry"},
    "exploration": set(),
    "apps/io": PHYSICS,
    "apps/services": {"io"},
    "apps/products": PHYSICS | {"io", "services"},
    "apps/operations": PHYSICS | {"io", "services", "products"},
    "apps/study": PHYSICS | {"io", "services", "products", "operations"},
    "apps/cli": PHYSICS | {"io", "services", "products", "operations", "study"},
    "python": PHYSICS | {"io", "services", "products", "operations", "study"},
    "bench": PHYSICS | {"io", "services", "products", "operations", "study"},
}
# Modules that may use only the plain data target inside geometry (photocharge::model: the sensor
# model's types and the absorption table; no assimp, CGAL or Embree behind them).
DATA_ONLY = {"emission": {"absorption_table.hpp", "sensor_model.hpp"}, "control": {"absorption_table.hpp", "sensor_model.hpp"}}
# Known crossings into another module's private headers, each with its reason; the check fails
# when one disappears too (so the list cannot go stale).
KNOWN_PRIVATE: dict = {}
# Generated headers (CMake configure_file) and the room whose public headers they are.
GENERATED = {"version.hpp": "io", "builtin_data.hpp": "io"}

INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)
SUFFIXES = {".cpp", ".hpp", ".h", ".in", ".cxx"}


def main() -> int:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent)
    problems, seen_private = [], set()
    for folder, allowed in ALLOWED.items():
        module = folder.split("/")[-1]
        base = root / folder
        if not base.is_dir():
            problems.append(f"{folder}: no such folder (update ALLOWED)")
            continue
        own = {p.name for p in base.rglob("*") if p.suffix in SUFFIXES}
        own |= {n for n, room in GENERATED.items() if room == module}
        for f in sorted(p for p in base.rglob("*") if p.suffix in SUFFIXES):
            for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
                m = INCLUDE.match(line)
                if not m:
                    continue
                inc = m.group(1)
                where = f"{f.relative_to(root)}:{n}"
                parts = inc.split("/")
                if parts[0] == "photocharge" and len(parts) > 2:
                    target = parts[1]
                    if target not in (module, "common") and target not in allowed:
                        problems.append(f"{where}: {module} includes {inc}: {module} may use {sorted(allowed | {'common'})} only")
                    elif target == "geometry" and module in DATA_ONLY and parts[-1] not in DATA_ONLY[module]:
                        problems.append(f"{where}: {module} includes {inc}: of geometry it may use the data target only ({sorted(DATA_ONLY[module])})")
                elif Path(inc).name not in own:
                    key = (module, Path(inc).name)
                    if key in KNOWN_PRIVATE:
                        seen_private.add(key)
                    else:
                        problems.append(f"{where}: {module} includes \"{inc}\", which is no header of {module}: use the other module's public headers")
    for key, why in KNOWN_PRIVATE.items():
        if key not in seen_private:
            problems.append(f"scripts/check_layers.py: the known crossing {key} ({why}) is gone: remove it from KNOWN_PRIVATE")
    for p in problems:
        print(p)
    print(f"check_layers: {len(ALLOWED)} modules, {len(problems)} violations")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
