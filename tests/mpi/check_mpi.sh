#!/usr/bin/env bash
# photocharge under mpirun (Open MPI), on any machine: --oversubscribe (more ranks than cores),
# --allow-run-as-root (CI runs as root). Checks, through the real binary:
#   1. trace: -n 2 and -n 3 give absorption.json identical to one process (timing fields aside),
#      and the same per-triangle map;
#   2. simulate: an ensemble's metrics.json and timeseries.csv identical with 1 and 2 ranks;
#   3. a rank killed mid-run: the job ends non-zero, mpirun names the rank, no output is left;
#   4. bad input: exit status 2, the one-line message once; a subcommand that does not
#      distribute its work is refused.
# Usage: check_mpi.sh PHOTOCHARGE_BIN PYTHON
set -euo pipefail
bin=$1 python=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cd "$tmp"
mkdir work
export TMPDIR="$tmp/work"  # the ranks' private folders: this test's own, checked empty at the end
mpi=(mpirun --allow-run-as-root --oversubscribe)
fail() { echo "check_mpi: $*" >&2; exit 1; }
same_json() {  # same_json A B: equal but for the measured times
  "$python" - "$1" "$2" <<'PY'
import json, sys
T = {"wall_time_s", "rays_per_s", "photons_per_s"}
def strip(j):
    if isinstance(j, dict):
        return {k: strip(v) for k, v in j.items() if k not in T}
    if isinstance(j, list):
        return [strip(v) for v in j]
    return j
a, b = (json.load(open(p)) for p in sys.argv[1:3])
sys.exit(0 if strip(a) == strip(b) else 1)
PY
}

"$bin" geometry --out s >/dev/null 2>&1
"$bin" trace s/sensor.toml --photons 30000 --seed 5 --threads 1 --quiet --out one.json --map one.ply 2>/dev/null
for n in 2 3; do
  "${mpi[@]}" -n "$n" "$bin" trace s/sensor.toml --photons 30000 --seed 5 --threads 1 --quiet --out "n$n.json" --map "n$n.ply" 2>"n$n.err" ||
    { cat "n$n.err"; fail "trace on $n ranks failed"; }
  same_json one.json "n$n.json" || fail "trace on $n ranks differs from one process"
  cmp -s one.ply "n$n.ply" || fail "the map on $n ranks differs from one process"
  cmp -s one.csv "n$n.csv" || fail "the review table on $n ranks differs from one process"
done
# Two threads a rank: the same table as one process with two threads.
"$bin" trace s/sensor.toml --photons 30000 --seed 5 --threads 2 --quiet --out t2.json 2>/dev/null
"${mpi[@]}" -n 2 "$bin" trace s/sensor.toml --photons 30000 --seed 5 --threads 2 --quiet --out t2n2.json 2>/dev/null
same_json t2.json t2n2.json || fail "trace with 2 threads on 2 ranks differs from one process with 2 threads"
echo "trace: 2 and 3 ranks bit-identical to one process"

cat > e.toml <<'TOML'
[simulation]
duration_s = 600.0
step_s = 0.001
control_period_s = 0.001
record_period_s = 5.0
seed = 21
[reference]
levels_mV = [-14.0, -12.0]
hold_s = 150.0
repeat = 2
[plant]
model = "linear"
A_per_s = 0.0
B = 0.2
capacitance_pF = 34.2
[environment]
charging_e_per_s = [20.0]
shot_noise_e_per_s_rtHz = 20.0
[measurement]
charge_noise_fC_rtHz = 1.0
[[controllers]]
name = "pid"
type = "pid"
kp_per_s = 1.0
ki_per_s2 = 0.04
[[controllers]]
name = "smc"
type = "smc"
kp_per_s = 10.0
rho_mV_per_s = 2.0
[ensemble]
seeds = 7
TOML
"$bin" simulate e.toml --out e1 --threads 1 2>/dev/null
"${mpi[@]}" -n 2 "$bin" simulate e.toml --out e2 --threads 1 2>e2.err || { cat e2.err; fail "simulate on 2 ranks failed"; }
same_json e1/metrics.json e2/metrics.json || fail "the ensemble on 2 ranks differs from one process"
cmp -s e1/timeseries.csv e2/timeseries.csv || fail "the time series on 2 ranks differs from one process"
[[ ! -e e2/e2 ]] || fail "a rank wrote where it should not"
echo "simulate: a 7-seed ensemble on 2 ranks identical to one process"

