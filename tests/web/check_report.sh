#!/usr/bin/env bash
# A study's report.html in a real browser: a reduced study, then web/test/report_test.mjs
# (headless Chromium through puppeteer-core). Screenshots: $3.
# Usage: check_report.sh PHOTOCHARGE_BINARY SOURCE_DIR ARTEFACT_DIR
set -euo pipefail
bin=$1 src=$2 shots=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
printf '[trace]\nphotons = 5000\n[scenarios]\nlinear = ["normal"]\nphotoemission = ["sensor-normal"]\nduration_s = 30.0\nhold_s = 5.0\n[field]\ntransport = "planar"\n' > "$tmp/study.toml"
"$bin" run "$tmp/study.toml" --out "$tmp/res" --figures summary 2>/dev/null
[[ -s "$tmp/res/report.html" ]] || { echo "check_report: no report.html" >&2; exit 1; }
if grep -Eq '<script[^>]+src=|<link[^>]+href=|<img[^>]+src="(https?:)?//' "$tmp/res/report.html"; then
  echo "check_report: report.html refers to an external resource" >&2
  exit 1
fi
node "$src/web/test/report_test.mjs" "$tmp/res/report.html" "$shots"
