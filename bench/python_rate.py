"""Cost per point of EmissionModel.rate_e_per_s on a 10^6-point NumPy array, against the C++
benchmark of the same call (BM_EmissionCurvePoints: led_tm at 25 nW, bias +1 V, the default
sensor's table, the C++ benchmark's configuration). Prints JSON; best of REPEATS.
Usage: PYTHONPATH=build/release/python python3 bench/python_rate.py [REPEATS]"""
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import photocharge as pc

root = Path(__file__).resolve().parent.parent
repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
warnings.simplefilter("ignore", pc.PhotochargeWarning)  # no CAP.json: parallel-plate C_T, as the C++ benchmark
# The C++ benchmark's configuration: the defaults, C_T = 34.2 pF, the paper's LED powers.
config = {"electrodes": {"tm_capacitance_pF": 34.2}, "sources": {"led_tm": {"power_nW": 25.0}, "led_eh": {"power_nW": 105.0}}}
model = pc.EmissionModel(root / "examples" / "default-sensor" / "absorption.json", config)
v = np.linspace(-5, 5, 1_000_000)
best = float("inf")
for _ in range(repeats):
    t0 = time.perf_counter()
    model.rate_e_per_s("led_tm", 1.0, v, power_nW=25.0)
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"points": v.size, "best_s": best, "ns_per_point": 1e9 * best / v.size, "repeats": repeats}))
