#!/usr/bin/env bash
# The installed package: `cmake --install` into a fresh prefix, then the README's "From C++"
# consumer (its CMakeLists.txt and source, extracted from docs/tutorials/cpp.md) is configured with
# find_package(photocharge), built and run, and its output compared with the same computation
# through the installed Python module and the installed binary's --version.
# Usage: check_install.sh BUILD_DIR SOURCE_DIR PYTHON
set -euo pipefail
build=$1 src=$2 python=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cmake --install "$build" --prefix "$tmp/prefix" >/dev/null
mkdir -p "$tmp/consumer"
"$python" "$src/tests/install/snippet.py" "$src/docs/tutorials/cpp.md" "From C++" cmake > "$tmp/consumer/CMakeLists.txt"
"$python" "$src/tests/install/snippet.py" "$src/docs/tutorials/cpp.md" "From C++" cpp > "$tmp/consumer/consumer.cpp"
gen=()
if command -v ninja >/dev/null; then gen=(-G Ninja); fi
cmake -S "$tmp/consumer" -B "$tmp/consumer/build" -DCMAKE_PREFIX_PATH="$tmp/prefix" -DCMAKE_BUILD_TYPE=Release "${gen[@]}" >"$tmp/configure.log" 2>&1 ||
  { cat "$tmp/configure.log"; exit 1; }
cmake --build "$tmp/consumer/build" >"$tmp/build.log" 2>&1 || { cat "$tmp/build.log"; exit 1; }
"$tmp/consumer/build/consumer" > "$tmp/cpp.txt"
cat "$tmp/cpp.txt"
# The same trace from the installed Python package (not the build tree's).
site=$(find "$tmp/prefix" -type d -name site-packages | head -n1)
[[ -f "$site/photocharge/__init__.py" ]] || { echo "no photocharge package under $tmp/prefix" >&2; exit 1; }
(cd "$tmp" && env -u PYTHONPATH PYTHONPATH="$site" "$python" -c '
import photocharge as pc
assert pc.__file__.startswith("'"$tmp"'/prefix"), pc.__file__
a = pc.trace(pc.Sensor.default(), photons=20000, seed=5)
for name, tm in zip(a.sources, a.test_mass_absorbed):
    print(f"{name} {tm:.17g}")
') > "$tmp/py.txt"
if ! diff -u "$tmp/cpp.txt" "$tmp/py.txt"; then echo "the installed C++ library and Python module disagree" >&2; exit 1; fi
[[ -s "$tmp/cpp.txt" ]] || { echo "the consumer printed nothing" >&2; exit 1; }
"$tmp/prefix/bin/photocharge" --version | grep -q "$("$build/bin/photocharge" --version)"
# A reduced study through photocharge::study, and the same study through the installed binary:
# every data file of the two results folders the same bytes (the figures and timings aside).
printf '[trace]\nphotons = 5000\nseed = 3\n[scenarios]\nduration_s = 30.0\nhold_s = 5.0\n' > "$tmp/study.toml"
# (the same relative paths from two folders, so that the files' provenance reads the same)
mkdir -p "$tmp/cpp" "$tmp/bin"
(cd "$tmp/cpp" && "$tmp/consumer/build/consumer" ../study.toml study > /dev/null 2> ../cpp-study.log) || { cat "$tmp/cpp-study.log"; exit 1; }
(cd "$tmp/bin" && "$tmp/prefix/bin/photocharge" run ../study.toml --out study 2> ../bin-study.log) || { cat "$tmp/bin-study.log"; exit 1; }
[[ -s "$tmp/cpp/study/report.md" && -s "$tmp/cpp/study/study.json" ]] || { echo "the consumer's study wrote no report" >&2; exit 1; }
# CSV and TOML byte for byte; JSON as values, without the keys that time the run.
compared=$("$python" - "$tmp/cpp/study" "$tmp/bin/study" <<'PY'
import json, pathlib, re, sys
a, b = map(pathlib.Path, sys.argv[1:3])
timing = re.compile(r"wall|_per_s$|time_s$|^stages$|^timings_s$")
def values(x):
    if isinstance(x, dict): return {k: values(v) for k, v in x.items() if not timing.search(k)}
    if isinstance(x, list): return [values(v) for v in x]
    return x
n = 0
for f in sorted(b.rglob("*")):
    if f.suffix not in {".csv", ".toml", ".json"} or not f.is_file(): continue
    g = a / f.relative_to(b)
    same = g.is_file() and (values(json.loads(f.read_text())) == values(json.loads(g.read_text())) if f.suffix == ".json" else f.read_bytes() == g.read_bytes())
    if not same: sys.exit(f"the consumer's study and the binary's differ in {f.relative_to(b)}")
    n += 1
print(n)
PY
)
(( compared >= 10 )) || { echo "only $compared study files compared" >&2; exit 1; }
echo "install study: ok ($compared files of the consumer's study equal the binary's)"
echo "install check: ok ($(wc -l < "$tmp/cpp.txt") sources agree)"
