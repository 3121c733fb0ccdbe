#!/usr/bin/env bash
# The installed package: `cmake --install` into a fresh prefix, then the README's "From C++"
# consumer (its CMakeLists.txt and source, extracted from README.md) is configured with
# find_package(photocharge), built and run, and its output compared with the same computation
# through the installed Python module and the installed binary's --version.
# Usage: check_install.sh BUILD_DIR SOURCE_DIR PYTHON
set -euo pipefail
build=$1 src=$2 python=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cmake --install "$build" --prefix "$tmp/prefix" >/dev/null
mkdir -p "$tmp/consumer"
"$python" "$src/tests/install/snippet.py" "$src/README.md" "From C++" cmake > "$tmp/consumer/CMakeLists.txt"
"$python" "$src/tests/install/snippet.py" "$src/README.md" "From C++" cpp > "$tmp/consumer/consumer.cpp"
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
echo "install check: ok ($(wc -l < "$tmp/cpp.txt") sources agree)"
