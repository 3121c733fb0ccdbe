#!/usr/bin/env bash
# `photocharge view` in a real browser: a view of the default sensor (a short trace), then
# web/test/view_test.mjs (headless Chromium through puppeteer-core). Screenshots: $3.
# Usage: check_view.sh PHOTOCHARGE_BINARY SOURCE_DIR ARTEFACT_DIR
set -euo pipefail
bin=$1 src=$2 shots=$3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" geometry --out "$tmp/sensor" 2>/dev/null
"$bin" trace "$tmp/sensor/sensor.toml" --photons 20000 --out "$tmp/abs.json" --quiet
"$bin" view "$tmp/abs.json" --sensor "$tmp/sensor/sensor.toml" --out "$tmp/view.html"
# Self-contained: no script, style or image is fetched from anywhere.
if grep -Eq '<script[^>]+src=|<link[^>]+href=|<img[^>]+src="(https?:)?//' "$tmp/view.html"; then
  echo "check_view: view.html refers to an external resource" >&2
  exit 1
fi
node "$src/web/test/view_test.mjs" "$tmp/view.html" "$shots"
