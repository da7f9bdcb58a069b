#!/usr/bin/env bash
# Run the Slicer module's tests against real MRML classes from the PyPI package slicer-core.
# slicer-core pins its own VTK, so it gets a venv of its own, created once and then reused:
#   ${MODALMORPH_SLICER_VENV:-/tmp/mm-slicer-venv}   (set MODALMORPH_SLICER_PYTHON to pick the python)
# The engine is taken from this checkout (PYTHONPATH), so the tests always see the current source.
# Extra arguments go to pytest. Exits non-zero when a test fails or the venv cannot be made.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${MODALMORPH_SLICER_VENV:-/tmp/mm-slicer-venv}"
python="${MODALMORPH_SLICER_PYTHON:-python3}"
requirements=("slicer-core==5.13.31053.0" "numpy>=1.24" "scipy>=1.10" "pytest>=7")
stamp="$venv/.modalmorph-requirements"
wanted="$(printf '%s\n' "${requirements[@]}")"

if [[ ! -x "$venv/bin/python" || "$(cat "$stamp" 2>/dev/null)" != "$wanted" ]] \
    || ! "$venv/bin/python" -c "import slicer_core" 2>/dev/null; then
  echo "tests/slicer: creating $venv with ${requirements[*]}"
  "$python" -m venv --clear "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${requirements[@]}"
  "$venv/bin/python" -c "import slicer_core"
  printf '%s\n' "$wanted" > "$stamp"
fi

cd "$repo"
export PYTHONPATH="$repo/python${PYTHONPATH:+:$PYTHONPATH}"
export MODALMORPH_REQUIRE_SLICER_CORE=1
exec "$venv/bin/python" -m pytest tests/slicer --confcutdir=tests/slicer -p no:cacheprovider "$@"
