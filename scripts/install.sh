#!/usr/bin/env bash
# The one place the install is decided. Idempotent: re-running only fills in what is missing.
#   scripts/install.sh          the app and its CPU pipeline into ./.venv
#   scripts/install.sh --test   also the dev tools and the system packages the tests use
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${BBT_VENV:-.venv}
WITH_TEST=0
[ "${1:-}" = "--test" ] && WITH_TEST=1

if [ "$WITH_TEST" = 1 ]; then
  # Debian packages: Chromium for the browser tests, opencv-doc for a real photo (messi5.jpg),
  # ffmpeg to make test clips in other codecs. Only installed where missing.
  need=()
  command -v chromium >/dev/null || need+=(chromium)
  [ -f /usr/share/doc/opencv-doc/examples/data/messi5.jpg ] || need+=(opencv-doc)
  command -v ffmpeg >/dev/null || need+=(ffmpeg)
  if [ ${#need[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ]; then
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
    else
      echo "install.sh: please install these Debian packages: ${need[*]}" >&2
    fi
  fi
fi

[ -x "$VENV/bin/python" ] || python3.11 -m venv "$VENV" 2>/dev/null || python3 -m venv "$VENV"
PIP=("$VENV/bin/python" -m pip install -q --disable-pip-version-check)
# torch first, pinned, so nothing later resolves a multi-GB CUDA build.
"$VENV/bin/python" -c "import torch" 2>/dev/null || "${PIP[@]}" "torch==2.13.0"
if [ "$WITH_TEST" = 1 ]; then "${PIP[@]}" -e ".[dev]"; else "${PIP[@]}" -e .; fi
# mediapipe without its declared extras (GUI cv2, jax, sounddevice): see pyproject's `mediapipe` extra.
"$VENV/bin/python" -c "import mediapipe" 2>/dev/null || "${PIP[@]}" --no-deps "mediapipe==0.10.21"
# Guard the known trap: a GUI cv2 sharing the cv2/ folder with the headless one.
if "$VENV/bin/python" -m pip show -q opencv-contrib-python >/dev/null 2>&1; then
  "$VENV/bin/python" -m pip uninstall -y -q opencv-contrib-python
  "${PIP[@]}" --force-reinstall --no-deps "opencv-python-headless==4.11.0.86"
fi
"$VENV/bin/python" -c "import cv2, mediapipe, numpy; assert numpy.__version__ < '2'" \
  || { echo "install.sh: the environment in $VENV is broken" >&2; exit 1; }
# plotly.js for the dashboard, served from static/ (no CDN: clinics may be offline). The app also
# copies it on start when missing (app/assets.py); this makes a fresh install complete offline.
# axe-core for the accessibility test (tests/web/test_a11y.py), from npm into the venv.
if [ "$WITH_TEST" = 1 ] && [ ! -f "$VENV/npm/node_modules/axe-core/axe.min.js" ]; then
  if command -v npm >/dev/null; then
    npm install --silent --no-audit --no-fund --prefix "$VENV/npm" axe-core@4.14.1 >/dev/null \
      || echo "install.sh: could not install axe-core from npm (test_a11y will skip)" >&2
  else
    echo "install.sh: npm is missing: the accessibility test will skip" >&2
  fi
fi
"$VENV/bin/python" -c "from app.assets import ensure_plotly; assert ensure_plotly()" \
  || echo "install.sh: could not copy plotly.min.js into static/vendor" >&2
