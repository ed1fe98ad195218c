#!/usr/bin/env bash
# Screenshots in a real headless browser (Debian's `chromium`): the app after it generated the demo scene,
# and that run's report.html.   scripts/app_screenshot.sh [OUT_DIR=docs] [PYTHON=.venv/bin/python]
# Starts `python -m md3d.app run_demo_on_load=true` on a free localhost port, opens the page in headless
# Chromium (scripts/browser_shot.py, DevTools protocol), waits until the page says the run finished, and
# saves OUT_DIR/app.png; then opens the run's report.html the same way and saves OUT_DIR/report.png.
# MD3D_SHOT_ARGS adds app options, e.g. MD3D_SHOT_ARGS="demo_frames=9 demo_steps=2" for a quick check.
set -euo pipefail
OUT=${1:-docs}
PY=${2:-.venv/bin/python}
RUNS=$(mktemp -d "${TMPDIR:-/tmp}/md3d-app-shot.XXXXXX")
PORT=$("$PY" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
# shellcheck disable=SC2086
"$PY" -m md3d.app port="$PORT" out_root="$RUNS" run_demo_on_load=true ${MD3D_SHOT_ARGS:-} >"$RUNS/app.log" 2>&1 &
APP=$!
trap 'kill "$APP" 2>/dev/null || true' EXIT
for _ in $(seq 1 120); do
  "$PY" -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$PORT/', timeout=2)" 2>/dev/null && break
  kill -0 "$APP" 2>/dev/null || { echo "error: the app did not start; log: $RUNS/app.log" >&2; exit 1; }
  sleep 1
done
"$PY" scripts/browser_shot.py "http://127.0.0.1:$PORT/" "$OUT/app.png" --wait-for "finished:" --width 1400
RUN=$(find "$RUNS" -mindepth 2 -maxdepth 2 -name done.json -printf '%h\n' | head -n1)
"$PY" scripts/browser_shot.py "file://$RUN/report.html" "$OUT/report.png" --wait-for "Time per stage" --width 1300
