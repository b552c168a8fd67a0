#!/usr/bin/env bash
# Schemathesis against a live `linesplat serve`, every check, a fixed seed and a bounded number
# of examples: the served /openapi.yaml must describe what the server accepts and answers.
#
# usage: tests/contract/run.sh LINESPLAT_BIN ST_BIN [serve flags...]
#   e.g. tests/contract/run.sh target/debug/linesplat .onnx-venv/bin/st --database-url postgres://...
#
# Phases: fuzzing and stateful (POST /v1/jobs, then every job route through the spec's links).
# The examples and coverage phases are left out: they build their cases without the hooks of
# st_hooks.py, so their submissions carry bytes that are no image (which the server rightly
# refuses) and would read as schema-valid requests rejected.
set -euo pipefail
# Both paths are made absolute: schemathesis runs from a temporary folder (below).
abs() { case "$1" in */*) echo "$(cd "$(dirname "$1")" && pwd)/$(basename "$1")" ;; *) command -v "$1" ;; esac; }
bin="$(abs "$1")"
st="$(abs "$2")"
shift 2
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
dir="$(mktemp -d)"
trap 'kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; rm -rf "$dir"' EXIT
# Keep-alives every second end the event streams of deleted jobs soon; progress once a second
# keeps the streams short.
"$bin" serve --addr 127.0.0.1:0 --data-dir "$dir/data" --workers 2 --keepalive-seconds 1 \
  --progress-interval 1 "$@" >"$dir/serve.log" 2>&1 &
pid=$!
url=""
for _ in $(seq 100); do
  url="$(grep -o 'listening on http://[0-9.:]*' "$dir/serve.log" | head -n 1 | sed 's/listening on //')" || true
  [ -n "$url" ] && break
  kill -0 "$pid" 2>/dev/null || { cat "$dir/serve.log"; exit 1; }
  sleep 0.2
done
[ -n "$url" ] || { echo "the server did not start"; cat "$dir/serve.log"; exit 1; }
echo "schemathesis against $url"
# From the temporary directory: schemathesis keeps a cache of found failures in ./.schemathesis,
# which must neither enter the repository nor carry one run's cases into the next.
cd "$dir"
PYTHONPATH="$here" SCHEMATHESIS_HOOKS=st_hooks "$st" --no-color run "$url/openapi.yaml" \
  --checks all --phases fuzzing,stateful --max-examples 30 --seed 1
