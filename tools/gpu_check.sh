#!/usr/bin/env bash
# Render the Earth and Mars benchmark scenes with every world variant on each Cycles GPU
# backend this machine has, compare with the CPU render and time against Blender's Sky
# Texture (tools/gpu_check.py, whose docstring gives the criteria). Exit status 0: all
# pass; 1: a variant failed; 3: no GPU backend (nothing checked).
# Usage: tools/gpu_check.sh [--resolution WxH] [--samples N] [--rounds N] [--tier T]
#        [--backend OPTIX|CUDA|HIP|METAL|ONEAPI]; MIE_SKY_PYTHON: the Python with bpy
# (default python3; e.g. .venv-bpy42/bin/python for Blender 4.2).
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
exec "${MIE_SKY_PYTHON:-python3}" tools/gpu_check.py "$@"
