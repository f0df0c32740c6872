#!/usr/bin/env bash
# Installs the Debian packages stridelab needs when they are missing and we are root:
#   render:  Mesa's EGL (MuJoCo's offscreen renderer on CPU-only machines)
#   browser: Chromium for the Playwright browser tests
#   bench:   wrk, the load generator of bench/saturation.py
# Under CI=true a missing browser that cannot be installed is an error.
set -euo pipefail
what="${1:?render|browser|bench}"
have_pkg() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
install() {
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "missing Debian packages: $* (install them as root: apt-get install -y $*)" >&2
    return 1
  fi
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}
case "$what" in
  render)
    missing=()
    for p in libegl1 libegl-mesa0 libgl1-mesa-dri libgles2; do have_pkg "$p" || missing+=("$p"); done
    if [ "${#missing[@]}" -gt 0 ]; then install "${missing[@]}" || echo "rendering may not work" >&2; fi
    ;;
  browser)
    if [ ! -x /usr/bin/chromium ]; then
      if ! install chromium; then
        if [ "${CI:-}" = "true" ]; then echo "CI=true: Chromium is required" >&2; exit 1; fi
        echo "Chromium missing: browser tests will be skipped" >&2
      fi
    fi
    ;;
  bench)
    if ! command -v wrk >/dev/null; then
      install wrk || echo "wrk missing: bench/saturation.py cannot run" >&2
    fi
    ;;
  *) echo "usage: $0 render|browser|bench" >&2; exit 2 ;;
esac