# A study over ranks: its 15 built-in scenarios (shortened) and three sweep points on two ranks,
# the same scenario outputs, sweep.csv and point files.
cat > study.toml <<'TOML'
[trace]
photons = 5000
seed = 2
[emission]
bias_V = [-1.0, 1.0]
[scenarios]
duration_s = 40.0
hold_s = 10.0
[uncertainty]
samples = 8
indices = true
[[uncertainty.input]]
parameter = "emission.sources.led_eh.power_nW"
distribution = "normal"
mean = 105.0
sd = 5.0
[[sweep]]
parameter = "geometry.sources[led_tm].elevation_deg"
values = [12.0, 20.0, 28.0]
photons = 5000
duration_s = 20.0
TOML
# The same results folder name in two places: the provenance names it.
mkdir one two
(cd one && "$bin" run ../study.toml --out r --threads 1 >/dev/null 2>../r1.err) || { cat r1.err; fail "the study failed"; }
(cd two && "${mpi[@]}" -n 2 "$bin" run ../study.toml --out r --threads 1 >/dev/null 2>../r2.err) || { cat r2.err; fail "the study on 2 ranks failed"; }
cmp -s one/r/sweep/sweep.csv two/r/sweep/sweep.csv || fail "sweep.csv on 2 ranks differs from one process"
same_json one/r/absorption.json two/r/absorption.json || fail "the study's absorption.json on 2 ranks differs"
same_json one/r/uncertainty.json two/r/uncertainty.json || fail "the study's uncertainty.json (samples and Sobol indices) on 2 ranks differs"
cmp -s one/r/uncertainty-design.csv two/r/uncertainty-design.csv || fail "the study's Sobol design on 2 ranks differs"
# Its illumination map, tallied in the shared trace (hit cells gathered in chunk order).
for f in density.npy stderr.npy; do cmp -s "one/r/map/$f" "two/r/map/$f" || fail "the study's map ($f) on 2 ranks differs"; done
for k in 0 1 2; do
  same_json "one/r/sweep/point_$k/absorption.json" "two/r/sweep/point_$k/absorption.json" || fail "sweep point $k differs on 2 ranks"
  cmp -s "one/r/sweep/point_$k/plant.json" "two/r/sweep/point_$k/plant.json" || fail "sweep point $k's plant.json differs on 2 ranks"
done
for m in one/r/sim/*/metrics.json; do
  name=${m#one/r/sim/}
  same_json "$m" "two/r/sim/$name" || fail "scenario ${name%/metrics.json} differs on 2 ranks"
  cmp -s "${m%metrics.json}timeseries.csv" "two/r/sim/${name%metrics.json}timeseries.csv" || fail "scenario ${name%/metrics.json}'s time series differs"
done
[[ $(ls one/r/sim | wc -l) -eq 15 && $(ls two/r/sim | wc -l) -eq 15 ]] || fail "not 15 scenarios in both studies"
[[ -z "$(ls "$TMPDIR" | grep -E '^photocharge-rank' || true)" ]] || fail "a rank left its work folder"
echo "run: 15 scenarios, a 3-point sweep and [uncertainty] with Sobol indices on 2 ranks identical to one process"

# A rank killed mid-run (SIGKILL): non-zero, no output folder.
sed 's/seeds = 7/seeds = 400/' e.toml > long.toml
"${mpi[@]}" -n 2 "$bin" simulate long.toml --out killed --threads 1 >killed.out 2>killed.err &
job=$!
victim=""
for _ in $(seq 1 100); do
  for p in $(pgrep -f "simulate long.toml --out killed" || true); do
    if tr '\0' '\n' < "/proc/$p/environ" 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=1"; then victim=$p; fi
  done
  [[ -n "$victim" ]] && break
  sleep 0.1
done
[[ -n "$victim" ]] || fail "rank 1 did not start"
sleep 1
kill -9 "$victim"
rc=0
wait "$job" || rc=$?
[[ $rc -ne 0 ]] || fail "the job with a killed rank ended with status 0"
grep -q "rank 1" killed.err || { cat killed.err; fail "no message names the killed rank"; }
[[ ! -e killed ]] || fail "a killed job left output behind"
echo "a killed rank: status $rc, no output"

# Bad input and refused subcommands.
rc=0
"${mpi[@]}" -n 2 "$bin" simulate nothere.toml --out bad >bad.out 2>bad.err || rc=$?
[[ $rc -eq 2 ]] || { cat bad.err; fail "bad input on 2 ranks: status $rc, not 2"; }
[[ $(grep -c "photocharge: error: nothere.toml" bad.err) -eq 1 ]] || { cat bad.err; fail "the error line is not there exactly once"; }
# ... and whole: at the start of its own line, ending in the reason (Open MPI's text on the same
# stderr never lands inside it).
[[ $(grep -c "^photocharge: error: nothere.toml: cannot open file: No such file or directory$" bad.err) -eq 1 ]] ||
  { cat bad.err; fail "the error line is not whole on its own line"; }
rc=0
"${mpi[@]}" -n 2 "$bin" inspect s/sensor.toml >ref.out 2>ref.err || rc=$?
[[ $rc -eq 2 ]] && grep -q "does not run on several MPI ranks" ref.err || { cat ref.err; fail "inspect on 2 ranks was not refused"; }
[[ ! -s ref.out ]] || fail "a refused subcommand printed output"
for sub in optimize sensitivity; do
  rc=0
  "${mpi[@]}" -n 2 "$bin" $sub study.toml --out refused-$sub >ref.out 2>ref.err || rc=$?
  [[ $rc -eq 2 ]] && grep -q "does not run on several MPI ranks" ref.err || { cat ref.err; fail "$sub on 2 ranks was not refused"; }
  [[ ! -e refused-$sub ]] || fail "a refused $sub wrote its folder"
done
rc=0
"${mpi[@]}" -n 2 "$bin" trace s/sensor.toml --photons 1000 --checkpoint cp.json --out cp-abs.json >cp.out 2>cp.err || rc=$?
[[ $rc -eq 2 ]] && grep -q "run as one process, not on several MPI ranks" cp.err || { cat cp.err; fail "trace --checkpoint on 2 ranks was not refused"; }
[[ ! -e cp.json && ! -e cp-abs.json ]] || fail "a refused trace wrote output"
echo "bad input: status 2, one line; inspect, optimize, sensitivity and trace --checkpoint refused"
