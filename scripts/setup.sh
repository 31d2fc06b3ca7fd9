#!/usr/bin/env bash
# Sets up a fresh machine for Leafweave: the Debian packages the wheels need, the virtual environment
# .venv in the repository root, and the package itself (editable) with its test tools.
# Safe to run again: it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

# libusb-1.0-0: open3d will not import without it. libgl1, libgomp1: open3d and pymeshlab load them.
# libsuitesparse-dev: CHOLMOD for scikit-sparse (the fast sparse Cholesky). librsvg2-bin: rsvg-convert,
# used by the tests to check that every SVG we write renders. chromium: the headless browser of the web
# console's tests (tests/rig/web/), driven by Playwright at /usr/bin/chromium.
DEBIAN_PACKAGES="libusb-1.0-0 libgl1 libgomp1 libegl1 libsuitesparse-dev librsvg2-bin chromium"
if command -v dpkg-query >/dev/null 2>&1; then
    missing=""
    for p in $DEBIAN_PACKAGES; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
    done
    if [ -n "$missing" ]; then
        echo "setup: installing Debian packages:$missing"
        SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
    fi
fi

PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $PYTHON"
    "$PYTHON" -m venv .venv
    .venv/bin/pip install -q --upgrade pip
fi
echo "setup: installing leafweave and its dependencies into .venv"
.venv/bin/pip install -q -e ".[dev]"
# CHOLMOD is optional: without it the conformal core falls back to SciPy's SuperLU (slower).
if ! .venv/bin/python -c "import sksparse.cholmod" >/dev/null 2>&1; then
    .venv/bin/pip install -q "scikit-sparse<0.5" || echo "setup: scikit-sparse did not install; using SuperLU"
fi
echo "setup: done (.venv/bin/rig is ready)"
