#!/usr/bin/env bash
# The browser test of `pairlift view`: a demo run folder, the viewer on a free loopback port, and
# viewer.test.mjs driving Debian's chromium through playwright-core (headless, offline).
# Usage: tests/browser/run.sh [SCREENSHOT_DIR]   (default: a temporary folder)
set -euo pipefail
cd "$(dirname "$0")/../.."

if [ ! -x /usr/bin/chromium ]; then
  apt-get update
  DEBIAN_FRONTEND=noninteractive apt-get install -y chromium
fi
(cd tests/browser && npm install --no-audit --no-fund --no-package-lock)
cargo build --release --locked -p pairlift
BIN="${CARGO_TARGET_DIR:-target}/release/pairlift"

TMP="$(mktemp -d)"
SHOTS="${1:-$TMP/shots}"
server=""
cleanup() {
  if [ -n "$server" ] && kill -0 "$server" 2>/dev/null; then kill "$server"; wait "$server" || true; fi
  rm -rf "$TMP"
}
trap cleanup EXIT

"$BIN" demo --out "$TMP/demo" --steps 1000 --chains 2
"$BIN" view "$TMP/demo/run" --port 0 >"$TMP/view.log" 2>&1 &
server=$!
URL=""
for _ in $(seq 100); do
  URL="$(grep -o 'http://127\.0\.0\.1:[0-9]*/' "$TMP/view.log" | head -n 1 || true)"
  [ -n "$URL" ] && break
  sleep 0.1
done
if [ -z "$URL" ]; then
  echo "pairlift view did not start:" >&2
  cat "$TMP/view.log" >&2
  exit 1
fi
echo "pairlift view at $URL"
status=0
PAIRLIFT_URL="$URL" SHOTS_DIR="$SHOTS" node --test tests/browser/viewer.test.mjs || status=$?
# The server stops cleanly on SIGTERM.
kill "$server"
wait "$server" || { echo "pairlift view exited with $? on SIGTERM" >&2; status=1; }
server=""
echo "-- server log"
cat "$TMP/view.log"
exit "$status"
