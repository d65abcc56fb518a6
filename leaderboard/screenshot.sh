#!/usr/bin/env bash
# Screenshot leaderboard/site/index.html with headless Chromium (Debian's `chromium`), installing it if missing.
# Usage: bash leaderboard/screenshot.sh [SITE]   (default leaderboard/site; writes SITE/screenshot.png); safe to rerun.
set -euo pipefail

site=$(realpath "${1:-$(dirname "$0")/site}")
out=$site/screenshot.png
[ -f "$site/index.html" ] || { echo "screenshot: $site/index.html missing (run python leaderboard/build.py)" >&2; exit 1; }

browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO="sudo"
  echo "[leaderboard] installing chromium (Debian package) for the screenshot"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
  browser=$(command -v chromium)
fi

# A throwaway profile: no state kept between runs, nothing written to $HOME.
rm -f "$out"  # a failed run must not leave the previous screenshot looking fresh
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --disable-gpu --no-sandbox --hide-scrollbars --user-data-dir="$profile" \
  --screenshot="$out" --window-size=1280,2000 "file://$site/index.html" 2>"$profile/log" \
  || { cat "$profile/log" >&2; exit 1; }
[ -s "$out" ] || { cat "$profile/log" >&2; echo "screenshot: chromium wrote no $out" >&2; exit 1; }
echo "wrote $out"
