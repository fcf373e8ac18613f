#!/usr/bin/env bash
# The test suite against Blender 4.2 LTS (bpy 4.2.0) in its own virtual environment
# (about 1.6 GB and a few minutes to install; Python 3.11); .ci/run's second stage.
# Usage: tools/test_bpy42.sh [pytest arguments], or tools/test_bpy42.sh --install (install
# the environment only).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${MIE_SKY_VENV42:-.venv-bpy42}"
if [ ! -f "$venv/.installed" ]; then  # a half-done install is redone from scratch
    rm -rf "$venv"
    python3.11 -m venv "$venv" 2>/dev/null || python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check bpy==4.2.0 "numpy<2" \
        "colour-science>=0.4.4" "OpenEXR>=3.3" pytest "miepython>=2.5" "pvlib>=0.11" \
        "marstime>=0.5" "pandas<3"
    "$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps -e .
    touch "$venv/.installed"
fi
if [ "${1:-}" = "--install" ]; then
    exit 0
fi
exec "$venv/bin/python" -m pytest -q -p no:cacheprovider "$@"
