#!/usr/bin/env bash
# The README's screenshot of the panel: Blender with its UI under Xvfb (see
# tools/panel_screenshot.py). Needs blender, xvfb-run and ImageMagick on PATH
# (Debian: apt install blender xvfb xauth imagemagick).
#   tools/panel_screenshot.sh [out.png] [--bake]
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="$(realpath -m "${1:-$here/docs/panel.png}")"
shift || true
config="$(mktemp -d)"
trap 'rm -rf "$config"' EXIT
export BLENDER_USER_CONFIG="$config"
# Preferences without the first-run splash screen, which would cover the panel.
blender -b --factory-startup --python-expr \
  "import bpy; bpy.context.preferences.view.show_splash = False; bpy.ops.wm.save_userpref()" >/dev/null
xvfb-run -a -s "-screen 0 1100x1500x24" \
  blender --python "$here/tools/panel_screenshot.py" -- "$out" "$@"
